from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.estimation import quaternion_filter as _filter
from activetouch.estimation.quaternion_filter import pseudo_measurement_matrix
from activetouch.estimation.tiqf import TIQFOptions, pair_indices
from activetouch.geometry import quaternion as Q
from tests.helpers import paper_case, random_quaternion


def _angle(p: np.ndarray, q: np.ndarray) -> float:
    return float(Q.geodesic_angle(p, q))


# --- the update ------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.floats(1e-4, 1.0))
def test_covariance_and_information_forms_agree(seed: int, pairs: int, rho: float) -> None:
    rng = np.random.default_rng(seed)
    x = Q.normalize(rng.normal(size=4))
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + 0.1 * np.eye(4)
    h = pseudo_measurement_matrix(rng.normal(size=(pairs, 3)) * 0.1, rng.normal(size=(pairs, 3)) * 0.1)
    x1, c1, n1 = _filter.update_information(x, cov, h, rho)
    x2, c2, n2 = _filter.update_covariance(x, cov, h, rho)
    assert np.allclose(x1, x2, atol=1e-9, rtol=0)
    assert np.allclose(c1, c2, atol=1e-9 * max(1.0, np.abs(c2).max()), rtol=0)
    assert n1 == pytest.approx(n2, rel=1e-9)


def test_forms_agree_inside_a_registration(bunny: at.ObjectModel, rng: np.random.Generator) -> None:
    q = random_quaternion(rng)
    o = bunny.vertices[rng.choice(len(bunny.vertices), 15, replace=False)]
    s = o @ Q.matrix_from_quaternion(q).T + rng.normal(scale=0.005, size=o.shape)
    a = at.register(o, s, form="information")
    b = at.register(o, s, form="covariance")
    assert np.allclose(a.quaternion, b.quaternion, atol=1e-9)
    assert np.allclose(
        a.quaternion_covariance, b.quaternion_covariance, atol=1e-9 * np.abs(b.quaternion_covariance).max()
    )
    assert a.iterations == b.iterations


def test_noise_is_choukroun_form(rng: np.random.Generator) -> None:
    x = Q.normalize(rng.normal(size=4))
    cov = np.diag([1.0, 2.0, 3.0, 4.0])
    m = np.outer(x, x) + cov
    expected = 0.25 * 0.5 * (np.trace(m) * np.eye(4) - m)
    assert np.allclose(_filter.measurement_noise(x, cov, 0.5), expected)


# --- known correspondences ----------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::activetouch.CovarianceWarning")
@pytest.mark.parametrize("covariance", ["iterated", "carried"])
@pytest.mark.parametrize("pairing", ["consecutive", "all", "random"])
def test_noise_free_from_any_initial_rotation(
    pairing: str, covariance: str, rng: np.random.Generator
) -> None:
    errors = []
    for trial in range(20):
        q = random_quaternion(rng)
        o = rng.uniform(-0.08, 0.08, size=(12, 3))
        t = rng.uniform(-0.5, 0.5, 3)
        s = o @ Q.matrix_from_quaternion(q).T + t
        # Half the trials start exactly 180 degrees away, about a random axis.
        if trial % 2:
            axis = Q.normalize(rng.normal(size=3))
            q0 = Q.multiply(q, np.concatenate([[0.0], axis]))
            assert _angle(q0, q) == pytest.approx(np.pi)
        else:
            q0 = random_quaternion(rng)
        result = at.register(
            o,
            s,
            initial_quaternion=q0,
            pairing=pairing,
            covariance_mode=covariance,
            rotation_tol=1e-10,
            translation_tol=1e-10,
            max_iterations=200,
        )
        errors.append(_angle(result.quaternion, q))
        if covariance == "carried":
            continue
        assert errors[-1] < 1e-6, (trial, result.iterations)
        assert np.allclose(result.translation, t, atol=1e-6)
        assert result.residual < 1e-6
    if covariance == "carried":
        # The paper's carried covariance re-applies the data every iteration and
        # freezes far from the answer (docs/method.md §2): the reason for the default.
        assert np.median(errors) > 1e-2


