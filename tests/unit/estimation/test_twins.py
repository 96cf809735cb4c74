"""Near-twins: near-symmetries of a model, the bank that carries them, and candidates from every mode."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.hypotheses import HypothesisFilter
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.objects.near_symmetry import near_symmetries
from activetouch.objects.shapes import BUILTIN
from activetouch.planning.options import PlannerOptions
from activetouch.planning.planner import NextBestTouch

#: The notched box's slot, object frame (x range, z above): no test touch lands there
#: or where a half turn takes it, but for the touches meant to tell the twins apart.
SLOT_X = (-0.045, -0.030)
NOISE = 0.002


@pytest.fixture(scope="module")
def box() -> at.ObjectModel:
    return at.ObjectModel.load("notched-box")


def _exact_deviations(model: at.ObjectModel, rot: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Distances of moved surface samples to the triangles (trimesh's exact closest point)."""
    points = model.surface_points[np.random.default_rng(5).choice(len(model.surface_points), 1500)]
    moved = (points - model.centroid) @ rot.T + model.centroid + offset
    _, distance, _ = trimesh.proximity.closest_point(model.mesh, moved)
    return np.asarray(distance)


def test_the_notched_box_has_three_half_turn_twins_and_no_exact_symmetry(box: at.ObjectModel) -> None:
    assert box.symmetry.is_trivial  # the slot breaks every symmetry of the block
    found = near_symmetries(box)
    close = found.within(0.001, 10)
    assert len(close) == 3
    angles = np.degrees(so3.angle(close.rotations))
    np.testing.assert_allclose(angles, 180.0, atol=1.0)
    axes = np.abs(so3.log(close.rotations) / np.radians(angles)[:, None])
    # One half turn about each of the block's axes.
    np.testing.assert_allclose(np.sort(np.argmax(axes, axis=1)), [0, 1, 2])
    for rot, offset, median in zip(close.rotations, close.offsets, close.median, strict=True):
        exact = _exact_deviations(box, rot, offset)
        assert abs(np.median(exact) - median) < 0.5e-3
        # Not a symmetry: the slot, and where it turns to, land far from the surface.
        assert np.mean(exact > 0.005) > 0.03
    report = found.to_dict()["near_symmetries"]
    assert report[0]["angle_deg"] == pytest.approx(angles[0]) and "median_mm" in report[0]


def test_an_asymmetric_lump_is_far_from_any_twin(box: at.ObjectModel, potato: at.ObjectModel) -> None:
    lump = near_symmetries(potato)
    # At a 2 mm sensor's half noise, none; its best is ten times the block's worst twin.
    assert len(lump.within(0.001, 3)) == 0
    assert lump.median[0] > 10.0 * near_symmetries(box).within(0.001, 3).median.max()


def test_the_true_cylinder_flat_keeps_its_exact_half_turn() -> None:
    v, f = BUILTIN["flatted-cylinder"]()
    model = at.ObjectModel(v, f, name="flatted")
    assert len(model.symmetry.rotations) == 2 and not model.symmetry.continuous
    twins = near_symmetries(model)
    # Turns about the axis move only the flat; none of them is the exact symmetry.
    assert len(twins.within(0.001, 10)) >= 3
    exact = model.symmetry.rotations[1]
    for rot in twins.rotations:
        assert so3.angle(rot @ exact.T) > math.radians(30.0)


def _rays_at(model: at.ObjectModel, pose: at.Pose, aims: np.ndarray, directions: np.ndarray) -> tuple:
    origins = pose.apply(aims - 0.1 * directions)
    dirs = directions @ pose.rotation.T
    hits = model.cast(origins, dirs, pose)
    assert hits.hit.all()
    return hits.locations, origins, dirs


