"""The hypotheses estimator: likelihood derivatives, convergence, misses, determinism, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

import activetouch as at
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.hypotheses import HypothesisFilter, estimate_pose
from activetouch.estimation.likelihood import Likelihood, lm_proposal
from activetouch.estimation.prior import PosePrior
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.report import metrics
from activetouch.sensors import SimulatedSensor
from tests import reference
from tests.helpers import lopsided_box, pose_from_rotvec, touch_randomly
from tests.loop import touch_until


def test_so3_maps_are_inverse() -> None:
    rng = np.random.default_rng(0)
    phi = rng.normal(size=(200, 3))
    phi *= (rng.uniform(0, math.pi - 1e-3, 200) / np.linalg.norm(phi, axis=1))[:, None]
    phi[:3] = [[0, 0, 0], [1e-9, 0, 0], [0, 0, math.pi - 1e-6]]
    np.testing.assert_allclose(so3.log(so3.exp(phi)), phi, atol=1e-8)
    # Rodrigues against SciPy's independent implementation.
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(so3.exp(phi), Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)


def test_left_jacobian_inverse_against_finite_differences() -> None:
    rng = np.random.default_rng(1)
    for phi in rng.normal(scale=0.8, size=(5, 3)):
        numeric = np.empty((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = 1e-6
            numeric[:, k] = (so3.log(so3.exp(d) @ so3.exp(phi)) - so3.log(so3.exp(-d) @ so3.exp(phi))) / 2e-6
        np.testing.assert_allclose(so3.left_jacobian_inverse(phi), numeric, atol=1e-6)


@pytest.fixture(scope="module")
def scene(potato: at.ObjectModel) -> tuple:
    truth = pose_from_rotvec([0.3, -0.2, 0.5], [0.1, 0.2, 0.05])
    return truth, touch_randomly(potato, truth, 12, 0.003, seed=3)


@pytest.mark.parametrize("use_rays", [True, False])
def test_residual_jacobian_against_finite_differences(
    potato: at.ObjectModel, scene: tuple, use_rays: bool
) -> None:
    truth, (contacts, origins, directions, _) = scene
    # sigma = 1 m keeps every contact below the cost cap, so no row is zeroed; the sensor
    # model's rows, without the outlier mixture's weights (which depend on the pose).
    touches = make_touches(contacts, origins, directions, noise=1.0)
    prior = PosePrior(pose_from_rotvec([0.25, -0.15, 0.45], [0.11, 0.19, 0.06]), 0.3, 0.05)
    like = Likelihood(potato, prior, touches, HypothesesOptions(outlier_rate=0.0))
    rot = so3.exp(np.array([[0.02, 0.01, -0.03]])) @ truth.rotation[None]
    u = truth.translation[None] + truth.rotation @ potato.centroid + [[0.002, -0.001, 0.001]]
    lin = reference.evaluate(like, rot, u, use_rays)
    numeric = np.empty_like(lin.jacobian[0])
    h = 1e-7
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        plus = reference.evaluate(like, so3.exp(delta[:3])[None] @ rot, u + delta[3:], use_rays)
        minus = reference.evaluate(like, so3.exp(-delta[:3])[None] @ rot, u - delta[3:], use_rays)
        numeric[:, k] = (plus.residual[0] - minus.residual[0]) / (2 * h)
    # Rows whose hit changed triangle (or nearest sample) are not differentiable there; all others are.
    smooth = np.all(np.abs(numeric) < 1e3, axis=1)
    assert smooth.sum() >= len(smooth) - 2
    np.testing.assert_allclose(lin.jacobian[0][smooth], numeric[smooth], rtol=1e-4, atol=1e-5)
    if use_rays:
        # The observed distance along the ray at the truth matches the prediction up to the noise.
        at_truth = reference.evaluate(like, truth.rotation[None], u - [[0.002, -0.001, 0.001]], True)
        assert np.all(np.abs(at_truth.residual[0, : len(contacts)]) < 0.02)


def test_noise_free_episode_converges(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.4, 0.1, -0.3], [0.0, 0.1, 0.2])
    contacts, origins, directions, misses = touch_randomly(potato, truth, 20, 0.0, seed=4)
    initial = at.Pose(
        quaternion_from_matrix(so3.exp(np.radians([15.0, -10.0, 12.0])) @ truth.rotation),
        truth.translation + np.array([0.02, -0.015, 0.01]),
    )
    touches = make_touches(
        contacts,
        origins,
        directions,
        noise=1e-4,
        miss_origins=np.array([m[0] for m in misses]).reshape(-1, 3),
        miss_directions=np.array([m[1] for m in misses]).reshape(-1, 3),
    )
    prior = PosePrior.uniform(initial, math.radians(30), 0.05)
    belief = estimate_pose(potato, touches, prior, HypothesesOptions(iterations=30), seed=0)
    assert metrics.rotation_error_deg(belief.pose, truth) < 0.1
    assert metrics.position_error(belief.pose, truth) < 1e-4
    assert belief.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(belief.covariance) > 0)
    assert belief.weights.sum() == pytest.approx(1.0) and belief.weights[0] == belief.weights.max()


def test_a_missed_ray_removes_the_hypothesis_it_contradicts() -> None:
    model = lopsided_box()
    truth = at.Pose.identity()
    flipped = at.Pose(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))  # 180 deg about z
    # Three downward touches on the slab's middle: the same contacts under both poses.
    origins = np.array([[0.0, -0.02, 0.2], [0.02, 0.02, 0.2], [-0.02, 0.01, 0.2]])
    down = np.tile([0.0, 0.0, -1.0], (3, 1))
    contacts = model.intersect(origins, down, truth).locations
    # A sideways ray at the block's height, through where the flipped pose puts the block.
    miss_o, miss_d = np.array([[-0.05, -0.2, 0.02]]), np.array([[0.0, 1.0, 0.0]])
    assert not model.intersect(miss_o, miss_d, truth).hit[0]
    assert model.intersect(miss_o, miss_d, flipped).hit[0]
    # Centred half-way (90 deg about z), so that the prior cannot decide between the two.
    half = math.sqrt(0.5)
    prior = PosePrior(at.Pose(np.array([half, 0.0, 0.0, half]), np.zeros(3)), 1.0, 1.0)
    options = HypothesesOptions(initial_hypotheses=1, keep=1, fresh=0, prefit_iterations=0, iterations=0)
    rot = np.stack([flipped.rotation, truth.rotation])
    u = np.zeros((2, 3)) + rot @ model.centroid

    def best(touches: at.Touches) -> np.ndarray:
        filt = HypothesisFilter(model, prior, options)
        filt._rot, filt._u = rot, u  # a bank holding exactly the two candidates, flipped first
        return filt.update(touches).pose.rotation

    without = make_touches(contacts, origins, down, noise=0.002)
    costs = Likelihood(model, prior, without, options).system(rot, u, True).cost
    assert costs[0] == pytest.approx(costs[1], abs=1e-6)
    assert np.allclose(best(without), flipped.rotation)  # a tie keeps the first
    with_miss = make_touches(
        contacts, origins, down, noise=0.002, miss_origins=miss_o, miss_directions=miss_d
    )
    costs_miss = Likelihood(model, prior, with_miss, options).system(rot, u, True).cost
    assert costs_miss[0] - costs[0] == pytest.approx(options.miss_penalty)
    assert costs_miss[1] == pytest.approx(costs[1])
    assert np.allclose(best(with_miss), truth.rotation)


def test_incremental_replay_is_exact_and_agrees_with_a_fresh_bank_in_one_basin(
    potato: at.ObjectModel,
) -> None:
    # Incremental and rebuilt banks draw different hypotheses by construction (the
    # incremental one carries its best across touches), so they agree bit for bit only
    # on a replay; where one basin dominates they agree on the pose.
    truth = pose_from_rotvec([-0.2, 0.3, 0.1], [0.05, 0.0, 0.1])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 15, 0.0005, seed=6)
    initial = at.Pose(
        quaternion_from_matrix(so3.exp(np.radians([5.0, -4.0, 3.0])) @ truth.rotation),
        truth.translation + np.array([0.005, 0.0, -0.004]),
    )
    prior = PosePrior(initial, math.radians(5), 0.01)

    def incremental() -> at.PoseBelief:
        filt = HypothesisFilter(potato, prior, seed=2)
        for n in range(3, 16):
            belief = filt.update(make_touches(contacts[:n], origins[:n], directions[:n], noise=0.0005))
        return belief

    a, b = incremental(), incremental()
    assert np.array_equal(a.quaternion, b.quaternion) and np.array_equal(a.scores, b.scores)
    fresh = estimate_pose(potato, make_touches(contacts, origins, directions, noise=0.0005), prior, seed=2)
    assert metrics.rotation_error_deg(a.pose, fresh.pose) < 0.05
    assert metrics.position_error(a.pose, fresh.pose) < 5e-5
    assert not a.ambiguous


def test_settled_hypotheses_stop_costing_and_leave_the_estimate_alone(
    potato: at.ObjectModel, scene: tuple, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Each hypothesis' refinement depends on itself alone, and the ones within
    # settle_nats of the best never settle: one estimate is the same pose with or
    # without settling, at a fraction of the evaluations.
    truth, (contacts, origins, directions, misses) = scene
    miss_o, miss_d = (np.array([m[k] for m in misses]).reshape(-1, 3) for k in (0, 1))
    touches = make_touches(
        contacts, origins, directions, noise=0.003, miss_origins=miss_o, miss_directions=miss_d
    )
    prior = PosePrior(pose_from_rotvec([0.5, -0.4, 0.7], [0.12, 0.17, 0.07]), 0.4, 0.05)
    evaluated: list[int] = []
    system = Likelihood.system

    def counting(self, rot, u, use_rays, guess=None, want_outliers=False):  # type: ignore[no-untyped-def]
        evaluated.append(len(u))
        return system(self, rot, u, use_rays, guess, want_outliers)

    monkeypatch.setattr(Likelihood, "system", counting)
    beliefs, costs = [], []
    for patience in (0, 3):
        evaluated.clear()
        options = HypothesesOptions(patience=patience, initial_hypotheses=128)
        beliefs.append(estimate_pose(potato, touches, prior, options, seed=4))
        costs.append(sum(evaluated))
    full, settled = beliefs
    assert metrics.rotation_error_deg(full.pose, truth) < 15.0  # found the object
    assert np.array_equal(settled.quaternion, full.quaternion)
    assert np.array_equal(settled.translation, full.translation)
    assert settled.scores[0] == full.scores[0]
    assert costs[1] < 0.9 * costs[0], costs


def test_calibrated_covariance_on_average(potato: at.ObjectModel) -> None:
    # A consistent 6-D covariance makes the NEES chi-squared(6): the sum over 24 independent
    # runs is chi-squared(144), so the mean lies in its 99 % interval (4.32 to 8.05).
    from scipy.stats import chi2

    runs = 24
    values = []
    for seed in range(runs):
        truth = pose_from_rotvec(list(np.random.default_rng(seed).normal(scale=1.0, size=3)), [0.0, 0.0, 0.1])
        contacts, origins, directions, _ = touch_randomly(potato, truth, 12, 0.003, seed=100 + seed)
        initial = at.Pose(
            quaternion_from_matrix(so3.exp(np.radians([8.0, 5.0, -6.0])) @ truth.rotation),
            truth.translation + np.array([0.01, -0.01, 0.005]),
        )
        belief = estimate_pose(
            potato,
            make_touches(contacts, origins, directions, noise=0.003),
            PosePrior(initial, math.radians(10), 0.02),
            seed=seed,
        )
        values.append(belief.nees(truth))
    low, high = chi2(6 * runs).ppf([0.005, 0.995]) / runs
    assert low < np.mean(values) < high, (np.mean(values), low, high)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda c, o, d: make_touches(c, o, d * 2), "unit vector"),
        (lambda c, o, d: make_touches(c, o + np.array([0.0, 0.05, 0.0]), d, noise=0.001), "from its ray"),
        (lambda c, o, d: make_touches(np.where(np.arange(3) == 1, np.nan, c), o, d), "non-finite"),
        (lambda c, o, d: make_touches(c, o, d, noise=-1.0), "positive"),
        (lambda c, o, d: PosePrior(at.Pose.identity(), 0.0, 0.01), "positive"),
        (lambda c, o, d: PosePrior(at.Pose.identity(), 30.0, 0.01), "radians"),
        (lambda c, o, d: PosePrior(at.Pose.identity(), covariance=-np.eye(6)), "positive definite"),
        (lambda c, o, d: HypothesesOptions(keep=0), "keep"),
    ],
)
def test_bad_inputs_are_named(call, message: str) -> None:  # type: ignore[no-untyped-def]
    c = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]])
    o = c + np.array([0.0, 0.0, 0.1])
    d = np.tile([0.0, 0.0, -1.0], (3, 1))
    with pytest.raises(at.InputError, match=message):
        call(c, o, d)


def test_session_round_trip_with_rays_and_misses(potato: at.ObjectModel, tmp_path) -> None:  # type: ignore[no-untyped-def]
    truth = pose_from_rotvec([0.1, 0.2, 0.3], [0.0, 0.0, 0.1])
    initial = at.Pose(
        quaternion_from_matrix(so3.exp(np.radians([10.0, 0.0, -8.0])) @ truth.rotation),
        truth.translation + np.array([0.01, 0.0, 0.0]),
    )
    sensor = SimulatedSensor(potato, truth, 0.002, np.random.default_rng(5))
    session = at.TouchSession(potato, initial, seed=4, n_candidates=30, source={"mesh": "potato"})
    touch_until(session, sensor, 6)
    session.add_miss(truth.translation + np.array([0.3, 0.0, 0.0]), [1.0, 0.0, 0.0])
    again = at.TouchSession.load(session.save(tmp_path / "s.json"))
    assert again.estimator == "hypotheses" and again.misses == session.misses
    assert np.array_equal(again.estimate.quaternion, session.estimate.quaternion)
    assert np.array_equal(again.estimate.covariance, session.estimate.covariance)
    a, b = session.propose(), again.propose()
    assert np.array_equal(a.origin, b.origin) and a.score == b.score


def _prior_of_kind(kind: str, truth: at.Pose, centroid: np.ndarray) -> PosePrior:
    """A Gaussian prior, or an unknown orientation whose box the true centroid leaves by 5 mm in x."""
    u = truth.translation + truth.rotation @ centroid
    if kind == "gaussian":
        return PosePrior(pose_from_rotvec([0.25, -0.15, 0.45], [0.11, 0.19, 0.06]), 0.3, 0.05)
    if kind == "box":
        return PosePrior.unknown_orientation(u + np.array([0.025, 0.0, -0.01]), [0.02, 0.05, 0.03])
    return PosePrior.unknown_orientation(u + np.array([0.01, -0.02, 0.0]), translation_sd=[0.02, 0.03, 0.01])


@pytest.mark.parametrize("kind", ["gaussian", "box", "position_sd"])
def test_compiled_objective_equals_numpy_reference(potato: at.ObjectModel, scene: tuple, kind: str) -> None:
    truth, (contacts, origins, directions, misses) = scene
    origins = origins.copy()
    directions = directions.copy()
    origins[2] = directions[2] = np.nan  # one contact without its ray
    touches = make_touches(
        contacts,
        origins,
        directions,
        noise=0.003,
        miss_origins=np.array([m[0] for m in misses] + [truth.translation + np.array([0.0, 0.0, 0.3])]),
        miss_directions=np.array([m[1] for m in misses] + [[0.0, 0.0, -1.0]]),
    )
    prior = _prior_of_kind(kind, truth, potato.centroid)
    like = Likelihood(potato, prior, touches, HypothesesOptions())
    rng = np.random.default_rng(0)
    # Hypotheses from near the truth to far off (misses, grazing hits, capped contacts), and near pi.
    rot = so3.exp(rng.normal(scale=[[0.02], [0.2], [1.0], [3.0]] * np.ones((4, 3)))) @ truth.rotation
    rot = np.concatenate([rot, so3.exp(np.array([[0.0, 0.0, math.pi - 1e-4]])) @ truth.rotation[None]])
    u = truth.translation + rot @ potato.centroid + rng.normal(scale=0.01, size=(5, 3))
    for use_rays in (True, False):
        compiled = like.system(rot, u, use_rays)
        expected = reference.normal_equations(reference.evaluate(like, rot, u, use_rays))
        np.testing.assert_allclose(compiled.cost, expected.cost, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(compiled.a, expected.a, rtol=1e-8, atol=1e-6)
        np.testing.assert_allclose(compiled.b, expected.b, rtol=1e-8, atol=1e-6)
    damping = np.full(5, 1e-3)
    lin = like.system(rot, u, True)
    steps = (like.opts.max_rotation_step, like.opts.max_translation_step)
    fast = lm_proposal(rot, u, lin.a, lin.b, damping, *steps)
    slow = reference.lm_proposal(rot, u, lin.a, lin.b, damping, *steps)
    for x, y in zip(fast, slow, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kind", ["gaussian", "box"])
@pytest.mark.parametrize("use_rays", [True, False])
def test_compiled_gradient_against_finite_differences_of_compiled_cost(
    potato: at.ObjectModel, scene: tuple, use_rays: bool, kind: str
) -> None:
    """The kernel's ``b = J^T r`` is the gradient of its own cost (no contact capped at sigma = 1 m)."""
    truth, (contacts, origins, directions, _) = scene
    touches = make_touches(contacts, origins, directions, noise=1.0)
    prior = _prior_of_kind(kind, truth, potato.centroid)
    like = Likelihood(potato, prior, touches, HypothesesOptions())
    rot = so3.exp(np.array([[0.02, 0.01, -0.03]])) @ truth.rotation[None]
    u = truth.translation[None] + truth.rotation @ potato.centroid + [[0.002, -0.001, 0.001]]
    system = like.system(rot, u, use_rays)
    assert prior.cost(rot, u - rot @ potato.centroid, potato.centroid)[0] > (1.0 if kind == "box" else 0.0)
    numeric = np.empty(6)
    h = 1e-7
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        plus = like.system(so3.exp(delta[:3])[None] @ rot, u + delta[3:], use_rays, system.matches)
        minus = like.system(so3.exp(-delta[:3])[None] @ rot, u - delta[3:], use_rays, system.matches)
        numeric[k] = (plus.cost[0] - minus.cost[0]) / (2 * h)
    assert np.linalg.norm(system.b[0]) > 1e-3  # not at a minimum: the gradient has something to show
    np.testing.assert_allclose(system.b[0], numeric, rtol=1e-4, atol=1e-6)


