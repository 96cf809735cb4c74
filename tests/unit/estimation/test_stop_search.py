"""What keeps a confident estimate right: the objective's test and the renewed search."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

import activetouch as at
from activetouch.estimation.bank_belief import objective_without_false
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.fit import fit_test, residuals
from activetouch.estimation.hypotheses import HypothesisFilter
from activetouch.estimation.likelihood import Likelihood
from activetouch.estimation.prior import PosePrior
from activetouch.geometry import so3
from activetouch.objects.near_symmetry import principal_turns
from activetouch.sensors import SimulatedSensor
from tests.helpers import lopsided_box, pose_from_rotvec, touch_randomly

EXACT = HypothesesOptions(outlier_rate=0.0)


def _objective_at(like: Likelihood, rot: np.ndarray, u: np.ndarray, outliers: np.ndarray) -> tuple:
    """The estimator's objective test statistic at one pose, its whole cost computed first."""
    return objective_without_false(
        like, rot, u, float(like.system(rot[None], u[None], use_rays=True).cost[0]), outliers
    )


def _centre(pose: at.Pose, model: at.ObjectModel) -> np.ndarray:
    return pose.translation + pose.rotation @ model.centroid


def test_the_objective_at_the_truth_is_the_contacts_chi2_over_two(potato: at.ObjectModel) -> None:
    # Rays that all hit at the truth, no prior cost (inside an unknown orientation's box):
    # the objective is half the sum of squared residuals, which fit.residuals computes apart.
    truth = pose_from_rotvec([0.2, -0.4, 0.1], [0.0, 0.05, 0.1])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 15, 0.002, seed=4)
    touches = make_touches(contacts, origins, directions, noise=0.002)
    prior = PosePrior.unknown_orientation(_centre(truth, potato), 0.05)
    like = Likelihood(potato, prior, touches, EXACT)
    cost, dof = _objective_at(like, truth.rotation, _centre(truth, potato), np.zeros(len(touches)))
    r, _ = residuals(potato, touches, truth, EXACT.min_cos)
    assert dof == 15
    assert cost == pytest.approx(0.5 * float(np.sum((r / 0.002) ** 2)), rel=1e-6)


def test_twice_the_objective_at_the_truth_is_chi2_failing_at_the_stated_rate(potato: at.ObjectModel) -> None:
    # With a Gaussian prior about a truth drawn from it: χ² on n + 6 degrees of freedom.
    rng = np.random.default_rng(1)
    cases, n, alpha = 150, 10, 0.2
    sd_rot, sd_t = 0.2, 0.01
    stats, failures = [], 0
    for seed in range(cases):
        truth = pose_from_rotvec(list(rng.normal(size=3)), [0.0, 0.0, 0.1])
        # The prior's mean is the truth moved by a draw of the prior.
        turn = so3.exp(rng.normal(scale=sd_rot, size=(1, 3)))[0]
        shift = rng.normal(scale=sd_t, size=3)
        mean = at.Pose.from_matrix(_matrix(turn @ truth.rotation, truth.translation + shift))
        prior = PosePrior(mean, covariance=np.diag([sd_rot**2] * 3 + [sd_t**2] * 3))
        contacts, origins, directions, misses = touch_randomly(potato, truth, n, 0.002, seed=2000 + seed)
        touches = _with_misses(contacts, origins, directions, 0.002, misses)
        like = Likelihood(potato, prior, touches, EXACT)
        cost, dof = _objective_at(like, truth.rotation, _centre(truth, potato), np.zeros(n))
        assert dof == n + 6
        stats.append(2.0 * cost)
        fit = fit_test(potato, touches, truth, alpha=alpha, max_distance_sd=50.0, objective=(cost, dof))
        failures += fit.objective_p_value < alpha
    # The mean of 150 χ²(16): 16 ± 0.46; Binomial(150, 0.2): 30 ± 4.9; four s.d. either way.
    assert abs(np.mean(stats) - (n + 6)) < 4 * math.sqrt(2 * (n + 6) / cases), np.mean(stats)
    assert 10 <= failures <= 50, failures
    assert fit.objective_p_value == pytest.approx(float(chi2.sf(stats[-1], n + 6)))


def _with_misses(contacts, origins, directions, noise, misses):  # type: ignore[no-untyped-def]
    return make_touches(
        contacts,
        origins,
        directions,
        noise=noise,
        miss_origins=np.array([m[0] for m in misses]).reshape(-1, 3),
        miss_directions=np.array([m[1] for m in misses]).reshape(-1, 3),
    )


