"""Planning and the floor on a body of revolution: nothing is spent on, or promised about, the free spin."""

from __future__ import annotations

import math

import numpy as np
import pytest

import activetouch as at
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.planning.floor import cramer_rao
from activetouch.planning.options import PlannerOptions
from activetouch.planning.planner import NextBestTouch
from tests.helpers import touch_randomly


@pytest.fixture(scope="module")
def can() -> at.ObjectModel:
    return at.ObjectModel.load("cylinder")


def _touches(model: at.ObjectModel, pose: at.Pose, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays that hit the model at ``pose``."""
    _, origins, directions, _ = touch_randomly(model, pose, count, 0.0, seed)
    return origins, directions


def _complement(v: np.ndarray) -> np.ndarray:
    """An orthonormal basis (6, 5) of the directions orthogonal to the unit 6-vector ``v``."""
    return np.linalg.svd(np.eye(6) - np.outer(v, v))[0][:, :5]


def test_the_floor_of_a_can_is_the_marginal_off_its_spin(can: at.ObjectModel) -> None:
    pose = at.Pose.from_rotvec([0.3, -0.4, 0.2], [0.3, 0.0, 0.1])
    origins, directions = _touches(can, pose, 12, 1)
    # A prior makes the full information invertible: the floor up to the group is then the
    # marginal covariance of the other five directions, P J⁻¹ P, zero along the spin.
    prior = at.PosePrior(pose, math.radians(20.0), 0.02)
    full = cramer_rao(can, pose, origins, directions, 0.001, prior)
    up_to = cramer_rao(can, pose, origins, directions, 0.001, prior, group=can.symmetry)
    v = np.concatenate([pose.rotation @ can.symmetry.axis, np.zeros(3)])
    projector = np.eye(6) - np.outer(v, v)
    np.testing.assert_allclose(up_to, projector @ full @ projector, rtol=1e-6, atol=1e-14)
    assert abs(float(v @ up_to @ v)) < 1e-14
    # Without a prior the information is singular about the spin: the group's floor still exists.
    free = cramer_rao(can, pose, origins, directions, 0.001, group=can.symmetry)
    assert np.all(np.isfinite(free)) and abs(float(v @ free @ v)) < 1e-14
    np.testing.assert_allclose(np.diag(free), np.diag(projector @ free @ projector), atol=1e-15)


def test_the_look_ahead_scores_a_can_s_touches_on_the_five_observable_directions(can: at.ObjectModel) -> None:
    pose = at.Pose.from_rotvec([0.3, -0.4, 0.2], [0.3, 0.0, 0.1])
    origins, directions = _touches(can, pose, 6, 2)
    contacts = can.intersect(origins, directions, pose).locations
    prior = at.PosePrior(pose, math.radians(20.0), 0.02)
    planner = NextBestTouch(can, "dopt", 120, options=PlannerOptions(belief="6d"), noise=0.001)
    gaussian = planner.gaussian
    candidates = planner.sampler.aim(prior, np.random.default_rng(3))
    look = gaussian.lookahead(pose, contacts, prior, candidates)
    # The reference: the information without the spin's (the group off), conditioned on the
    # spin in a basis of the other five directions, the candidates' rows projected onto it.
    plain = NextBestTouch(
        can,
        "dopt",
        120,
        options=PlannerOptions(belief="6d"),
        noise=0.001,
        hypotheses_options=HypothesesOptions(symmetry=False),
    ).gaussian
    info = plain.information(pose, contacts, prior)
    v = np.concatenate([pose.rotation @ can.symmetry.axis, np.zeros(3)])
    basis = _complement(v)
    cov = np.linalg.inv(basis.T @ info @ basis)
    rows = gaussian.candidate_rows(pose, candidates) @ basis
    gamma = np.einsum("bi,ij,bj->b", rows, cov, rows)
    np.testing.assert_allclose(look.gamma, gamma, rtol=1e-5)
    # A touch whose row is all spin is worth nothing.
    spin_only = NextBestTouch(can, "dopt", 120, options=PlannerOptions(belief="6d"), noise=0.001).gaussian
    info_free = spin_only.information(pose, contacts, prior)
    g = 10.0 * v
    assert float(g @ np.linalg.solve(info_free, g)) < 1e-5