def test_compiled_log_map_near_pi() -> None:

    rng = np.random.default_rng(3)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, math.pi, 40), math.pi - np.geomspace(1e-9, 1e-2, 10)])
    phi = axes * angles[:, None]
    for m in so3.exp(phi):
        np.testing.assert_allclose(so3.log_matrix(m), so3.log(m[None])[0], atol=1e-7)
        np.testing.assert_allclose(so3.exp(so3.log_matrix(m)[None])[0], m, atol=1e-9)


@pytest.mark.parametrize("rate", [0.02, 0.2])
def test_the_outlier_mixture_compiled_against_numpy_and_its_own_gradient(
    potato: at.ObjectModel, scene: tuple, rate: float
) -> None:
    """False contacts planted 1-4 cm early: the kernel equals the reference, its ``b`` is the
    mixture cost's gradient, and the planted ones read as false at the truth."""
    truth, (contacts, origins, directions, _) = scene
    contacts = contacts.copy()
    travel = np.einsum("ij,ij->i", contacts - origins, directions)
    planted = np.sort(np.argsort(-travel)[:3])  # the longest rays, which have room to stop early
    early = np.minimum([0.015, 0.02, 0.025], travel[planted] - 0.002)
    assert np.all(early > 0.012)  # four noise s.d. and more
    contacts[planted] -= early[:, None] * directions[planted]
    touches = make_touches(contacts, origins, directions, noise=0.003)
    prior = PosePrior(truth, 0.3, 0.05)
    like = Likelihood(potato, prior, touches, HypothesesOptions(outlier_rate=rate))
    rng = np.random.default_rng(1)
    rot = so3.exp(rng.normal(scale=[[0.0], [0.01], [0.05]] * np.ones((3, 3)))) @ truth.rotation
    u = truth.translation + rot @ potato.centroid + rng.normal(scale=0.001, size=(3, 3))
    for use_rays in (True, False):
        compiled = like.system(rot, u, use_rays)
        expected = reference.normal_equations(reference.evaluate(like, rot, u, use_rays))
        np.testing.assert_allclose(compiled.cost, expected.cost, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(compiled.a, expected.a, rtol=1e-8, atol=1e-6)
        np.testing.assert_allclose(compiled.b, expected.b, rtol=1e-8, atol=1e-6)
    # The mixture is real: the planted contacts cost less than the sensor model alone says.
    plain = Likelihood(potato, prior, touches, HypothesesOptions(outlier_rate=0.0)).system(rot, u, True)
    assert np.all(compiled.cost < plain.cost - 1.0)
    at_truth = like.system(rot[:1], u[:1], True, want_outliers=True)
    false = at_truth.outliers[0]
    assert np.all(false[planted] > 0.99) and np.all(np.delete(false, planted) < 0.5)
    # b is the gradient of the cost: central differences at a pose off the truth, with the
    # same nearest samples (their switching is the point-to-plane fallback's, not the mixture's).
    off = like.system(rot[1:2], u[1:2], True)
    step = 1e-7
    numeric = np.zeros(6)
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = step
        up = like.system(so3.exp(delta[:3])[None] @ rot[1:2], u[1:2] + delta[3:], True, off.matches)
        down = like.system(so3.exp(-delta[:3])[None] @ rot[1:2], u[1:2] - delta[3:], True, off.matches)
        numeric[k] = (up.cost[0] - down.cost[0]) / (2 * step)
    np.testing.assert_allclose(off.b[0], numeric, rtol=1e-4, atol=1e-3)