def _matrix(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, trans
    return out


def test_a_turned_pose_whose_contacts_fit_fails_on_the_rays_it_would_stop() -> None:
    # The lopsided slab turned half about z: the contacts on the slab fit both poses, but
    # rays that passed by the block's end at the truth would hit the turned pose's block.
    model = lopsided_box()
    truth = at.Pose.identity()
    turned = at.Pose.from_matrix(_matrix(so3.exp(np.array([[0.0, 0.0, math.pi]]))[0], np.zeros(3)))
    turned = at.Pose(turned.quaternion, model.centroid - turned.rotation @ model.centroid)
    rng = np.random.default_rng(5)
    sensor = SimulatedSensor(model, truth, 0.001, rng)
    contacts, origins, directions, misses = [], [], [], []
    down = np.array([0.0, 0.0, -1.0])
    while len(contacts) < 12:
        o = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.025, 0.025), 0.2])
        contact = sensor.touch(o, down)
        assert contact is not None  # the slab's top, at either pose
        contacts.append(contact)
        origins.append(o)
        directions.append(down)
    # Level with the block, where the turned pose has it: past the truth's -x end.
    block_x = 2.0 * model.centroid[0] - 0.05
    along = np.array([0.0, 1.0, 0.0])
    for _ in range(4):
        o = np.array([block_x + rng.uniform(-0.005, 0.005), -0.2, rng.uniform(0.014, 0.026)])
        assert sensor.touch(o, along) is None and model.intersect(o[None], along[None], turned).hit[0]
        misses.append((o, along))
    touches = _with_misses(np.array(contacts), np.array(origins), np.array(directions), 0.001, misses)
    prior = PosePrior.unknown_orientation(model.centroid, 0.05)
    like = Likelihood(model, prior, touches, EXACT)
    for pose, fails in ((truth, False), (turned, True)):
        objective = _objective_at(like, pose.rotation, _centre(pose, model), np.zeros(12))
        fit = fit_test(model, touches, pose, objective=objective, max_miss_depth_sd=1e9)
        assert fit.p_value > 1e-3  # the contacts alone fit either pose
        assert (fit.objective_p_value < 1e-3) is fails, fit
        assert fails is ("a better pose is not found yet" in (fit.reason or ""))
        # The contacts fit either pose: the reason blames the search, not the mesh.
        assert fails is (fit.reason or "").startswith("a better pose than any found must exist")


def test_principal_turns_are_half_and_quarter_turns_about_orthogonal_axes(potato: at.ObjectModel) -> None:
    turns = principal_turns(potato)
    angles = np.degrees(so3.angle(turns))
    np.testing.assert_allclose(np.sort(angles), [90.0] * 6 + [180.0] * 3, atol=1e-9)
    axes = so3.log(turns[:3]) / math.pi
    np.testing.assert_allclose(np.abs(axes @ axes.T), np.eye(3), atol=1e-9)


def _easy_potato(potato: at.ObjectModel, options: HypothesesOptions) -> tuple:
    """24 random contacts on the potato at σ 1 mm and a bank from a ±10° prior about the truth."""
    truth = pose_from_rotvec([0.3, 0.1, -0.2], [0.0, 0.0, 0.1])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 24, 0.001, seed=8)
    prior = PosePrior.uniform(truth, math.radians(10.0), 0.01)
    return truth, contacts, origins, directions, HypothesisFilter(potato, prior, options, seed=3)


