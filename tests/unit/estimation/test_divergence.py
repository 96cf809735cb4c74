from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

from activetouch import InputError
from activetouch.planning import criteria as D


def _spd(rng: np.random.Generator, d: int, log_range: float = 1.0) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    return (q * np.exp(rng.uniform(-log_range, log_range, d))) @ q.T


def _quaternion_like(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A normalised TIQF-like covariance: tiny across the state, huge along it."""
    x = rng.normal(size=4)
    x /= np.linalg.norm(x)
    basis = np.linalg.svd(np.eye(4) - np.outer(x, x))[0][:, :3]
    small = basis @ np.diag(np.exp(rng.uniform(np.log(1e-6), np.log(1e-2), 3))) @ basis.T
    return x, small + 1e4 * np.outer(x, x)


@st.composite
def gaussians(draw: st.DrawFn, d: int = 4, badly_conditioned: bool = True) -> tuple[np.ndarray, ...]:
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["plain", "wide", "quaternion"] if badly_conditioned else ["plain"]))
    if kind == "quaternion":
        mp, cp = _quaternion_like(rng)
        mq = mp + rng.normal(scale=1e-2, size=4)
        cq = cp + _spd(rng, 4, 0.5) * 1e-3
        return mp, cp, mq, cq
    log_range = 1.0 if kind == "plain" else 6.0
    return rng.normal(size=d), _spd(rng, d, log_range), rng.normal(size=d), _spd(rng, d, log_range)


# --- against Monte Carlo ---------------------------------------------------------------------

N_MC = 400_000


def _mc_case(seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    d = 4
    mp, mq = rng.normal(scale=0.3, size=d), rng.normal(scale=0.3, size=d)
    cp = _spd(rng, d, 0.3)
    cq = cp + 0.3 * _spd(rng, d, 0.3)
    return mp, cp, mq, cq


def _log_ratio_samples(seed: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    mp, cp, mq, cq = _mc_case(seed)
    rng = np.random.default_rng(seed + 1)
    x = rng.multivariate_normal(mp, cp, size=N_MC)
    return x, multivariate_normal(mp, cp).logpdf(x) - multivariate_normal(mq, cq).logpdf(x), (mp, cp, mq, cq)


def _assert_within(closed: float, samples: np.ndarray, k: float = 5.0) -> None:
    estimate = samples.mean()
    se = samples.std(ddof=1) / np.sqrt(len(samples))
    assert abs(closed - estimate) < k * se + 1e-12, (closed, estimate, se)


@pytest.mark.parametrize("seed", [1, 2])
def test_kl_against_monte_carlo(seed: int) -> None:
    _, log_ratio, args = _log_ratio_samples(seed)
    _assert_within(float(D.kl(*args)), log_ratio)


@pytest.mark.parametrize("alpha", [0.3, 0.7])
def test_renyi_against_monte_carlo(alpha: float) -> None:
    _, log_ratio, args = _log_ratio_samples(3)
    # D_α = 1/(α-1) ln E_p[(p/q)^(α-1)]; the delta method carries the standard error through ln.
    w = np.exp((alpha - 1) * log_ratio)
    mean, se = w.mean(), w.std(ddof=1) / np.sqrt(len(w))
    estimate = np.log(mean) / (alpha - 1)
    se_d = se / (mean * abs(alpha - 1))
    assert abs(float(D.renyi(*args, alpha=alpha)) - estimate) < 5 * se_d


def test_bhattacharyya_against_monte_carlo() -> None:
    _, log_ratio, args = _log_ratio_samples(4)
    w = np.exp(-0.5 * log_ratio)  # sqrt(q/p) under p: the Bhattacharyya coefficient
    mean, se = w.mean(), w.std(ddof=1) / np.sqrt(len(w))
    assert abs(float(D.bhattacharyya(*args)) + np.log(mean)) < 5 * se / mean


def test_fisher_against_monte_carlo() -> None:
    x, _, (mp, cp, mq, cq) = _log_ratio_samples(5)
    grad_p = -np.linalg.solve(cp, (x - mp).T).T
    grad_q = -np.linalg.solve(cq, (x - mq).T).T
    _assert_within(float(D.fisher(mp, cp, mq, cq)), np.sum((grad_p - grad_q) ** 2, axis=1))


def test_wasserstein_against_sorted_samples_in_1d() -> None:
    # In 1-D the optimal coupling is monotone: W2² = E[(F_p⁻¹(U) - F_q⁻¹(U))²].
    rng = np.random.default_rng(6)
    a, b = np.sort(rng.normal(0.3, 1.5, N_MC)), np.sort(rng.normal(-0.2, 0.7, N_MC))
    closed = float(D.wasserstein(np.array([0.3]), np.array([[2.25]]), np.array([-0.2]), np.array([[0.49]])))
    _assert_within(closed, (a - b) ** 2, k=8.0)


# --- identities ------------------------------------------------------------------------------

ALL = sorted(D.CRITERIA)


@settings(max_examples=60, deadline=None)
@given(gaussians())
def test_zero_for_identical_and_non_negative(case: tuple[np.ndarray, ...]) -> None:
    mp, cp, mq, cq = case
    for name in ("kl", "renyi", "fisher", "bhattacharyya", "wasserstein"):
        fn = D.get_criterion(name)
        same = float(fn(mp, cp, mp, cp))
        assert abs(same) < 1e-6 * max(1.0, np.abs(cp).max()), (name, same)
        value = float(fn(mp, cp, mq, cq))
        assert np.isfinite(value) and value >= -1e-8 * max(1.0, np.abs(cp).max(), np.abs(cq).max()), (
            name,
            value,
        )


@settings(max_examples=40, deadline=None)
@given(gaussians(badly_conditioned=False))
def test_renyi_tends_to_kl(case: tuple[np.ndarray, ...]) -> None:
    kl = float(D.kl(*case))
    assert float(D.renyi(*case, alpha=1 - 1e-7)) == pytest.approx(kl, rel=1e-4, abs=1e-6)
    assert float(D.renyi(*case, alpha=0.999)) == pytest.approx(kl, rel=0.05, abs=1e-3)


@settings(max_examples=60, deadline=None)
@given(gaussians())
def test_symmetric_ones_are_symmetric(case: tuple[np.ndarray, ...]) -> None:
    mp, cp, mq, cq = case
    for fn in (D.bhattacharyya, D.wasserstein):
        a, b = float(fn(mp, cp, mq, cq)), float(fn(mq, cq, mp, cp))
        assert a == pytest.approx(b, rel=1e-6, abs=1e-9 * max(1.0, np.abs(cp).max()))


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
@settings(max_examples=60, deadline=None)
@given(gaussians())
def test_wasserstein_matches_scipy_sqrtm(case: tuple[np.ndarray, ...]) -> None:
    mp, cp, mq, cq = case
    root = scipy.linalg.sqrtm(cp)
    direct = np.sum((mp - mq) ** 2) + np.trace(cp + cq - 2 * scipy.linalg.sqrtm(root @ cq @ root)).real
    # scipy's sqrtm of the ill-conditioned product itself errs by ~1e-9 of the trace.
    scale = max(1.0, np.trace(cp), np.trace(cq))
    assert float(D.wasserstein(mp, cp, mq, cq)) == pytest.approx(direct, rel=1e-6, abs=1e-7 * scale)


@settings(max_examples=60, deadline=None)
@given(gaussians(), st.floats(1e-4, 1e4))
def test_affine_invariance(case: tuple[np.ndarray, ...], c: float) -> None:
    mp, cp, mq, cq = case
    for name in ("kl", "renyi", "bhattacharyya"):
        fn = D.get_criterion(name)
        base = float(fn(mp, cp, mq, cq))
        scaled = float(fn(np.sqrt(c) * mp, c * cp, np.sqrt(c) * mq, c * cq))
        assert scaled == pytest.approx(base, rel=1e-6, abs=1e-8), name
        equal_means = float(fn(mp, c * cp, mp, c * cq))
        assert equal_means == pytest.approx(float(fn(mp, cp, mp, cq)), rel=1e-6, abs=1e-8), name


def test_fisher_and_wasserstein_are_not_scale_invariant() -> None:
    rng = np.random.default_rng(0)
    mp, cp, cq = rng.normal(size=4), _spd(rng, 4), _spd(rng, 4)
    for fn in (D.fisher, D.wasserstein):
        assert float(fn(mp, 10 * cp, mp, 10 * cq)) != pytest.approx(float(fn(mp, cp, mp, cq)), rel=1e-3)


def test_batched_equals_loop() -> None:
    cases = [_mc_case(s) for s in range(7)]
    stacked = [np.stack(part) for part in zip(*cases, strict=True)]
    for name in ALL:
        fn = D.get_criterion(name)
        batched = fn(*stacked)
        assert batched.shape == (7,)
        assert np.allclose(batched, [float(fn(*c)) for c in cases], rtol=1e-12, atol=1e-12)
        # One prior against many posteriors, unbatched on the prior side.
        shared = fn(stacked[0], stacked[1], cases[0][2], cases[0][3])
        assert np.allclose(
            shared, [float(fn(c[0], c[1], cases[0][2], cases[0][3])) for c in cases], rtol=1e-12
        )


def test_registry() -> None:
    D.register_criterion("mean_shift", lambda mp, cp, mq, cq: np.linalg.norm(mp - mq, axis=-1))
    try:
        assert float(
            D.get_criterion("mean_shift")(np.ones(2), np.eye(2), np.zeros(2), np.eye(2))
        ) == pytest.approx(np.sqrt(2))
    finally:
        del D.CRITERIA["mean_shift"]
    with pytest.raises(InputError, match="unknown criterion 'nope'; known: bhattacharyya"):
        D.get_criterion("nope")
    with pytest.raises(InputError, match="other than 'random'"):
        D.register_criterion("random", D.kl)
    with pytest.raises(InputError, match="alpha must be positive"):
        D.renyi(np.zeros(2), np.eye(2), np.zeros(2), np.eye(2), alpha=1.0)


@pytest.mark.parametrize("d", [3, 6])
def test_rank_one_closed_forms_equal_the_general_divergences(d: int) -> None:
    rng = np.random.default_rng(d)
    for _ in range(20):
        prior = _spd(rng, d, 1.0)
        g = rng.normal(size=(15, d)) * np.exp(rng.uniform(-2, 2, (15, 1)))
        # The posterior from the information, by inversion: independent of Sherman-Morrison.
        post = np.linalg.inv(np.linalg.inv(prior)[None] + g[:, :, None] * g[:, None, :])
        gamma = np.einsum("bi,ij,bj->b", g, prior, g)
        for name in ("dopt", "kl", "renyi", "bhattacharyya", "fisher"):
            closed = D.rank_one_scores(name, gamma, g, alpha=0.4)
            general = D.get_criterion(name, alpha=0.4)(np.zeros((15, d)), post, np.zeros(d), prior)
            np.testing.assert_allclose(closed, general, rtol=1e-8, err_msg=name)
    assert D.rank_one_scores("wasserstein", gamma, g) is None
    # A criterion registered under a built-in's name is the one that scores.
    saved = D.CRITERIA["kl"]
    D.register_criterion("kl", lambda mp, cp, mq, cq: np.zeros(cp.shape[:-2]))
    try:
        assert D.rank_one_scores("kl", gamma, g) is None
    finally:
        D.CRITERIA["kl"] = saved