def test_noisy_bunny_is_close_to_kabsch(bunny: at.ObjectModel) -> None:
    rng = np.random.default_rng(2022)
    tiqf, kabsch = [], []
    for _ in range(200):
        q = random_quaternion(rng)
        o = bunny.vertices[rng.choice(len(bunny.vertices), 15, replace=False)]
        s = o @ Q.matrix_from_quaternion(q).T + rng.uniform(-0.1, 0.1, 3)
        s += rng.normal(scale=0.005, size=s.shape)
        tiqf.append(_angle(at.register(o, s).quaternion, q))
        rot, _ = Rotation.align_vectors(s - s.mean(axis=0), o - o.mean(axis=0))
        kabsch.append(_angle(Q.quaternion_from_rotation(rot), q))
    ratio = np.median(tiqf) / np.median(kabsch)
    assert ratio < 1.25, ratio


def test_all_pairs_equal_kabsch(rng: np.random.Generator) -> None:
    # Σ_{i<j} |s_ij - R o_ij|² = n Σ_i |s_i - s̄ - R(o_i - ō)|²: same minimiser as Kabsch.
    for _ in range(10):
        q = random_quaternion(rng)
        o = rng.uniform(-0.1, 0.1, size=(20, 3))
        s = o @ Q.matrix_from_quaternion(q).T + rng.normal(scale=0.01, size=o.shape)
        result = at.register(o, s, pairing="all", rotation_tol=1e-10, translation_tol=1e-10)
        rot, _ = Rotation.align_vectors(s - s.mean(axis=0), o - o.mean(axis=0))
        assert _angle(result.quaternion, Q.quaternion_from_rotation(rot)) < 1e-6


def test_carried_covariance_shrinks_faster_than_iterated(rng: np.random.Generator) -> None:
    q = random_quaternion(rng)
    o = rng.uniform(-0.08, 0.08, size=(15, 3))
    s = o @ Q.matrix_from_quaternion(q).T + rng.normal(scale=0.003, size=o.shape)
    carried = at.register(o, s, covariance_mode="carried", rho=1.0, max_iterations=50)
    iterated = at.register(o, s, covariance_mode="iterated", rho=1.0, max_iterations=50)
    # Carrying re-applies the same data each iteration: far smaller (over-confident) spread.
    small = lambda c: np.sort(np.linalg.eigvalsh(c))[:3].sum()  # noqa: E731
    assert small(carried.quaternion_covariance) < 0.5 * small(iterated.quaternion_covariance)