def _symmetric_touches(model: at.ObjectModel, pose: at.Pose) -> tuple:
    """Touches on the block's sides and bottom, away from the slot and every place a half turn takes it."""
    rng = np.random.default_rng(3)
    aims, dirs = [], []
    for _ in range(6):  # the long sides, +-y, away from |x| in the slot's band
        x = rng.choice([-1, 1]) * rng.uniform(0.0, 0.02)
        for sign in (1.0, -1.0):
            aims.append([x, sign * 0.045, rng.uniform(-0.02, 0.01)])
            dirs.append([0.0, -sign, 0.0])
    for sign in (1.0, -1.0):  # the ends
        aims.append([sign * 0.075, rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.01)])
        dirs.append([-sign, 0.0, 0.0])
    for x in (-0.06, 0.0, 0.06, -0.065, 0.01, 0.065):  # the bottom, off the slot's images
        aims.append([x, rng.uniform(-0.035, 0.035), -0.03])
        dirs.append([0.0, 0.0, 1.0])
    return _rays_at(model, pose, np.array(aims), np.array(dirs))


def _global_filter(model: at.ObjectModel, pose: at.Pose, **options: object) -> HypothesisFilter:
    prior = at.PosePrior.unknown_orientation(pose.apply(model.centroid[None])[0], 0.03)
    return HypothesisFilter(model, prior, HypothesesOptions(**options), seed=1)


def _modes_near(belief: at.PoseBelief, rotation: np.ndarray, degrees: float = 10.0) -> float:
    """The weight of the modes within ``degrees`` of ``rotation``."""
    near = [so3.angle(m.pose.rotation.T @ rotation) < math.radians(degrees) for m in belief.modes]
    return sum(m.weight for m, close in zip(belief.modes, near, strict=True) if close)


def test_the_bank_carries_the_twins_and_a_tie_reads_about_one_in_k(box: at.ObjectModel) -> None:
    truth = at.Pose(quaternion_from_matrix(so3.exp(np.array([0.3, -0.2, 0.5]))), np.array([0.4, 0.1, 0.2]))
    contacts, origins, dirs = _symmetric_touches(box, truth)
    bank = _global_filter(box, truth)
    belief = None
    for n in range(5, len(contacts) + 1):
        belief = bank.update(make_touches(contacts[:n], origins[:n], dirs[:n], noise=NOISE))
    assert belief is not None and bank.twins is not None and len(bank.twins) == 3
    twins = [truth.rotation @ s for s in bank.twins.rotations]
    held = [_modes_near(belief, rot) for rot in [truth.rotation, *twins]]
    # Nothing these touches measure tells the four apart: all are held, none is confident.
    assert min(held) > 0.15, held
    assert belief.confidence < 0.3
    assert not belief.confident

    # Three touches into the slot decide: only the true pose has its floor there.
    aims = np.array([[-0.0375, y, 0.03] for y in (-0.02, 0.0, 0.02)])
    more, more_o, more_d = _rays_at(box, truth, aims, np.tile([0.0, 0.0, -1.0], (3, 1)))
    decided = bank.update(
        make_touches(
            np.concatenate([contacts, more]),
            np.concatenate([origins, more_o]),
            np.concatenate([dirs, more_d]),
            noise=NOISE,
        )
    )
    assert so3.angle(decided.pose.rotation.T @ truth.rotation) < math.radians(5.0)
    assert decided.modes[0].weight > 0.99
    # The tie read about a quarter of what the same touches and one pose read.
    assert 3.0 * belief.confidence < decided.confidence


def test_without_twins_the_same_touches_can_lose_them(box: at.ObjectModel) -> None:
    """The option is live: with twins off the bank carries fewer of the four poses."""
    truth = at.Pose(quaternion_from_matrix(so3.exp(np.array([0.3, -0.2, 0.5]))), np.array([0.4, 0.1, 0.2]))
    contacts, origins, dirs = _symmetric_touches(box, truth)
    held = {}
    for twins in (0, 3):
        bank = _global_filter(box, truth, max_twins=twins)
        for n in range(5, len(contacts) + 1):
            belief = bank.update(make_touches(contacts[:n], origins[:n], dirs[:n], noise=NOISE))
        turns = near_symmetries(box).within(0.001, 3).rotations
        rotations = [truth.rotation] + [truth.rotation @ s for s in turns]
        held[twins] = sum(_modes_near(belief, rot) > 0.05 for rot in rotations)
    assert held[3] == 4
    assert held[0] <= held[3]


