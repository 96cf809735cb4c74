"""Planning on the 6-D belief (dopt and the paper's criteria) and the Cramér-Rao floor."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.planning import criteria
from activetouch.planning.floor import cramer_rao, floor_rms
from activetouch.planning.options import PlannerOptions
from activetouch.planning.planner import NextBestTouch
from tests.helpers import pose_from_rotvec


@pytest.fixture(scope="module")
def state(potato: at.ObjectModel) -> tuple:
    pose = pose_from_rotvec([0.3, -0.2, 0.4], [0.1, 0.0, 0.2])
    rng = np.random.default_rng(7)
    local = potato.surface_points[rng.choice(len(potato.surface_points), 8, replace=False)]
    contacts = pose.apply(local) + rng.normal(scale=0.002, size=local.shape)
    prior = at.PosePrior(pose, math.radians(15), 0.02)
    return pose, contacts, prior


def _estimate(pose: at.Pose) -> at.RegistrationResult:
    return at.RegistrationResult(pose.quaternion, pose.translation, np.eye(4), 1, True, 0.0, np.zeros((8, 3)))


def test_batched_dopt_equals_a_per_candidate_loop(potato: at.ObjectModel, state: tuple) -> None:
    pose, contacts, prior = state
    planner = NextBestTouch(potato, "dopt", 80, options=PlannerOptions(belief="6d"), noise=0.003)
    proposal = planner.propose(_estimate(pose), contacts, np.random.default_rng(2), prior=prior)
    info = planner.gaussian.information(pose, contacts, prior)
    cands = proposal.candidates
    u = pose.translation + pose.rotation @ potato.centroid
    loop = []
    for k in range(len(cands)):
        n = cands.normals[k]
        g = np.concatenate([np.cross(cands.contacts[k] - u, n), n]) / 0.003
        post = np.linalg.inv(info + np.outer(g, g))
        # The registry's dopt on the explicit posterior, one candidate at a time.
        loop.append(float(criteria.dopt(np.zeros(6), post, np.zeros(6), np.linalg.inv(info))))
    np.testing.assert_allclose(proposal.scores, loop, rtol=1e-9, atol=1e-12)
    assert proposal.hit_probability is not None and 0.0 <= proposal.hit_probability <= 1.0
    assert set(proposal.timings) == {"sampling", "raycast", "lookahead", "scoring", "hits"}


def test_information_6d_matches_the_point_to_plane_formula(potato: at.ObjectModel, state: tuple) -> None:
    pose, contacts, prior = state
    planner = NextBestTouch(potato, "dopt", 10, options=PlannerOptions(belief="6d"), noise=0.003)
    info = planner.gaussian.information(pose, contacts, prior)
    # Independent: exact closest points on the triangles and their normals.
    local = pose.inverse_apply(contacts)
    closest, _, tri = trimesh.proximity.closest_point(potato.mesh, local)
    normals = potato.mesh.face_normals[tri] @ pose.rotation.T
    q = pose.apply(closest)
    u = pose.translation + pose.rotation @ potato.centroid
    g = np.concatenate([np.cross(q - u, normals), normals], axis=1) / 0.003
    without_prior = g.T @ g
    prior_info = np.linalg.inv(prior.covariance)
    # The prior term in centroid coordinates at the prior mean: t = u - R c moves by du + [Rc]x phi.
    lin = np.zeros((6, 6))
    lin[:3, :3] = np.eye(3)
    lin[3:, :3] = so3.skew(pose.rotation @ potato.centroid)
    lin[3:, 3:] = np.eye(3)
    expected = without_prior + lin.T @ prior_info @ lin
    # The sample's tangent planes approximate the mesh's faces: a few per cent.
    assert np.linalg.norm(info - expected) < 0.05 * np.linalg.norm(expected)


@pytest.mark.filterwarnings("ignore::activetouch.errors.SymmetryWarning")  # a sphere: one free axis only
def test_on_a_sphere_rotation_is_worthless_and_the_best_ray_is_the_analytic_argmax() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    model = at.ObjectModel(sphere.vertices, sphere.faces, name="sphere")
    pose = at.Pose.identity()
    # Translation uncertain mostly along x: the most informative touch pushes along x.
    prior = at.PosePrior(pose, covariance=np.diag([0.1, 0.1, 0.1, 0.05**2, 0.005**2, 0.005**2]))
    planner = NextBestTouch(model, "dopt", 300, options=PlannerOptions(belief="6d"), noise=0.002)
    contacts = np.array([[0.0, 0.0, 0.05]])
    proposal = planner.propose(_estimate(pose), contacts, np.random.default_rng(0), prior=prior)
    g = planner.gaussian.candidate_rows(pose, proposal.candidates)
    # (p - u) is parallel to n on a sphere about its centroid: no rotation information at all.
    assert np.abs(g[:, :3]).max() < 0.01 * np.abs(g[:, 3:]).max()  # up to the faceting
    info = planner.gaussian.information(pose, contacts, prior)
    cov = np.linalg.inv(info)
    analytic = 0.5 * np.log1p(np.einsum("bi,ij,bj->b", g, cov, g))
    np.testing.assert_allclose(proposal.scores, analytic, rtol=1e-9)
    assert proposal.index == int(np.argmax(analytic))
    assert abs(proposal.candidates.normals[proposal.index][0]) > 0.95


@pytest.mark.parametrize("criterion", ["kl", "renyi", "bhattacharyya"])
def test_equal_mean_rank_one_criteria_rank_like_dopt(
    potato: at.ObjectModel, state: tuple, criterion: str
) -> None:
    pose, contacts, prior = state
    scores = {}
    for name in (criterion, "dopt"):
        planner = NextBestTouch(potato, name, 120, options=PlannerOptions(belief="6d"), noise=0.003)
        scores[name] = planner.propose(
            _estimate(pose), contacts, np.random.default_rng(5), prior=prior
        ).scores
    # Same candidates (same stream); a monotone function of gamma gives the same order.
    assert np.array_equal(
        np.argsort(scores[criterion], kind="stable"), np.argsort(scores["dopt"], kind="stable")
    )


def test_6d_belief_needs_the_prior(potato: at.ObjectModel, state: tuple) -> None:
    pose, contacts, _ = state
    planner = NextBestTouch(potato, "kl", 10, options=PlannerOptions(belief="6d"))
    with pytest.raises(at.InputError, match="needs the pose prior"):
        planner.propose(_estimate(pose), contacts, np.random.default_rng(0))
    with pytest.raises(at.InputError, match="belief must be one of"):
        NextBestTouch(potato, "kl", 10, options=PlannerOptions(belief="7d"))


def _ellipsoid() -> at.ObjectModel:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    mesh.apply_scale((0.06, 0.04, 0.025))
    return at.ObjectModel(mesh.vertices, mesh.faces, name="ellipsoid")


def test_cramer_rao_is_the_inverse_of_a_finite_difference_fisher_information() -> None:
    model = _ellipsoid()
    pose = pose_from_rotvec([0.2, 0.1, -0.3], [0.0, 0.0, 0.1])
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(40, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    u = pose.translation + pose.rotation @ model.centroid
    origins = u - 0.3 * directions + rng.normal(scale=0.005, size=(40, 3))
    hits = model.intersect(origins, directions, pose)
    normals = model.face_normals[hits.triangles] @ pose.rotation.T
    keep = hits.hit & (np.abs(np.einsum("ij,ij->i", normals, directions)) > 0.35)
    origins, directions = origins[keep], directions[keep]
    assert len(origins) >= 12
    sigma, h = 0.002, 1e-6
    jac = np.empty((len(origins), 6))
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        moved = []
        for sign in (1.0, -1.0):
            rot = so3.exp(sign * delta[:3]) @ pose.rotation
            centre = u + sign * delta[3:]
            moved.append(
                model.intersect(
                    origins, directions, at.Pose(quaternion_from_matrix(rot), centre - rot @ model.centroid)
                ).distances
            )
        jac[:, k] = (moved[0] - moved[1]) / (2 * h)
    fisher = jac.T @ jac / sigma**2
    bound = cramer_rao(model, pose, origins, directions, sigma)
    np.testing.assert_allclose(bound, np.linalg.inv(fisher), rtol=1e-3, atol=1e-14)
    rotation_deg, position_m = floor_rms(bound, pose, model.centroid)
    assert rotation_deg == pytest.approx(math.degrees(math.sqrt(np.trace(bound[:3, :3]))))
    assert position_m > math.sqrt(np.trace(bound[3:, 3:])) * 0.5
    # A prior only adds information: the bound shrinks.
    prior = at.PosePrior(pose, math.radians(10), 0.01)
    with_prior = cramer_rao(model, pose, origins, directions, sigma, prior)
    assert np.all(np.linalg.eigvalsh(bound - with_prior) > -1e-15)


def test_measurement_rows_are_numpys_cross_product_bit_for_bit(rng: np.random.Generator) -> None:
    from activetouch.estimation.information import information_rows

    points, normals, centre = rng.normal(size=(5000, 3)), rng.normal(size=(5000, 3)), rng.normal(size=3)
    expected = np.concatenate([np.cross(points - centre, normals), normals], axis=1)
    assert np.array_equal(information_rows(points, normals, centre), expected)