def test_small_rho_with_carried_covariance_warns(rng: np.random.Generator) -> None:
    q = random_quaternion(rng)
    o = rng.uniform(-0.08, 0.08, size=(15, 3))
    s = o @ Q.matrix_from_quaternion(q).T + rng.normal(scale=0.005, size=o.shape)
    with pytest.warns(at.CovarianceWarning, match="covariance_mode='iterated' or increase rho"):
        carried = at.register(o, s, covariance_mode="carried", rho=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        iterated = at.register(o, s)
    # The mean stays usable; only the covariance lost its meaning.
    assert _angle(carried.quaternion, iterated.quaternion) < np.radians(2)


def test_pairings() -> None:
    i, j = pair_indices(5, TIQFOptions())
    assert list(zip(i, j, strict=True)) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    i, j = pair_indices(5, TIQFOptions(pairing="all"))
    assert len(i) == 10 and np.all(i < j)
    a = pair_indices(30, TIQFOptions(pairing="random", pair_seed=3))
    b = pair_indices(30, TIQFOptions(pairing="random", pair_seed=3))
    c = pair_indices(30, TIQFOptions(pairing="random", pair_seed=4))
    assert len(a[0]) == 90 and np.array_equal(a[0], b[0]) and not np.array_equal(a[0], c[0])


# --- unknown correspondences ----------------------------------------------------------------

#: docs/method.md §2 measures 57 % of registrations below 1 deg (plane correspondences, 30
#: noise-free contacts, ±30 deg / ±50 mm); 0.45 is about its one-sided 99 % binomial lower
#: bound over 100 runs (0.57 - 2.33 * 0.05).
SUCCESS_BAR = 0.45


@pytest.mark.slow
def test_unknown_correspondences_from_paper_initial_error(bunny: at.ObjectModel) -> None:
    rng = np.random.default_rng(7)
    errors, start = [], []
    for _ in range(100):
        true, contacts, initial = paper_case(bunny, rng, 30)
        result = at.register_to_model(bunny, contacts, initial)
        errors.append(np.degrees(_angle(result.quaternion, true.quaternion)))
        start.append(np.degrees(_angle(initial.quaternion, true.quaternion)))
        assert np.isfinite(result.residual)
    success = np.mean(np.array(errors) < 1.0)
    assert success >= SUCCESS_BAR, (success, np.median(errors))
    assert np.median(errors) < 0.5 * np.median(start)
    # The reason for plane correspondences (docs/method.md §2): the raw sample points do worse.
    rng = np.random.default_rng(7)
    raw = []
    for _ in range(100):
        true, contacts, initial = paper_case(bunny, rng, 30)
        result = at.register_to_model(bunny, contacts, initial, correspondence="sample")
        raw.append(np.degrees(_angle(result.quaternion, true.quaternion)))
    assert success > np.mean(np.array(raw) < 1.0) + 0.15


def test_registration_improves_on_initial_pose(potato: at.ObjectModel, rng: np.random.Generator) -> None:
    before, after = [], []
    for _ in range(10):
        true, contacts, initial = paper_case(potato, rng, 20)
        result = at.register_to_model(potato, contacts, initial)
        before.append(_angle(initial.quaternion, true.quaternion))
        after.append(_angle(result.quaternion, true.quaternion))
        assert result.residual < np.mean(potato.distance_to_surface(contacts, initial))
    # Every registration lowers the rotation error, and the typical one by more than half.
    assert np.all(np.array(after) < np.array(before))
    assert np.median(after) < 0.5 * np.median(before)


def test_incremental_equals_batch(potato: at.ObjectModel, rng: np.random.Generator) -> None:
    _true, contacts, initial = paper_case(potato, rng, 12, noise=0.002)
    touch = at.TouchFilter(potato, initial)
    assert touch.add(contacts[0]) is None and touch.add(contacts[1]) is None
    assert touch.pose == initial
    for k in range(2, len(contacts)):
        incremental = touch.add(contacts[k])
        batch = at.register_to_model(potato, contacts[: k + 1], initial)
        assert incremental is not None
        assert np.array_equal(incremental.quaternion, batch.quaternion)
        assert np.array_equal(incremental.quaternion_covariance, batch.quaternion_covariance)
    assert np.array_equal(touch.contacts, contacts)
    # The filter restarts from the initial pose and prior at every contact; carrying
    # the previous estimate instead would give another answer, so this is observable.
    carried = at.register_to_model(
        potato, contacts, at.register_to_model(potato, contacts[:-1], initial).pose
    )
    assert not np.array_equal(carried.quaternion, touch.result.quaternion)


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "scene", "match"),
    [
        (np.zeros((4, 2)), np.zeros((4, 2)), r"shape \(n, 3\); received an array of shape \(4, 2\)"),
        (np.ones((2, 3)), np.ones((2, 3)), "at least 3 points"),
        (np.ones((5, 3)), np.ones((5, 3)), "identical"),
        (np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [1, 2, 3]), "collinear"),
        (np.eye(3), np.eye(4)[:, :3], r"same shape; received \(3, 3\) and \(4, 3\)"),
        ([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], np.eye(3), "non-finite"),
        ([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]], np.eye(3), "non-finite"),
        ("abc", np.eye(3), "numeric"),
    ],
)
def test_register_rejects_bad_input(model: object, scene: object, match: str) -> None:
    with pytest.raises(at.InputError, match=match):
        at.register(model, scene)


