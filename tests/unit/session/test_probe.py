"""The ball fingertip (``probe_radius``): the likelihood, the floor, the sensor and the contract."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.cli import main
from activetouch.errors import InputError
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.likelihood import Likelihood
from activetouch.estimation.prior import PosePrior
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.objects import raycast
from activetouch.objects.sphere_cast import FACE
from activetouch.planning.candidates import CandidateSampler
from activetouch.planning.floor import cramer_rao
from activetouch.sensors import SimulatedSensor
from tests import reference
from tests.helpers import pose_from_rotvec

RADIUS = 0.006


def _ball_touches(model: at.ObjectModel, truth: at.Pose, count: int, noise: float, seed: int) -> tuple:
    """Rays drawn for a ball at ``truth``, executed by the simulated ball: centres, origins, directions."""
    rng = np.random.default_rng(seed)
    sampler = CandidateSampler(model, count, probe_radius=RADIUS)
    rays = sampler.draw(truth, rng)
    sensor = SimulatedSensor(model, truth, noise, rng, probe_radius=RADIUS)
    centres = np.array([sensor.touch(o, d) for o, d in zip(rays.origins, rays.directions, strict=True)])
    return centres, rays.origins, rays.directions


@pytest.fixture(scope="module")
def ball_scene(potato: at.ObjectModel) -> tuple:
    truth = pose_from_rotvec([0.3, -0.2, 0.5], [0.1, 0.2, 0.05])
    return truth, _ball_touches(potato, truth, 12, 0.002, seed=4)


def test_sensor_reports_the_centre_a_radius_off_the_surface(
    potato: at.ObjectModel, ball_scene: tuple
) -> None:
    truth, _ = ball_scene
    centres, origins, directions = _ball_touches(potato, truth, 40, 0.0, seed=9)
    # The exact distance to the triangles (trimesh), not the model's own sweep.
    distance = potato.distance_to_surface(centres, truth, method="exact")
    np.testing.assert_allclose(distance, RADIUS, atol=1e-9)
    # ... on the ray, and no nearer point of the ray is as close: the first contact.
    along = np.einsum("ij,ij->i", centres - origins, directions)
    np.testing.assert_allclose(centres, origins + along[:, None] * directions, atol=1e-12)
    earlier = origins + (along - 2e-4)[:, None] * directions
    assert np.all(potato.distance_to_surface(earlier, truth, method="exact") > RADIUS)


@pytest.mark.parametrize("use_rays", [True, False])
def test_ball_kernel_against_reference(potato: at.ObjectModel, ball_scene: tuple, use_rays: bool) -> None:
    truth, (centres, origins, directions) = ball_scene
    touches = make_touches(
        centres,
        origins,
        directions,
        noise=0.002,
        miss_origins=(truth.translation + np.array([0.0, 0.0, 0.3]))[None],
        miss_directions=np.array([[0.0, 0.0, -1.0]]),
    )
    prior = PosePrior(truth, 0.3, 0.05)
    like = Likelihood(potato, prior, touches, HypothesesOptions(), RADIUS)
    rng = np.random.default_rng(0)
    rot = so3.exp(rng.normal(scale=[[0.01], [0.1], [0.6]] * np.ones((3, 3)))) @ truth.rotation
    u = truth.translation + rot @ potato.centroid + rng.normal(scale=0.004, size=(3, 3))
    compiled = like.system(rot, u, use_rays)
    expected = reference.normal_equations(reference.evaluate(like, rot, u, use_rays))
    np.testing.assert_allclose(compiled.cost, expected.cost, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(compiled.a, expected.a, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(compiled.b, expected.b, rtol=1e-8, atol=1e-6)
    # The ball is not the point: the same contacts score differently with r = 0.
    point = Likelihood(potato, prior, touches, HypothesesOptions()).system(rot, u, use_rays)
    assert np.all(np.abs(point.cost - compiled.cost) > 1.0)


def test_ball_gradient_is_the_finite_difference_of_the_swept_cost(
    potato: at.ObjectModel, ball_scene: tuple
) -> None:
    """``b = J^T r`` against finite differences of the cost, whose λ comes from the exact sweep."""
    truth, (centres, origins, directions) = ball_scene
    touches = make_touches(centres, origins, directions, noise=1.0)  # no contact capped
    like = Likelihood(potato, PosePrior(truth, 0.3, 0.05), touches, HypothesesOptions(), RADIUS)
    rot = so3.exp(np.array([[0.02, 0.01, -0.03]])) @ truth.rotation[None]
    u = truth.translation[None] + truth.rotation @ potato.centroid + [[0.002, -0.001, 0.001]]
    system = like.system(rot, u, True)
    numeric = np.empty(6)
    h = 1e-7
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        plus = like.system(so3.exp(delta[:3])[None] @ rot, u + delta[3:], True, system.matches)
        minus = like.system(so3.exp(-delta[:3])[None] @ rot, u - delta[3:], True, system.matches)
        numeric[k] = (plus.cost[0] - minus.cost[0]) / (2 * h)
    assert np.linalg.norm(system.b[0]) > 1e-3
    np.testing.assert_allclose(system.b[0], numeric, rtol=1e-4, atol=1e-6)


def test_floor_rows_are_the_swept_distance_derivatives(potato: at.ObjectModel, ball_scene: tuple) -> None:
    truth, (_, origins, directions) = ball_scene
    noise = 0.002
    # Rays that meet the offset surface steeply: the floor caps |cos| below 0.3.
    normals = potato.intersect(origins, directions, truth, radius=RADIUS).normals
    steep = np.abs(np.einsum("ij,ij->i", normals, directions)) > 0.35
    assert steep.sum() >= 8
    origins, directions = origins[steep], directions[steep]
    cov = cramer_rao(potato, truth, origins, directions, noise, probe_radius=RADIUS)
    # The information by finite differences of the ball's travel under pose perturbations.
    centre = truth.translation + truth.rotation @ potato.centroid
    grads = np.empty((len(origins), 6))
    h = 1e-6
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        lam = []
        for sign in (1.0, -1.0):
            rot = so3.exp(sign * delta[:3]) @ truth.rotation
            moved = centre + sign * delta[3:]
            pose = at.Pose(quaternion_from_matrix(rot), moved - rot @ potato.centroid)
            lam.append(potato.intersect(origins, directions, pose, radius=RADIUS).distances)
        grads[:, k] = (lam[0] - lam[1]) / (2 * h)
    info = grads.T @ grads / noise**2
    np.testing.assert_allclose(np.linalg.inv(cov), info, rtol=1e-3, atol=1e-3 * np.abs(info).max())


def test_session_with_the_ball_finds_the_pose_that_the_point_model_misses(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.2, -0.1, 0.3], [0.05, 0.0, 0.02])
    start = pose_from_rotvec([0.35, -0.25, 0.2], [0.07, -0.02, 0.04])
    centres, origins, directions = _ball_touches(potato, truth, 20, 0.0005, seed=2)
    errors = {}
    for radius, contacts in ((RADIUS, centres), (0.0, centres + RADIUS * directions)):
        session = at.TouchSession(potato, start, probe_radius=radius, default_noise=0.0005)
        session.add_contacts(contacts, origins=origins, directions=directions)
        estimate = session.estimate
        assert estimate is not None
        angle = math.degrees(np.linalg.norm(so3.log(estimate.pose.rotation @ truth.rotation.T)))
        errors[radius] = (angle, estimate.fit.ok)
    assert errors[RADIUS][0] < 0.5 and errors[RADIUS][1]
    # The ball's front as a point probe: its contacts do not lie on the mesh at any pose.
    assert not errors[0.0][1]


def test_probe_radius_in_the_contract(potato: at.ObjectModel) -> None:
    pose = at.Pose.identity()
    spec = at.SessionSpec(mesh="potato", initial_pose=pose, probe_radius=0.005)
    data = spec.to_dict()
    assert data["probe_radius"] == 0.005 and "probe_radius" not in data["hypotheses_options"]
    assert at.SessionSpec.from_dict(data).to_dict() == data
    # A file of 0.8 that kept it in the options: lifted out, the same spec.
    inner = at.SessionSpec.from_dict(
        {"mesh": "potato", "initial_pose": pose.to_dict(), "hypotheses_options": {"probe_radius": 0.005}}
    )
    assert inner.to_dict() == data
    session = at.TouchSession.from_spec(spec, potato)
    assert session.planner.sampler.probe_radius == 0.005
    assert session.planner.probe_radius == 0.005
    with pytest.raises(InputError, match="millimetres"):
        at.SessionSpec(mesh="potato", initial_pose=pose, probe_radius=5.0)
    with pytest.raises(InputError, match="non-negative"):
        at.SessionSpec(mesh="potato", initial_pose=pose, probe_radius=-0.001)
    with pytest.raises(InputError, match="hypotheses estimator"):
        at.SessionSpec(mesh="potato", initial_pose=pose, probe_radius=0.005, estimator="tiqf")
    with pytest.raises(InputError, match="give one"):
        at.SessionSpec.from_dict({**data, "hypotheses_options": {"probe_radius": 0.004}})
    # Not an option of the estimator: the one-line error says where it goes.
    with pytest.raises(InputError, match="given once, as the session's or the sweep's probe_radius"):
        HypothesesOptions.build(probe_radius=0.005)


def test_ball_candidates_start_clear_and_predict_the_ball(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.1, 0.2, -0.3], [0.0, 0.05, 0.0])
    sampler = CandidateSampler(potato, 50, probe_radius=RADIUS)
    cands = sampler.draw(truth, np.random.default_rng(1))
    # Each origin's ball is clear of the object, and each predicted contact is a ball's centre.
    assert np.all(potato.distance_to_surface(cands.origins, truth, method="exact") > RADIUS)
    np.testing.assert_allclose(
        potato.distance_to_surface(cands.contacts, truth, method="exact"), RADIUS, atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.norm(cands.normals, axis=1), 1.0, atol=1e-9)


def test_ball_session_file_and_command_line(
    potato: at.ObjectModel, ball_scene: tuple, tmp_path: Path
) -> None:
    _, (centres, origins, directions) = ball_scene
    start = pose_from_rotvec([0.32, -0.15, 0.45], [0.11, 0.19, 0.06])
    session = at.TouchSession(potato, start, probe_radius=RADIUS, default_noise=0.002)
    session.add_contacts(centres, origins=origins, directions=directions)
    path = tmp_path / "ball.json"
    session.save(path)
    again = at.TouchSession.load(path, potato)
    assert again.probe_radius == RADIUS
    np.testing.assert_array_equal(again.estimate.pose.quaternion, session.estimate.pose.quaternion)
    # The command line: the same contacts from a file with --probe-radius give the session's estimate.
    csv = tmp_path / "contacts.csv"
    rows = np.concatenate([centres, origins, directions], axis=1)
    np.savetxt(csv, rows, delimiter=",", header="x,y,z,ox,oy,oz,dx,dy,dz", comments="")
    pose_file = tmp_path / "start.json"
    pose_file.write_text(json.dumps(start.to_dict()))
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(
            [
                "estimate",
                "--mesh",
                "potato",
                "--contacts",
                str(csv),
                "--initial-pose",
                str(pose_file),
                "--noise",
                "0.002",
                "--probe-radius",
                str(RADIUS),
                "--json",
            ]
        )
    assert code == 0, buffer.getvalue()
    printed = json.loads(buffer.getvalue())
    np.testing.assert_allclose(
        printed["estimate"]["pose"]["quaternion"], session.estimate.pose.quaternion, atol=1e-12
    )


def _true_normals(
    model: at.ObjectModel, truth: at.Pose, origins: np.ndarray, directions: np.ndarray, radius: float
) -> np.ndarray:
    """The outward normals of the rays' first contacts at ``truth``: the ball's, or the hit face's."""
    hits = model.intersect(origins, directions, truth, radius=radius)
    normals = model.hit_normals(hits, truth)
    return np.where((np.einsum("ij,ij->i", normals, directions) > 0)[:, None], -normals, normals)