def test_mi_draws_candidates_at_every_mode_and_one_mode_is_unchanged(
    box: at.ObjectModel, potato: at.ObjectModel
) -> None:
    truth = at.Pose(quaternion_from_matrix(so3.exp(np.array([0.3, -0.2, 0.5]))), np.array([0.4, 0.1, 0.2]))
    contacts, origins, dirs = _symmetric_touches(box, truth)
    bank = _global_filter(box, truth)
    for n in range(5, len(contacts) + 1):
        belief = bank.update(make_touches(contacts[:n], origins[:n], dirs[:n], noise=NOISE))
    k = len(belief.modes)
    assert k >= 2
    planner = NextBestTouch(box, "mi", 60, options=PlannerOptions(mode_candidates=30))
    proposal = planner.propose(belief, contacts, np.random.default_rng(0), prior=bank.prior)
    each = -(-30 // (k - 1))
    assert len(proposal.candidates) == 60 + (k - 1) * each
    # The extra candidates are the sampler's draws at each other mode, in turn.
    again = np.random.default_rng(0)
    expected = [planner.sampler.draw(belief.pose, again).origins]
    expected += [planner.sampler.draw(m.pose, again, count=each).origins for m in belief.modes[1:]]
    np.testing.assert_array_equal(proposal.candidates.origins, np.concatenate(expected))
    assert np.all(np.isfinite(proposal.candidates.contacts))
    # mi aims at the tie-breaker: the chosen ray's outcome differs between the tied modes.
    one_ray = (proposal.origin[None], proposal.direction[None])
    depth = [
        float(np.dot(box.cast(*one_ray, m.pose).locations[0] - proposal.origin, proposal.direction))
        if box.cast(*one_ray, m.pose).hit[0]
        else np.inf
        for m in belief.modes
        if m.weight > 0.1
    ]
    assert np.ptp(np.minimum(depth, 1.0)) > 3 * NOISE

    # One mode: the candidates and the choice are those of the estimate alone, bit for bit.
    single = at.Pose(quaternion_from_matrix(so3.exp(np.array([0.1, 0.2, -0.1]))), np.array([0.0, 0.0, 0.3]))
    aims = potato.surface_points[np.random.default_rng(2).choice(len(potato.surface_points), 12)]
    normal_dirs = -potato.surface_normals[np.random.default_rng(2).choice(len(potato.surface_points), 12)]
    rays = single.rotation @ normal_dirs.T
    origins2 = single.apply(aims) - 0.1 * rays.T
    hits = potato.cast(origins2, rays.T, single)
    ok = hits.hit
    touches = make_touches(hits.locations[ok], origins2[ok], rays.T[ok], noise=0.002)
    prior = at.PosePrior(single, rotation_sd=math.radians(10), translation_sd=0.01)
    one = HypothesisFilter(potato, prior, seed=0).update(touches)
    assert len(one.modes) == 1
    wide = PlannerOptions(mode_candidates=100)
    a = NextBestTouch(potato, "mi", 40, options=wide).propose(
        one, touches.contacts, np.random.default_rng(4), prior=prior
    )
    b = NextBestTouch(potato, "mi", 40, options=PlannerOptions(mode_candidates=0)).propose(
        one, touches.contacts, np.random.default_rng(4), prior=prior
    )
    np.testing.assert_array_equal(a.candidates.origins, b.candidates.origins)
    assert a.index == b.index and a.score == b.score