def test_the_renewed_search_runs_at_the_crossing_and_again_only_when_the_contacts_grow(
    potato: at.ObjectModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, contacts, origins, directions, bank = _easy_potato(potato, HypothesesOptions(recheck_surer=0.0))
    calls: list[int] = []
    original = HypothesisFilter._renewed_draws

    def counted(self, like, coarse, touches, mode_rot, mode_u):  # type: ignore[no-untyped-def]
        calls.append(len(touches))
        return original(self, like, coarse, touches, mode_rot, mode_u)

    monkeypatch.setattr(HypothesisFilter, "_renewed_draws", counted)
    first_sure = None
    for n in range(4, 25):
        belief = bank.update(make_touches(contacts[:n], origins[:n], directions[:n], noise=0.001))
        if first_sure is None and calls:
            first_sure = n
        assert belief.confidence >= 0.0
    assert first_sure is not None and calls[0] == first_sure
    # The easy potato holds one pose from there on: the search runs again each time the
    # contacts have grown by half, and not in between.
    expected, k = [first_sure], first_sure
    while True:
        k = math.ceil(1.5 * k)
        if k > 24:
            break
        expected.append(k)
        k = expected[-1]
    assert calls == expected


def test_the_renewed_search_runs_again_each_time_the_stated_error_falls_fivefold(
    potato: at.ObjectModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    truth, contacts, origins, directions, bank = _easy_potato(potato, HypothesesOptions())
    decided: list[tuple[float, bool]] = []
    original = HypothesisFilter._recheck_due

    def recorded(self, belief, rot, u, contacts, ruled_out):  # type: ignore[no-untyped-def]
        due = original(self, belief, rot, u, contacts, ruled_out)
        decided.append((belief.confidence, due))
        return due

    monkeypatch.setattr(HypothesisFilter, "_recheck_due", recorded)
    reported, poses = [], []
    for n in range(4, 25):
        belief = bank.update(make_touches(contacts[:n], origins[:n], directions[:n], noise=0.001))
        reported.append(belief.confidence)
        poses.append(belief.pose)
    # The rule, replayed from what each update saw before its search and what it reported
    # after: at 0.5 first, then when the contacts grow by half or the stated error falls
    # fivefold, until a search has stated an error below 1e-3 (the potato's pose holds).
    assert max(so3.angle(p.rotation @ truth.rotation.T) for p in poses[-10:]) < math.radians(2.0)
    last_n, last_error, expected = None, 1.0, []
    for k, (seen, _) in enumerate(decided):
        n = k + 4
        if seen < 0.5:
            due = False
        elif last_n is None:
            due = True
        else:
            surer = last_error >= 1e-3 and 5.0 * (1.0 - seen) <= last_error
            due = surer or n >= 1.5 * last_n
        expected.append(due)
        if due:
            last_n, last_error = n, 1.0 - reported[k]
    assert [due for _, due in decided] == expected
    # More often than the contacts' growth alone would search.
    assert sum(expected) > 4


def test_off_the_renewed_search_and_the_objective_test_leave_the_bank(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.3, 0.1, -0.2], [0.0, 0.0, 0.1])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 10, 0.001, seed=8)
    touches = make_touches(contacts, origins, directions, noise=0.001)
    prior = PosePrior.uniform(truth, math.radians(20.0), 0.02)
    off = HypothesesOptions(recheck_draws=0, objective_test=False)
    a = HypothesisFilter(potato, prior, off, seed=1).update(touches)
    b = HypothesisFilter(potato, prior, HypothesesOptions(recheck_draws=0), seed=1).update(touches)
    np.testing.assert_array_equal(a.hypothesis_quaternions, b.hypothesis_quaternions)
    assert a.fit.objective_dof == 0 and b.fit.objective_dof == 10 + 6


def test_a_contact_whose_ray_misses_a_hypothesis_costs_its_distance_twice(potato: at.ObjectModel) -> None:
    from tests import reference

    truth = pose_from_rotvec([0.1, 0.2, -0.3], [0.0, 0.0, 0.1])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 12, 0.002, seed=11)
    touches = make_touches(contacts, origins, directions, noise=0.002)
    prior = PosePrior.unknown_orientation(_centre(truth, potato), 0.05)
    # Hypotheses slid a few millimetres across the rays: some rays pass beside them, their
    # contacts still near the surface.
    rng = np.random.default_rng(2)
    rot = np.repeat(truth.rotation[None], 6, axis=0)
    u = _centre(truth, potato) + rng.normal(scale=0.006, size=(6, 3))
    soft, flat = (Likelihood(potato, prior, touches, HypothesesOptions(soft_miss=s)) for s in (True, False))
    compiled = soft.system(rot, u, use_rays=True)
    expected = reference.normal_equations(reference.evaluate(soft, rot, u, use_rays=True))
    np.testing.assert_allclose(compiled.cost, expected.cost, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(compiled.a, expected.a, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(compiled.b, expected.b, rtol=1e-8, atol=1e-6)
    # Where a ray misses, the soft cost is below the flat one by at most the flat penalty each.
    missed = np.array(
        [
            np.count_nonzero(~potato.cast(origins, directions, _pose(r, uu, potato)).hit)
            for r, uu in zip(rot, u, strict=True)
        ]
    )
    gap = flat.system(rot, u, use_rays=True).cost - compiled.cost
    assert np.any(missed > 0)
    assert np.all(gap >= -1e-9) and np.all(gap <= 12.5 * missed + 1e-9)
    assert np.all((gap > 0) == (missed > 0))


def _pose(rot: np.ndarray, u: np.ndarray, model: at.ObjectModel) -> at.Pose:
    return at.Pose.from_matrix(_matrix(rot, u - rot @ model.centroid))