def test_observability_error_is_an_input_error() -> None:
    assert issubclass(at.ObservabilityError, at.InputError) and issubclass(at.ObservabilityError, ValueError)
    with pytest.raises(at.InputError, match="all identical") as caught:
        at.register(np.ones((4, 3)), np.ones((4, 3)))
    assert type(caught.value) is at.ObservabilityError
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(at.ObservabilityError, match="collinear"):
        at.register(line, line)


def test_bad_options_are_named() -> None:
    with pytest.raises(at.InputError, match="pairing must be one of"):
        at.register(np.eye(3), np.eye(3), pairing="nearest")
    with pytest.raises(at.InputError, match="unknown TIQF option"):
        at.register(np.eye(3), np.eye(3), rhoo=1.0)
    with pytest.raises(at.InputError, match="rho must be a finite positive number"):
        TIQFOptions(rho=float("nan"))


def test_register_to_model_rejects_bad_input(potato: at.ObjectModel) -> None:
    with pytest.raises(at.InputError, match="initial_pose"):
        at.register_to_model(potato, np.eye(3), np.eye(4))  # type: ignore[arg-type]
    with pytest.raises(at.ObservabilityError, match="collinear"):
        at.register_to_model(potato, np.outer(np.arange(4.0), [0, 0, 0.01]), at.Pose.identity())
    with pytest.raises(at.InputError, match=r"contact must have shape \(3,\)"):
        at.TouchFilter(potato, at.Pose.identity()).add([1.0, 2.0])


def test_incremental_with_noise_equals_batch(potato: at.ObjectModel, rng: np.random.Generator) -> None:
    _, contacts, initial = paper_case(potato, rng, 8, noise=0.002)
    sigma = [0.001, None, 0.004, None, 0.002, 0.001, None, 0.003]
    touch = at.TouchFilter(potato, initial, default_noise=0.002)
    for point, s in zip(contacts, sigma, strict=True):
        result = touch.add(point, s)
    filled = np.array([0.002 if s is None else s for s in sigma])
    batch = at.register_to_model(potato, contacts, initial, noise=filled)
    assert result is not None and np.array_equal(result.quaternion, batch.quaternion)
    assert np.array_equal(touch.noise, filled)
    plain = at.register_to_model(potato, contacts, initial)
    assert not np.array_equal(plain.quaternion_covariance, batch.quaternion_covariance)


def test_noisy_registrations_converge(potato: at.ObjectModel) -> None:
    # Under noise the step tolerances alone were met in 12-35 % of a sweep's
    # registrations; the stall test must make nearly all of them converge, and
    # never with a worse objective than the best state seen.
    rng = np.random.default_rng(21)
    results, steps_only = [], []
    for _ in range(40):
        _true, contacts, initial = paper_case(potato, rng, 15, noise=0.005)
        results.append(at.register_to_model(potato, contacts, initial))
        steps_only.append(at.register_to_model(potato, contacts, initial, stall_patience=1000))
    rate = np.mean([r.converged for r in results])
    assert rate >= 0.85 and rate >= np.mean([r.converged for r in steps_only]) + 0.5
    assert np.median([r.iterations for r in results]) < 0.5 * np.median([r.iterations for r in steps_only])
    # Stopping early costs little fit: the median residual stays close to that of 100 iterations.
    new_fit = np.median([r.residual for r in results])
    old_fit = np.median([r.residual for r in steps_only])
    assert new_fit <= 1.2 * old_fit, (new_fit, old_fit)


def test_no_file_cites_a_spec_outside_the_repository() -> None:
    root = Path(__file__).resolve().parents[3]
    files = [root / "README.md", *root.glob("docs/*.md"), *root.glob("src/activetouch/*.py")]
    files += [*root.glob("benchmarks/*.py"), *root.glob("examples/*.py")]
    offenders = [f.name for f in files if "ALGORITHM.md" in f.read_text(encoding="utf-8")]
    assert offenders == []
    assert {"method.md", "estimators.md", "planning.md"} <= {p.name for p in root.glob("docs/*.md")}