def _noisy(normals: np.ndarray, sd: float, rng: np.random.Generator) -> np.ndarray:
    noisy = normals + rng.normal(scale=sd, size=normals.shape)
    return noisy / np.linalg.norm(noisy, axis=1, keepdims=True)


@pytest.mark.parametrize("radius", [0.0, RADIUS])
@pytest.mark.parametrize("use_rays", [True, False])
def test_normal_term_against_reference_and_finite_differences(
    potato: at.ObjectModel, ball_scene: tuple, radius: float, use_rays: bool
) -> None:
    truth, (centres, origins, directions) = ball_scene
    contacts = centres
    if not radius:  # the point probe's hits on the rays that have one
        hits = potato.intersect(origins, directions, truth)
        contacts, origins, directions = hits.locations[hits.hit], origins[hits.hit], directions[hits.hit]
    normals = _noisy(
        _true_normals(potato, truth, origins, directions, radius), 0.05, np.random.default_rng(1)
    )
    normals[3] = np.nan  # one contact without a normal
    touches = make_touches(contacts, origins, directions, noise=0.002, normals=normals, normal_noise=0.1)
    prior = PosePrior(truth, 0.3, 0.05)
    options = HypothesesOptions()
    like = Likelihood(potato, prior, touches, options, radius)
    rng = np.random.default_rng(0)
    rot = so3.exp(rng.normal(scale=[[0.01], [0.05], [0.5]] * np.ones((3, 3)))) @ truth.rotation
    u = truth.translation + rot @ potato.centroid + rng.normal(scale=0.003, size=(3, 3))
    compiled = like.system(rot, u, use_rays)
    expected = reference.normal_equations(reference.evaluate(like, rot, u, use_rays))
    np.testing.assert_allclose(compiled.cost, expected.cost, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(compiled.a, expected.a, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(compiled.b, expected.b, rtol=1e-8, atol=1e-6)
    without = Likelihood(
        potato, prior, make_touches(contacts, origins, directions, noise=0.002), options, radius
    )
    assert np.all(compiled.cost > without.system(rot, u, use_rays).cost)
    # The gradient of the compiled cost, normals included (no contact capped at 1 m noise), on the
    # contacts whose ball touches a face: across an edge the touched triangle, and so its normal, jumps.
    if radius:
        moved = raycast.rays_in_frames(rot[:1], u[:1], potato.centroid, origins, directions)
        on_face = potato.sweep(*moved, radius).feature == FACE
        contacts, origins, directions, normals = (
            a[on_face] for a in (contacts, origins, directions, normals)
        )
        assert len(contacts) >= 3
    loose = make_touches(contacts, origins, directions, noise=1.0, normals=normals, normal_noise=1.0)
    like = Likelihood(potato, prior, loose, options, radius)
    system = like.system(rot[:1], u[:1], use_rays)
    numeric = np.empty(6)
    h = 1e-7
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        plus = like.system(so3.exp(delta[:3])[None] @ rot[:1], u[:1] + delta[3:], use_rays, system.matches)
        minus = like.system(so3.exp(-delta[:3])[None] @ rot[:1], u[:1] - delta[3:], use_rays, system.matches)
        numeric[k] = (plus.cost[0] - minus.cost[0]) / (2 * h)
    np.testing.assert_allclose(system.b[0], numeric, rtol=1e-4, atol=1e-6)


def test_normals_in_the_session_and_its_file(
    potato: at.ObjectModel, ball_scene: tuple, tmp_path: Path
) -> None:
    truth, (centres, origins, directions) = ball_scene
    normals = _noisy(
        _true_normals(potato, truth, origins, directions, RADIUS), 0.03, np.random.default_rng(2)
    )
    start = pose_from_rotvec([0.32, -0.15, 0.45], [0.11, 0.19, 0.06])
    session = at.TouchSession(potato, start, probe_radius=RADIUS, default_noise=0.002)
    session.add_contacts(
        centres[:6], origins=origins[:6], directions=directions[:6], normals=normals[:6], normal_noise=0.05
    )
    for k in range(6, len(centres)):
        session.add_contact(
            centres[k], origin=origins[k], direction=directions[k], normal=normals[k], normal_noise=0.05
        )
    path = tmp_path / "normals.json"
    session.save(path)
    again = at.TouchSession.load(path, potato)
    np.testing.assert_array_equal(again.estimate.pose.quaternion, session.estimate.pose.quaternion)
    with pytest.raises(InputError, match="towards the probe"):
        session.add_contact(centres[0], origin=origins[0], direction=directions[0], normal=-normals[0])
    with pytest.raises(InputError, match="unit vector"):
        session.add_contact(centres[0], origin=origins[0], direction=directions[0], normal=2 * normals[0])
    with pytest.raises(InputError, match="at most pi"):
        session.add_contact(centres[0], normal=normals[0], normal_noise=10.0)
    assert len(session.contacts) == len(centres)  # the refused contacts left nothing behind


def test_normals_sharpen_the_orientation(potato: at.ObjectModel) -> None:
    """Few touches: with good normals, the bank's rotation covariance shrinks (rank-3 touches)."""
    truth = pose_from_rotvec([0.2, -0.1, 0.3], [0.05, 0.0, 0.02])
    start = pose_from_rotvec([0.25, -0.05, 0.35], [0.055, 0.004, 0.018])
    centres, origins, directions = _ball_touches(potato, truth, 6, 0.001, seed=5)
    normals = _noisy(
        _true_normals(potato, truth, origins, directions, RADIUS), 0.02, np.random.default_rng(3)
    )
    spread = {}
    for given in (False, True):
        session = at.TouchSession(potato, start, probe_radius=RADIUS, default_noise=0.001)
        extra = {"normals": normals, "normal_noise": 0.02} if given else {}
        session.add_contacts(centres, origins=origins, directions=directions, **extra)
        spread[given] = float(np.trace(session.estimate.covariance[:3, :3]))
    assert spread[True] < 0.5 * spread[False]


def test_rank_three_look_ahead_and_floor_with_normals(potato: at.ObjectModel, ball_scene: tuple) -> None:
    from activetouch.planning.models import GaussianModel

    truth, (centres, origins, directions) = ball_scene
    sd = 0.1
    prior = PosePrior(truth, 0.3, 0.05)
    sampler = CandidateSampler(potato, 20, probe_radius=RADIUS)
    cands = sampler.draw(truth, np.random.default_rng(7))
    options = HypothesesOptions()
    plain = GaussianModel(potato, 0.002, options, probe_radius=RADIUS).lookahead(truth, centres, prior, cands)
    normal = GaussianModel(potato, 0.002, options, sd, RADIUS).lookahead(truth, centres, prior, cands)
    # The posterior is the inverse of the information plus the ray's row and the normal's two.
    for b in (0, 7):
        n = cands.normals[b]
        extra = np.zeros((6, 6))
        extra[:3, :3] = (np.eye(3) - np.outer(n, n)) / sd**2
        expected = np.linalg.inv(plain.info + np.outer(plain.rows[b], plain.rows[b]) + extra)
        np.testing.assert_allclose(normal.post[b], expected, rtol=1e-8, atol=1e-14)
    # dopt is the log-determinant ratio, computed directly, normals or not.
    for look in (plain, normal):
        direct = 0.5 * (np.linalg.slogdet(look.cov)[1] - np.linalg.slogdet(look.post)[1])
        np.testing.assert_allclose(look.scores("dopt", 0.3), direct, rtol=1e-8)
    assert np.all(normal.scores("dopt", 0.3) > plain.scores("dopt", 0.3))
    # The floor: a normal adds kappa (I - n n^T), n's derivative under a rotation being -[n]x.
    hits = potato.intersect(origins, directions, truth, radius=RADIUS)
    keep = hits.hit
    with_n = cramer_rao(
        potato, truth, origins[keep], directions[keep], 0.002, probe_radius=RADIUS, normal_noise=sd
    )
    without = cramer_rao(potato, truth, origins[keep], directions[keep], 0.002, probe_radius=RADIUS)
    face = potato.face_normals[hits.triangles[keep]] @ truth.rotation.T
    numeric = np.zeros((3, 3))
    h = 1e-6
    for f in face:
        jac = np.stack([(so3.exp(h * e) @ f - so3.exp(-h * e) @ f) / (2 * h) for e in np.eye(3)], axis=1)
        numeric += jac.T @ jac / sd**2
    added = np.linalg.inv(with_n) - np.linalg.inv(without)
    np.testing.assert_allclose(added[:3, :3], numeric, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(added[3:], 0.0, atol=1e-6 * np.abs(added).max())


def test_contacts_file_with_normals(potato: at.ObjectModel, ball_scene: tuple, tmp_path: Path) -> None:
    from activetouch.files import read_contact_normals

    truth, (centres, origins, directions) = ball_scene
    normals = _true_normals(potato, truth, origins, directions, RADIUS)
    csv = tmp_path / "with_normals.csv"
    lines = ["x,y,z,ox,oy,oz,dx,dy,dz,nx,ny,nz,normal_noise"]
    for k, (c, o, d, n) in enumerate(zip(centres, origins, directions, normals, strict=True)):
        cells = ",".join(f"{v:.17g}" for v in (*c, *o, *d))
        lines.append(cells + (",,,," if k == 4 else "," + ",".join(f"{v:.17g}" for v in n) + ",0.05"))
    csv.write_text("\n".join(lines) + "\n")
    read, sd = read_contact_normals(csv)
    assert np.isnan(read[4]).all() and np.isnan(sd[4]) and np.allclose(read[:4], normals[:4])
    start = pose_from_rotvec([0.32, -0.15, 0.45], [0.11, 0.19, 0.06])
    # The command's prior, as it states it (s.d. per axis).
    prior = PosePrior(start, math.radians(30.0 / 3**0.5), 0.05 / 3**0.5)
    session = at.TouchSession(potato, start, prior=prior, probe_radius=RADIUS, default_noise=0.002)
    session.add_contacts(centres, origins=origins, directions=directions, normals=read, normal_noise=sd)
    pose_file = tmp_path / "start.json"
    pose_file.write_text(json.dumps(start.to_dict()))
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(
            [
                "estimate",
                "--mesh",
                "potato",
                "--contacts",
                str(csv),
                "--initial-pose",
                str(pose_file),
                "--noise",
                "0.002",
                "--probe-radius",
                str(RADIUS),
                "--json",
            ]
        )
    assert code == 0, buffer.getvalue()
    printed = json.loads(buffer.getvalue())
    np.testing.assert_allclose(
        printed["estimate"]["pose"]["quaternion"], session.estimate.pose.quaternion, atol=1e-12
    )
    bad = tmp_path / "partial.csv"
    bad.write_text("x,y,z,nx,ny\n0,0,0,1,0\n")
    with pytest.raises(InputError, match="all three of nx, ny, nz"):
        read_contact_normals(bad)


def test_a_ball_touching_at_its_start_predicts_the_origin_at_any_angle(
    potato: at.ObjectModel, ball_scene: tuple
) -> None:
    # Rays that start with the ball already in contact (its centre 2-4 mm off the surface,
    # within the radius), at angles down to grazing: the sweep's travel is 0, and the
    # contact, reported at the origin, costs ½ (λ_obs / σ)² at every pose that keeps the
    # ball touching there, with no slope (it was scored point-to-plane where the angle
    # grazed: a penalty for how deep the start lay).
    truth, (centres, origins, directions) = ball_scene
    rng = np.random.default_rng(3)
    pick = rng.choice(len(potato.surface_points), 4, replace=False)
    p = truth.apply(potato.surface_points[pick])
    n = potato.surface_normals[pick] @ truth.rotation.T
    start = p + n * np.array([0.002, 0.003, 0.004, 0.0035])[:, None]
    tangent = np.cross(n, rng.normal(size=(4, 3)))
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    tilt = np.radians([10.0, 45.0, 80.0, 88.0])[:, None]
    d = -np.cos(tilt) * n + np.sin(tilt) * tangent
    lam_obs = np.array([0.0003, -0.0002, 0.0001, 0.0])
    touches = make_touches(
        np.concatenate([centres, start + lam_obs[:, None] * d]),
        np.concatenate([origins, start]),
        np.concatenate([directions, d]),
        noise=0.002,
    )
    centre = truth.translation + truth.rotation @ potato.centroid
    # Inside an unknown orientation's box the prior costs nothing: the contacts alone.
    prior = PosePrior.unknown_orientation(centre, 0.05)
    exact = HypothesesOptions(outlier_rate=0.0)
    like = Likelihood(potato, prior, touches, exact, RADIUS)
    rot = np.stack([truth.rotation, so3.exp(np.array([0.0, 0.0, 0.004])) @ truth.rotation])
    u = np.stack([centre, centre + 0.0005])
    moved_o, moved_d = raycast.rays_in_frames(rot, u, potato.centroid, like.ray_origins, like.ray_directions)
    assert np.all(potato.sweep(moved_o, moved_d, RADIUS).distance.reshape(2, -1)[:, -4:] == 0.0)
    compiled = like.system(rot, u, True)
    expected = reference.normal_equations(reference.evaluate(like, rot, u, True))
    np.testing.assert_allclose(compiled.cost, expected.cost, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(compiled.a, expected.a, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(compiled.b, expected.b, rtol=1e-8, atol=1e-6)
    # The four starts alone: the closed form at both poses, and no information (the
    # prior's own regularising rows are all there is: one start alone gives the same).
    starts = np.arange(len(centres), len(centres) + 4)
    system = Likelihood(potato, prior, touches.subset(starts), exact, RADIUS).system(rot, u, True)
    np.testing.assert_allclose(system.cost, 0.5 * np.sum((lam_obs / 0.002) ** 2), rtol=1e-9)
    one = Likelihood(potato, prior, touches.subset(starts[-1:]), exact, RADIUS).system(rot, u, True)
    np.testing.assert_array_equal(system.a, one.a)
    np.testing.assert_array_equal(system.b, one.b)
