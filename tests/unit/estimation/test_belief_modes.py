"""A belief that knows when it is wrong: modes, confidence, the test of fit, and ``mi``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

import activetouch as at
from activetouch.cli import main
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.fit import fit_test
from activetouch.estimation.modes import (
    Mode,
    confidence,
    find_modes,
    gaussian_draws,
    mass_within,
    sobol_normal_draws,
)
from activetouch.experiment.config import ExperimentConfig
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.objects.symmetry import SymmetryGroup
from activetouch.planning.hits import hit_probability
from activetouch.planning.mixture import mixture_information
from activetouch.planning.options import PlannerOptions
from activetouch.planning.planner import NextBestTouch, make_planner
from activetouch.sensors import SimulatedSensor
from tests import reference
from tests.helpers import lopsided_box, pose_from_rotvec, touch_randomly


def _mode(pose: at.Pose, cov: np.ndarray, weight: float = 1.0) -> Mode:
    return Mode(pose.quaternion, pose.translation, cov, 0.0, 0.0, weight)


# --- confidence ----------------------------------------------------------------------------------


@pytest.mark.parametrize("sd_deg", [2.0, 4.0, 8.0])
def test_confidence_is_the_exact_gaussian_mass_of_an_isotropic_rotation(sd_deg: float) -> None:
    # Centroid at the frame origin and no translation spread: the error is the angle
    # |phi| of an isotropic 3-D Gaussian, so the mass within 5 deg is chi2(3) at (5/sd)^2.
    sd = math.radians(sd_deg)
    cov = np.diag([sd**2] * 3 + [1e-12] * 3)
    mode = _mode(at.Pose.identity(), cov)
    value = confidence([mode], at.Pose.identity(), np.zeros(3), math.radians(5.0), 0.005)
    assert value == pytest.approx(chi2(3).cdf((5.0 / sd_deg) ** 2), abs=5e-3)


@pytest.mark.parametrize("sd_deg", [2.0, 4.0])
def test_confidence_up_to_an_axis_is_the_mass_of_the_axis_tilt(sd_deg: float) -> None:
    # A mode with no variance about its axis (as the estimator's is), reported spun by 75
    # deg: up to the group the error is the tilt of the axis, |φ| of a 2-D Gaussian, exactly
    # (the angle between exp(φ) R a and R a for φ ⊥ R a).
    sd = math.radians(sd_deg)
    rot0 = at.Pose.from_rotvec([0.3, -0.5, 0.2]).rotation
    axis = rot0 @ np.array([0.0, 0.0, 1.0])
    cov = np.zeros((6, 6))
    cov[:3, :3] = sd**2 * (np.eye(3) - np.outer(axis, axis))
    cov[3:, 3:] = 1e-12 * np.eye(3)
    mode = _mode(at.Pose(quaternion_from_matrix(rot0), np.zeros(3)), cov)
    spun = at.Pose(quaternion_from_matrix(rot0 @ so3.exp(np.array([0.0, 0.0, 1.3]))), np.zeros(3))
    group = SymmetryGroup(np.eye(3)[None], np.zeros((1, 3)), np.array([0.0, 0.0, 1.0]), np.zeros(3))
    draws = sobol_normal_draws(16384, 6)
    value = confidence([mode], spun, np.zeros(3), math.radians(5.0), 0.005, draws=draws, group=group)
    assert value == pytest.approx(chi2(2).cdf((5.0 / sd_deg) ** 2), abs=3e-3)
    assert confidence([mode], spun, np.zeros(3), math.radians(5.0), 0.005, draws=draws) == 0.0


def test_confidence_up_to_a_half_turn_counts_the_turned_mode() -> None:
    sd_r, sd_t = math.radians(3.0), 0.004
    cov = np.diag([sd_r**2] * 3 + [sd_t**2] * 3)
    centroid = np.array([0.01, -0.02, 0.03])
    half = so3.exp(np.array([math.pi, 0.0, 0.0]))
    group = SymmetryGroup(np.stack([np.eye(3), half]), np.stack([np.zeros(3), centroid - half @ centroid]))
    reported = at.Pose.from_rotvec([0.2, 0.1, -0.4], [0.1, 0.0, 0.0])
    # The same physical pose, turned: its frame origin moves so that the centroid stays.
    turned_rot = reported.rotation @ half
    u = reported.translation + reported.rotation @ centroid
    turned = _mode(at.Pose(quaternion_from_matrix(turned_rot), u - turned_rot @ centroid), cov)
    plain = confidence([_mode(reported, cov)], reported, centroid, math.radians(5), 0.005)
    assert confidence([turned], reported, centroid, math.radians(5), 0.005, group=group) == pytest.approx(
        plain, abs=1e-12
    )
    assert confidence([turned], reported, centroid, math.radians(5), 0.005) == 0.0


def test_confidence_is_the_exact_mass_of_a_product_and_a_mixture() -> None:
    sd_r, sd_t = math.radians(3.0), 0.004
    cov = np.diag([sd_r**2] * 3 + [sd_t**2] * 3)
    exact = chi2(3).cdf((5.0 / 3.0) ** 2) * chi2(3).cdf((0.005 / sd_t) ** 2)
    value = confidence(
        [_mode(at.Pose.identity(), cov)], at.Pose.identity(), np.zeros(3), math.radians(5), 0.005
    )
    assert value == pytest.approx(exact, abs=5e-3)
    # A second mode 180 deg away holds no mass near the estimate: the confidence scales by w.
    far = at.Pose.from_rotvec([0.0, 0.0, math.pi - 1e-3])
    mixed = confidence(
        [_mode(at.Pose.identity(), cov, 0.7), _mode(far, cov, 0.3)],
        at.Pose.identity(),
        np.zeros(3),
        math.radians(5),
        0.005,
    )
    assert mixed == pytest.approx(0.7 * exact, abs=5e-3)


def test_a_mode_too_light_to_move_the_confidence_changes_no_bit() -> None:
    # Skipped, since its term would round away; a light mode that does count is kept.
    sd_r, sd_t = math.radians(3.0), 0.004
    cov = np.diag([sd_r**2] * 3 + [sd_t**2] * 3)
    near = at.Pose.from_rotvec([0.01, 0.0, 0.0], [0.001, 0.0, 0.0])
    args = (at.Pose.identity(), np.zeros(3), math.radians(5), 0.005)
    alone = confidence([_mode(at.Pose.identity(), cov, 0.75)], *args)
    for light in (1e-30, 1e-17, 1e-15):
        both = confidence([_mode(at.Pose.identity(), cov, 0.75), _mode(near, cov, light)], *args)
        z = gaussian_draws()
        values, vectors = np.linalg.eigh(cov)  # the square root the confidence takes
        inside = [
            reference.mass_within(
                z,
                vectors * np.sqrt(values),
                m.rotation,
                m.translation + m.rotation @ np.zeros(3),
                np.zeros(3),
                np.eye(3),
                np.zeros(3),
                math.radians(5),
                0.005,
            )
            for m in (at.Pose.identity(), near)
        ]
        assert min(inside) > 0
        expected = 0.75 * (inside[0] / len(z)) + light * (inside[1] / len(z))
        assert both == expected and (both == alone) == (light < 0.5 * np.spacing(alone))
    heavier = confidence([_mode(at.Pose.identity(), cov, 0.75), _mode(near, cov, 1e-3)], *args)
    assert heavier > alone


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_mass_counts_the_draws_numpy_counts(seed: int) -> None:
    # A full covariance, a centroid off the origin and a reported pose a few degrees
    # and millimetres away, so that both tests of the tolerance cut the draws.
    rng = np.random.default_rng(seed)
    spread = rng.normal(size=(6, 6)) * np.array([0.05] * 3 + [0.004] * 3)[:, None]
    cov = spread @ spread.T
    values, vectors = np.linalg.eigh(cov)
    root = vectors * np.sqrt(values)
    mode = at.Pose.from_rotvec(rng.normal(size=3)) if seed else at.Pose.identity()
    centroid = rng.normal(scale=0.05, size=3)
    turn = at.Pose.from_rotvec(rng.normal(scale=0.05, size=3)).rotation
    reported_rot = turn @ mode.rotation
    reported_t = mode.translation + rng.normal(scale=0.003, size=3)
    z = gaussian_draws()
    args = (
        z,
        root,
        mode.rotation,
        mode.translation + mode.rotation @ centroid,
        centroid,
        reported_rot,
        reported_t,
        math.radians(5.0),
        0.005,
        np.zeros(3),
        False,
    )
    count = mass_within(*args)
    assert 0 < count < len(z)
    assert count == reference.mass_within(*args)


@pytest.mark.parametrize("seed", range(2))
def test_the_compiled_mass_up_to_a_spin_counts_what_a_numeric_search_counts(seed: int) -> None:
    # A mode spun far about the axis from the reported pose: the closed-form spin of the
    # kernel must find the equivalent a grid-and-refine search finds, draw by draw.
    rng = np.random.default_rng(10 + seed)
    spread = rng.normal(size=(6, 6)) * np.array([0.05] * 3 + [0.004] * 3)[:, None]
    cov = spread @ spread.T
    values, vectors = np.linalg.eigh(cov)
    root = vectors * np.sqrt(values)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    centroid = rng.normal(scale=0.05, size=3)
    mode = at.Pose.from_rotvec(rng.normal(size=3))
    spun = mode.rotation @ so3.exp(rng.uniform(0.5, 3.0) * axis)
    reported_rot = so3.exp(rng.normal(scale=0.04, size=3)) @ spun
    u = mode.translation + mode.rotation @ centroid
    reported_t = u - reported_rot @ centroid + rng.normal(scale=0.002, size=3)
    z = gaussian_draws()[:256]
    args = (
        z,
        root,
        mode.rotation,
        u,
        centroid,
        reported_rot,
        reported_t,
        math.radians(5.0),
        0.005,
        axis,
        True,
    )
    count = mass_within(*args)
    assert 0 < count < len(z)
    assert count == reference.mass_within(*args)
    # Without the spin the same draws are all far off: the spin is what counts them.
    assert mass_within(*args[:-2], np.zeros(3), False) == 0


def test_two_equal_modes_are_found_and_share_the_weight() -> None:
    # The lopsided box seen only from above: flipped by 180 deg about z, it fits the same.
    model = lopsided_box()
    truth, flipped = at.Pose.identity(), at.Pose(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))
    rot = np.stack([truth.rotation, flipped.rotation])
    u = rot @ model.centroid
    info = np.stack([np.diag([1e4] * 3 + [1e6] * 3)] * 2)
    modes, reps = find_modes(rot, u, np.array([3.0, 3.0]), info, model.centroid, threshold=22.5, max_modes=4)
    assert reps == [0, 1] and [m.weight for m in modes] == pytest.approx([0.5, 0.5])
    # The same pose twice is one mode.
    one, _ = find_modes(
        rot[:1].repeat(2, 0),
        u[:1].repeat(2, 0),
        np.array([3.0, 3.5]),
        info,
        model.centroid,
        threshold=22.5,
        max_modes=4,
    )
    assert len(one) == 1


# --- the test of fit -----------------------------------------------------------------------------


def test_the_fit_test_passes_correct_touches_at_the_stated_rate(potato: at.ObjectModel) -> None:
    # At the true pose the statistic is chi2(n): its mean is n, and with alpha = 0.2 a fifth fail.
    rng = np.random.default_rng(0)
    cases, n = 200, 10
    statistics, failures = [], 0
    for seed in range(cases):
        truth = pose_from_rotvec(list(rng.normal(size=3)), [0.0, 0.0, 0.1])
        contacts, origins, directions, _ = touch_randomly(potato, truth, n, 0.002, seed=1000 + seed)
        touches = make_touches(contacts, origins, directions, noise=0.002)
        fit = fit_test(potato, touches, truth, alpha=0.2, max_distance_sd=50.0)
        statistics.append(fit.statistic)
        failures += not fit.ok
    # Binomial(200, 0.2): mean 40, sd 5.7; the mean of 200 chi2(10): 10, sd 0.32; four sd either way.
    assert 17 <= failures <= 63, failures
    assert abs(np.mean(statistics) - n) < 4 * math.sqrt(2 * n / cases), np.mean(statistics)


def test_the_fit_test_flags_contacts_moved_off_the_surface(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.3, -0.2, 0.5], [0.1, 0.2, 0.05])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 12, 0.002, seed=3)
    good = fit_test(potato, make_touches(contacts, origins, directions, noise=0.002), truth)
    assert good.ok and good.reason is None and good.dof == 12
    moved = contacts + 0.02 * directions  # 2 cm further along each ray: ten noise s.d.
    bad = fit_test(potato, make_touches(moved, origins, directions, noise=0.002), truth)
    assert not bad.ok and "wrong mesh, units or frame" in bad.reason and bad.p_value < 1e-10


# --- the new user's cases ------------------------------------------------------------------------


def _far_contacts(potato: at.ObjectModel) -> np.ndarray:
    rng = np.random.default_rng(0)
    sensor = SimulatedSensor(potato, at.Pose.identity(), 0.002, rng)
    sampler = NextBestTouch(potato, "kl", 1).sampler
    points = []
    while len(points) < 8:
        ray = sampler.draw(at.Pose.identity(), rng)
        hit = sensor.touch(ray.origins[0], ray.directions[0])
        if hit is not None:
            points.append(hit + np.array([0.4, 0.0, 0.0]))  # 0.4 m off the mesh
    return np.array(points)


def test_contacts_far_from_the_mesh_and_a_one_triangle_mesh_get_no_confidence(potato: at.ObjectModel) -> None:
    session = at.TouchSession(potato, at.Pose.identity(), check_units=False)
    with pytest.warns(at.RayFallbackWarning, match="scored point-to-plane"):
        for point in _far_contacts(potato):
            session.add_contact(point, noise=0.002)
    assert session.estimate.confidence < 0.1 and not session.estimate.confident
    # Ambiguous means "other modes weigh": never with one mode.
    assert session.estimate.ambiguous == (
        len(session.estimate.modes) > 1 and session.estimate.ambiguity > 0.1
    )
    assert not session.estimate.fit.ok and "wrong mesh, units or frame" in session.estimate.fit.reason
    triangle = at.ObjectModel(np.array([[0.0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]), np.array([[0, 1, 2]]))
    flat = at.TouchSession(triangle, at.Pose.identity(), check_units=False)
    with pytest.warns(at.RayFallbackWarning):
        for point in potato.surface_points[:10]:
            flat.add_contact(point, noise=0.002)
    assert flat.estimate.confidence < 0.1 and not flat.estimate.fit.ok


def test_the_cli_says_why_it_does_not_trust_the_fit(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    contacts = tmp_path / "c.csv"
    contacts.write_text("x,y,z\n" + "\n".join(",".join(map(str, p)) for p in _far_contacts(potato)) + "\n")
    pose = tmp_path / "p.json"
    pose.write_text(json.dumps({"translation": [0, 0, 0], "quaternion": [1, 0, 0, 0]}))
    argv = ["estimate", "--mesh", "potato", "--contacts", str(contacts), "--initial-pose", str(pose)]
    # A failed test of fit has its own exit status, 3, with the answer still printed.
    assert main([*argv, "--no-unit-check", "--json"]) == 3
    out = json.loads(capsys.readouterr().out)["estimate"]
    assert out["confidence"] < 0.1 and not out["confident"] and not out["fit"]["ok"]
    assert "wrong mesh, units or frame" in out["fit"]["reason"] and len(out["modes"]) >= 1
    assert main([*argv, "--no-unit-check"]) == 3
    text = capsys.readouterr().out
    assert "confidence     0.00" in text and "fit            FAILED" in text


# --- mi ------------------------------------------------------------------------------------------


def test_mi_on_one_mode_is_dopt_times_the_hit_probability(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.3, -0.2, 0.5], [0.1, 0.2, 0.05])
    contacts, origins, directions, _misses = touch_randomly(potato, truth, 10, 0.003, seed=5)
    prior = at.PosePrior(truth, math.radians(5), 0.01)
    touches = make_touches(contacts, origins, directions, noise=0.003)
    belief = at.estimate_pose(potato, touches, prior, seed=1)
    one = type(belief)(**{**belief.__dict__, "modes": belief.modes[:1]})
    kwargs = {"noise": 0.003, "min_hit_probability": None}
    mi = make_planner(potato, "mi", 200, **kwargs).propose(
        one, contacts, np.random.default_rng(2), prior=prior
    )
    dopt = make_planner(potato, "dopt", 200, belief="6d", **kwargs).propose(
        one, contacts, np.random.default_rng(2), prior=prior
    )
    assert np.array_equal(mi.candidates.origins, dopt.candidates.origins)
    short = np.argsort(-dopt.scores, kind="stable")[:32]
    q = hit_probability(
        potato, one.pose, one.covariance, mi.candidates.origins[short], mi.candidates.directions[short], 16
    )
    # On the shortlist mi holds its exact value: dopt's score times the hit probability.
    np.testing.assert_allclose(mi.scores[short], dopt.scores[short] * q, rtol=1e-9, atol=1e-12)
    assert mi.score == pytest.approx(float(np.max(dopt.scores[short] * q)), rel=1e-9)
    # And with one mode mi makes dopt's choice, with or without the hit threshold.
    assert mi.index == dopt.index
    for threshold in (0.7, 0.95):
        kw = {"noise": 0.003, "min_hit_probability": threshold}
        a = make_planner(potato, "mi", 200, **kw).propose(
            one, contacts, np.random.default_rng(3), prior=prior
        )
        b = make_planner(potato, "dopt", 200, belief="6d", **kw).propose(
            one, contacts, np.random.default_rng(3), prior=prior
        )
        assert a.index == b.index


def test_mi_prefers_the_ray_whose_outcomes_differ_most_between_two_modes() -> None:
    # Two equally weighted modes; every candidate hits under both with the same variance
    # and within-mode gain, but the predicted hit distances differ by 0, 2, 5, 20 mm, and
    # the last candidate hits under one mode only (a miss that one mode predicts).
    sigma = 0.002
    lam = np.array([[0.1, 0.1], [0.1, 0.102], [0.1, 0.105], [0.1, 0.12], [0.1, 0.1]])
    q = np.array([[1.0, 1.0]] * 4 + [[1.0, 0.0]])
    gamma = np.full((5, 2), 0.5)
    s2 = sigma**2 * (1 + gamma)
    discrimination, within = mixture_information(np.array([0.5, 0.5]), lam, s2, q, gamma)
    assert discrimination[0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(discrimination[:4]) > 0)
    # Well separated outcomes tell the two modes apart completely: log 2 nats.
    assert discrimination[3] == pytest.approx(math.log(2), abs=1e-3)
    assert discrimination[4] == pytest.approx(math.log(2), abs=1e-9)
    assert int(np.argmax(discrimination + within)) in (3, 4)
    # The exact mutual information of two Gaussians 2 mm apart, by numeric integration.
    s = math.sqrt(s2[1, 0])
    y = np.linspace(0.08, 0.125, 200001)
    f1 = np.exp(-0.5 * ((y - 0.1) / s) ** 2) / (s * math.sqrt(2 * math.pi))
    f2 = np.exp(-0.5 * ((y - 0.102) / s) ** 2) / (s * math.sqrt(2 * math.pi))
    f = 0.5 * (f1 + f2)
    with np.errstate(divide="ignore", invalid="ignore"):
        integrand = 0.5 * f1 * np.log(f1 / f) + 0.5 * f2 * np.log(f2 / f)
    exact = float(np.trapezoid(np.nan_to_num(integrand), y))
    assert discrimination[1] == pytest.approx(exact, rel=1e-4)


def test_mi_is_a_policy_and_needs_the_bank() -> None:
    model = at.ObjectModel.load("potato")
    assert make_planner(model, "mi", 10).belief == "mixture"
    with pytest.raises(at.InputError, match="hypotheses"):
        ExperimentConfig(object="potato", policies=("mi",), estimators=("tiqf", "hypotheses"))
    with pytest.raises(at.InputError, match="mi scores the mixture of modes"):
        NextBestTouch(model, "kl", 10, options=PlannerOptions(belief="mixture"))


def test_the_packaged_confidence_draws_are_the_sobol_draws_bit_for_bit() -> None:
    # Read from the package to spare each process the import of scipy.stats.
    packaged = gaussian_draws()
    assert packaged.shape == (1024, 6) and not packaged.flags.writeable
    assert np.array_equal(packaged, sobol_normal_draws(1024, 6))
    assert abs(packaged.mean()) < 0.01 and abs(packaged.std() - 1.0) < 0.01
