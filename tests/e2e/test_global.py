"""Global localization: even rotations, the unknown-orientation prior, the coarse-to-fine search."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.errors import InputError
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.estimation.hypotheses import HypothesisFilter
from activetouch.estimation.log import EvidenceLog
from activetouch.estimation.prior import BOX_WALL, UNIFORM_ROTATION_VARIANCE, PosePrior
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import run_episode
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.geometry.sampling import super_fibonacci, uniform_rotations
from activetouch.planning.candidates import CandidateSampler
from activetouch.planning.floor import cramer_rao, floor_rms
from activetouch.report import metrics
from activetouch.sensors import SimulatedSensor, random_touch
from tests.loop import touch_until


def _nearest_neighbour_angles(q: np.ndarray) -> np.ndarray:
    dots = np.abs(q @ q.T)
    np.fill_diagonal(dots, 0.0)
    return 2.0 * np.arccos(np.clip(dots.max(axis=1), -1.0, 1.0))


def _angle_ks(q: np.ndarray, centre: np.ndarray) -> float:
    """Kolmogorov-Smirnov distance of the angles to ``centre`` from the uniform law (a - sin a) / pi."""
    angles = np.sort(2.0 * np.arccos(np.clip(np.abs(q @ centre), 0.0, 1.0)))
    cdf = (angles - np.sin(angles)) / math.pi
    n = len(angles)
    return float(max(np.max(np.arange(1, n + 1) / n - cdf), np.max(cdf - np.arange(n) / n)))


def test_super_fibonacci_is_even_and_uniform_against_independent_draws() -> None:
    n = 2048
    even = super_fibonacci(n)
    np.testing.assert_allclose(np.linalg.norm(even, axis=1), 1.0, atol=1e-12)
    rng = np.random.default_rng(0)
    iid = rng.standard_normal((n, 4))
    iid /= np.linalg.norm(iid, axis=1, keepdims=True)
    nn_even, nn_iid = _nearest_neighbour_angles(even), _nearest_neighbour_angles(iid)
    # Even spacing: the nearest-neighbour angles barely vary, where independent draws clump.
    assert nn_even.std() / nn_even.mean() < 0.5 * nn_iid.std() / nn_iid.mean()
    assert nn_even.min() > 5.0 * nn_iid.min()
    assert nn_even.min() > 0.8 * nn_even.mean()
    # Uniform: the angle to any rotation follows (a - sin a) / pi, far closer than the
    # 1 % critical KS distance 1.63 / sqrt(n) of independent draws.
    for centre in [np.array([1.0, 0.0, 0.0, 0.0]), *iid[:4]]:
        assert _angle_ks(even, centre) < 0.5 * 1.63 / math.sqrt(n)
    # A set bunched near the identity fails the same test.
    bunched = quaternion_from_matrix(so3.exp(rng.normal(scale=0.8, size=(n, 3))))
    assert _angle_ks(bunched, np.array([1.0, 0.0, 0.0, 0.0])) > 1.63 / math.sqrt(n)


def test_uniform_rotations_keep_the_spacing_and_differ_by_seed() -> None:
    a = uniform_rotations(np.random.default_rng(1), 512)
    b = uniform_rotations(np.random.default_rng(2), 512)
    np.testing.assert_allclose(a @ np.swapaxes(a, 1, 2), np.broadcast_to(np.eye(3), a.shape), atol=1e-12)
    qa, qb = quaternion_from_matrix(a), quaternion_from_matrix(b)
    np.testing.assert_allclose(
        np.sort(_nearest_neighbour_angles(qa)),
        np.sort(_nearest_neighbour_angles(super_fibonacci(512))),
        atol=1e-9,
    )
    assert not np.allclose(qa, qb)


def test_unknown_orientation_prior_cost_samples_and_round_trip() -> None:
    centroid = np.array([0.01, -0.02, 0.03])
    prior = PosePrior.unknown_orientation([0.4, 0.0, 0.1], [0.05, 0.02, 0.03])
    assert not prior.orientation_known and prior.is_box
    rot, u = prior.sample(np.random.default_rng(0), 4000, centroid)
    assert np.all(np.abs(u - prior.centre) <= prior.half_extent)
    # Uniform in the box: per-axis variance h^2 / 3; rotation-vector variance pi^2/9 + 2/3.
    np.testing.assert_allclose(u.var(axis=0), prior.half_extent**2 / 3, rtol=0.08)
    np.testing.assert_allclose(so3.log(rot).var(axis=0), UNIFORM_ROTATION_VARIANCE, rtol=0.08)
    # Flat inside, a Gaussian wall of BOX_WALL outside: closed form at 4 mm beyond +x.
    inside = u[:3] - rot[:3] @ centroid
    np.testing.assert_allclose(prior.cost(rot[:3], inside, centroid), 0.0)
    outside_u = prior.centre + np.array([0.054, 0.0, 0.0])
    cost = prior.cost(rot[:1], (outside_u - rot[0] @ centroid)[None], centroid)
    assert cost[0] == pytest.approx(0.5 * (0.004 / BOX_WALL) ** 2)
    again = PosePrior.from_dict(json.loads(json.dumps(prior.to_dict())))
    np.testing.assert_array_equal(again.half_extent, prior.half_extent)
    np.testing.assert_array_equal(again.centre, prior.centre)
    gaussian = PosePrior.unknown_orientation([0.0, 0.0, 0.0], translation_sd=0.02)
    back = PosePrior.from_dict(gaussian.to_dict())
    assert not back.is_box and np.allclose(back.wall, 0.02)
    # A Gaussian position is exactly that: cost |u - c|^2 / (2 sd^2).
    shift = np.array([[0.01, -0.02, 0.005]])
    eye = np.eye(3)[None]
    assert gaussian.cost(eye, shift, np.zeros(3))[0] == pytest.approx(0.5 * np.sum(shift**2) / 0.02**2)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"centre": [0.0, 0.0], "half_extent": 0.05}, r"shape \(3,\)"),
        ({"centre": [0.0, 0.0, 0.0]}, "either half_extent or translation_sd"),
        ({"centre": [0.0, 0.0, 0.0], "half_extent": 0.05, "translation_sd": 0.01}, "either"),
        ({"centre": [0.0, 0.0, 0.0], "half_extent": -0.05}, "positive metres"),
        ({"centre": [0.0, np.nan, 0.0], "half_extent": 0.05}, "centre"),
    ],
)
def test_unknown_orientation_prior_rejects_bad_input(kwargs: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        PosePrior.unknown_orientation(**kwargs)


def _global_run(
    model: at.ObjectModel, seed: int, noise: float, assumed_noise: float, touches: int, symmetry: bool = True
) -> tuple[at.Pose, object, list[object]]:
    rng = np.random.default_rng(seed)
    truth = at.Pose(quaternion_from_matrix(uniform_rotations(rng, 1)[0]), rng.uniform(-0.1, 0.1, 3))
    centroid = truth.translation + truth.rotation @ model.centroid
    prior = PosePrior.unknown_orientation(centroid + rng.uniform(-0.05, 0.05, 3), 0.05)
    sensor = SimulatedSensor(model, truth, noise, rng)
    sampler, log = CandidateSampler(model, 1), EvidenceLog()
    bank = HypothesisFilter(model, prior, HypothesesOptions(symmetry=symmetry), seed=seed)
    beliefs = []
    while len(log.contacts) < touches:
        if random_touch(sensor, sampler, prior, rng, log) is not None:
            beliefs.append(bank.update(log.touches(assumed_noise)))
    return truth, beliefs[-1], beliefs


@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_global_case_finds_the_pose(potato: at.ObjectModel, seed: int) -> None:
    """No orientation, ±50 mm of position, 20 exact random touches: the pose, and the confidence to say so."""
    truth, belief, beliefs = _global_run(potato, seed, 0.0, 1e-4, 20)
    assert metrics.rotation_error_deg(belief.pose, truth) < 0.1
    assert metrics.position_error(belief.pose, truth) < 1e-4
    assert belief.confidence > 0.9 and belief.fit.ok
    # Before the contacts fix the pose the bank does not claim to know it.
    assert beliefs[2].confidence < 0.5


def test_a_symmetric_object_is_known_up_to_its_group_and_says_so() -> None:
    """A cuboid has four rotations onto itself: they are one pose, and the estimate is sure of it.

    With the group switched off (``HypothesesOptions(symmetry=False)``) the same touches
    leave the modes at the truth's equivalents and the confidence split among them.
    """
    box = trimesh.creation.box(extents=(0.15, 0.08, 0.04))
    model = at.ObjectModel(np.asarray(box.vertices), np.asarray(box.faces), name="cuboid")
    group = model.symmetry
    assert len(group.rotations) == 4 and not group.continuous
    # Seeds whose random touches pin the position (seed 0 leaves 27 mm free along a face).
    for seed in (1, 2):
        truth, belief, _ = _global_run(model, seed, 0.001, 0.001, 20)
        assert belief.fit.ok and belief.confident
        assert belief.modes[0].weight > 0.9
        # Right up to the group, and reported at the equivalent nearest the prior's rotation.
        assert math.degrees(group.angle(belief.rotation[None], truth.rotation)[0]) < 3.0
        equivalents = truth.rotation @ group.rotations
        chosen = int(np.argmin(so3.angle(np.swapaxes(equivalents, 1, 2) @ belief.rotation)))
        nearest_identity = int(np.argmin(so3.angle(equivalents)))
        assert chosen == nearest_identity
        assert belief.to_dict()["symmetry"]["label"] == "4 rotations"
        _, off, _ = _global_run(model, seed, 0.001, 0.001, 20, symmetry=False)
        assert off.confidence < 0.9 and len(off.modes) >= 2


def test_a_global_episode_records_its_prior_and_refuses_tiqf(potato: at.ObjectModel, tmp_path: Path) -> None:
    config = ExperimentConfig(
        object="potato",
        runs=1,
        touches=8,
        random_touches=5,
        policies=("mi",),
        estimators=("hypotheses",),
        init_rotation_deg=180.0,
    )
    rows = run_episode(potato, config, "mi", 0, "hypotheses")
    assert [int(r["touch"]) for r in rows] == [5, 6, 7, 8]
    assert all(0.0 <= float(r["confidence"]) <= 1.0 for r in rows)
    assert config.global_search and config.to_dict()["init_rotation_deg"] == 180.0
    with pytest.raises(InputError, match="needs the hypotheses estimator"):
        ExperimentConfig(init_rotation_deg=180.0, estimators=("tiqf", "hypotheses"))
    with pytest.raises(InputError, match="at most 180"):
        ExperimentConfig(init_rotation_deg=200.0, estimators=("hypotheses",))


def test_episode_errors_go_to_the_nearest_symmetric_equivalent(tmp_path: Path) -> None:
    path = tmp_path / "cuboid.stl"
    trimesh.creation.box(extents=(0.15, 0.08, 0.04)).export(path)
    model = at.ObjectModel.load(path)
    base = {"object": str(path), "runs": 3, "touches": 10, "random_touches": 5, "estimators": ("hypotheses",)}
    config = ExperimentConfig(**base, policies=("random",), init_rotation_deg=180.0)
    plain = ExperimentConfig(**base, policies=("random",), init_rotation_deg=180.0, symmetry=False)
    with_sym = [r for run in range(3) for r in run_episode(model, config, "random", run, "hypotheses")]
    without = [r for run in range(3) for r in run_episode(model, plain, "random", run, "hypotheses")]
    a = np.array([r["rotation_error_deg"] for r in with_sym])
    b = np.array([r["rotation_error_deg"] for r in without])
    assert np.all(a <= b + 1e-9) and np.any(a < b - 90.0)  # some estimate was a half turn away
    # No rotation is farther than 120 deg from all four: max_i |q_i| >= 1/2 for a unit quaternion.
    assert np.max(a) <= 120.0 + 1e-6


def _global_session_scene() -> tuple[at.Pose, PosePrior]:
    truth = at.Pose.from_rotvec([2.1, -0.7, 1.4], [0.02, -0.03, 0.1])
    return truth, PosePrior.unknown_orientation([0.03, -0.02, 0.12], 0.05)


def test_a_session_localizes_with_no_initial_pose_and_reloads_exactly(
    potato: at.ObjectModel, tmp_path: Path
) -> None:
    truth, prior = _global_session_scene()
    centroid = truth.translation + truth.rotation @ potato.centroid
    assert np.all(np.abs(centroid - prior.centre) <= prior.half_extent)
    session = at.TouchSession(potato, None, prior=prior, criterion="mi", seed=2)
    sensor = SimulatedSensor(potato, truth, 0.001, np.random.default_rng(3))
    touch_until(session, sensor, 20, noise=0.001)
    estimate = session.estimate
    # Within three times the Cramér-Rao floor of the touches it took (about 1.1° here).
    rays = session.evidence.rays
    floor_deg, _ = floor_rms(
        cramer_rao(potato, truth, rays[:, :3], rays[:, 3:], 0.001, prior), truth, potato.centroid
    )
    assert metrics.rotation_error_deg(estimate.pose, truth) < 3.0 * floor_deg
    assert estimate.confidence > 0.5
    path = session.save(tmp_path / "global.json")
    assert json.loads(path.read_text())["spec"]["initial_pose"] is None
    again = at.TouchSession.load(path, potato)
    assert not again.prior.orientation_known
    np.testing.assert_array_equal(again.estimate.quaternion, estimate.quaternion)
    np.testing.assert_array_equal(again.propose().origin, session.propose().origin)


def test_a_session_names_what_an_unknown_orientation_excludes(potato: at.ObjectModel) -> None:
    truth, prior = _global_session_scene()
    with pytest.raises(InputError, match="has no initial pose"):
        at.TouchSession(potato, truth, prior=prior)
    with pytest.raises(InputError, match="initial_pose is needed"):
        at.TouchSession(potato, None)
    with pytest.raises(InputError, match="needs the hypotheses estimator"):
        at.TouchSession(potato, None, prior=prior, estimator="tiqf")
    session = at.TouchSession(potato, None, prior=prior)
    with pytest.raises(InputError, match="beyond the prior's box"):
        session.add_contact([3.0, 0.0, 0.1])


def test_the_command_line_estimates_inside_a_box(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from activetouch.cli import main

    truth, prior = _global_session_scene()
    rng = np.random.default_rng(5)
    sensor, sampler, log = (
        SimulatedSensor(potato, truth, 0.001, rng),
        CandidateSampler(potato, 1),
        EvidenceLog(),
    )
    while len(log.contacts) < 20:
        random_touch(sensor, sampler, prior, rng, log)
    rays = log.rays
    table = np.hstack([log.contacts, rays])
    contacts = tmp_path / "contacts.csv"
    np.savetxt(contacts, table, delimiter=",", header="x,y,z,ox,oy,oz,dx,dy,dz", comments="", fmt="%.17g")
    box = ",".join(str(v) for v in [*prior.centre, 0.05])
    capsys.readouterr()
    assert main(["estimate", "--mesh", "potato", "--contacts", str(contacts), "--box", box, "--json"]) == 0
    reply = json.loads(capsys.readouterr().out)
    pose = at.Pose.from_dict(reply["estimate"]["pose"])
    assert metrics.rotation_error_deg(pose, truth) < 5.0
    # Both or neither of --box and --initial-pose is refused in one line.
    assert main(["estimate", "--mesh", "potato", "--contacts", str(contacts)]) == 2
    assert "--box" in capsys.readouterr().err
    far = ",".join(str(v) for v in [*(prior.centre + np.array([2.0, 0.0, 0.0])), 0.05])
    assert main(["estimate", "--mesh", "potato", "--contacts", str(contacts), "--box", far]) == 2
    assert "beyond the prior's box" in capsys.readouterr().err
