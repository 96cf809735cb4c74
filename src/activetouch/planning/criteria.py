"""Closed-form divergences between Gaussians, batched, any dimension.

Every function takes ``(mean_p, cov_p, mean_q, cov_q)`` with shapes ``(..., d)``
and ``(..., d, d)`` (leading axes broadcast) and returns ``(...)``: the divergence
of ``p`` (the look-ahead posterior) from ``q`` (the prior), ``Δ = μ_p - μ_q``.
Formulas as corrected in docs/method.md §3 (Murali et al. 2022, arXiv:2205.04697;
Gil, Alajaji and Linder, "Rényi divergence measures for commonly used univariate
continuous distributions", Information Sciences 249, 2013,
doi:10.1016/j.ins.2013.06.018, for the Rényi form).

Numerics: covariances are symmetrised; KL, Rényi and Bhattacharyya are evaluated
in the frame whitened by the Cholesky factor of ``Σ_q`` (their affine invariance
makes that exact), log-determinants come from ``slogdet`` or Cholesky diagonals,
inverses are applied by solves, square-root factors use a symmetric
eigendecomposition with negative eigenvalues clipped to zero. Terms that depend
only on ``q`` are computed once at ``q``'s own batch shape, so scoring many
posteriors against one prior does not repeat them.

KL, Rényi and Bhattacharyya are affine-invariant: scaling both covariances by
``c`` and ``Δ`` by ``√c`` leaves them unchanged (so with equal means, the overall
scale of the covariances does not matter). The Fisher divergence and the
2-Wasserstein distance are not: rank with them only within one problem.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..geometry.linalg import symmetrize

__all__ = [
    "CRITERIA",
    "Criterion",
    "bhattacharyya",
    "dopt",
    "fisher",
    "get_criterion",
    "kl",
    "rank_one_scores",
    "register_criterion",
    "renyi",
    "wasserstein",
]

FloatArray = NDArray[np.float64]


class Criterion(Protocol):
    """A divergence ``D(p ‖ q)`` between batched Gaussians."""

    def __call__(
        self, mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray
    ) -> FloatArray: ...


def _logdet(m: FloatArray) -> FloatArray:
    sign, value = np.linalg.slogdet(m)
    return np.asarray(np.where(sign > 0, value, np.nan), dtype=np.float64)


def _trace(m: FloatArray) -> FloatArray:
    return np.trace(m, axis1=-2, axis2=-1)


def _inverse(m: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.solve(m, np.broadcast_to(np.eye(m.shape[-1]), m.shape)), dtype=np.float64)


def _whiten(
    mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``p`` in the frame where ``q`` is standard: ``M = L⁻¹ Σ_p L⁻ᵀ``, ``δ = L⁻¹ Δ``, ``ln|Σ_q|``.

    ``L`` is the Cholesky factor of ``Σ_q``. Everything that depends on ``q`` alone is
    computed at ``q``'s own batch shape, so one prior against many posteriors costs
    one factorisation, not one per posterior.
    """
    chol = np.asarray(np.linalg.cholesky(symmetrize(cov_q)), dtype=np.float64)
    white = _inverse(chol)
    m = symmetrize(white @ symmetrize(cov_p) @ np.swapaxes(white, -1, -2))
    delta = np.einsum("...ij,...j->...i", white, mean_p - mean_q)
    logdet_q = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return m, delta, logdet_q


def _quad(cov: FloatArray, delta: FloatArray) -> FloatArray:
    """``Δ^T Σ^{-1} Δ`` by a solve."""
    return np.einsum("...i,...i->...", delta, np.linalg.solve(cov, delta[..., None])[..., 0])


def kl(mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray) -> FloatArray:
    """Kullback-Leibler divergence ``KL(p ‖ q)``.

    ``½ [ln(|Σ_q|/|Σ_p|) + tr(Σ_q⁻¹ Σ_p) - d + Δ^T Σ_q⁻¹ Δ]``, evaluated as
    ``½ [tr M - ln|M| - d + ‖δ‖²]`` in the frame whitened by ``Σ_q``.
    """
    m, delta, _ = _whiten(mean_p, cov_p, mean_q, cov_q)
    d = mean_p.shape[-1]
    return np.asarray(0.5 * (_trace(m) - _logdet(m) - d + np.sum(delta**2, axis=-1)))


def renyi(
    mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray, alpha: float = 0.3
) -> FloatArray:
    """Rényi divergence of order ``alpha`` (``0 < alpha``, ``alpha != 1``).

    ``(α/2) Δ^T Σ_α⁻¹ Δ - 1/(2(α-1)) ln(|Σ_α| / (|Σ_p|^(1-α) |Σ_q|^α))`` with
    ``Σ_α = α Σ_q + (1-α) Σ_p``, which must be positive definite (always so for
    ``0 < α < 1``). The paper's table drops the inverse of ``Σ_α``. Tends to KL
    as ``alpha -> 1``. Evaluated whitened by ``Σ_q``, where ``Σ_α = α I + (1-α) M``.
    """
    if not (alpha > 0 and alpha != 1 and np.isfinite(alpha)):
        raise InputError(f"alpha must be positive and different from 1; received {alpha!r}")
    m, delta, _ = _whiten(mean_p, cov_p, mean_q, cov_q)
    d = mean_p.shape[-1]
    mixed = alpha * np.eye(d) + (1 - alpha) * m
    log_ratio = _logdet(mixed) - (1 - alpha) * _logdet(m)
    return np.asarray(0.5 * alpha * _quad(mixed, delta) - log_ratio / (2 * (alpha - 1)))


def fisher(mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray) -> FloatArray:
    """Fisher divergence (relative Fisher information) ``E_p ‖∇ln p - ∇ln q‖²``.

    ``‖Σ_q⁻¹ Δ‖² + tr(Σ_q⁻² Σ_p - 2 Σ_q⁻¹ + Σ_p⁻¹)``. This is what the paper calls
    the "Fisher information metric"; it is not the Fisher-Rao distance.

    The trace equals ``tr(Σ_q⁻² D Σ_p⁻¹ D)`` with ``D = Σ_p - Σ_q``: the same value
    without the cancellation of three large terms when the covariances are
    ill-conditioned and close (it is exactly 0 for ``Σ_p = Σ_q``).
    """
    cov_p, cov_q = symmetrize(cov_p), symmetrize(cov_q)
    inv_q = _inverse(cov_q)
    grad = np.einsum("...ij,...j->...i", inv_q, mean_p - mean_q)
    diff = cov_p - cov_q
    spread = np.einsum("...ij,...ji->...", inv_q @ inv_q @ diff, np.linalg.solve(cov_p, diff))
    return np.asarray(np.sum(grad**2, axis=-1) + spread)


def bhattacharyya(mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray) -> FloatArray:
    """Bhattacharyya distance ``⅛ Δ^T Σ̄⁻¹ Δ + ½ ln(|Σ̄| / sqrt(|Σ_p| |Σ_q|))``, ``Σ̄ = (Σ_p + Σ_q)/2``.

    Evaluated whitened by ``Σ_q``, where ``Σ̄ = (I + M)/2``.
    """
    m, delta, _ = _whiten(mean_p, cov_p, mean_q, cov_q)
    mean_cov = 0.5 * (np.eye(mean_p.shape[-1]) + m)
    log_ratio = _logdet(mean_cov) - 0.5 * _logdet(m)
    return np.asarray(0.125 * _quad(mean_cov, delta) + 0.5 * log_ratio)


def _root_factor(m: FloatArray) -> FloatArray:
    """``F`` with ``F F^T = m`` from a symmetric eigendecomposition (negative eigenvalues clipped)."""
    w, v = np.linalg.eigh(symmetrize(m))
    return v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


def wasserstein(mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray) -> FloatArray:
    """Squared 2-Wasserstein distance ``‖Δ‖² + tr(Σ_p + Σ_q - 2 (Σ_p^½ Σ_q Σ_p^½)^½)``.

    ``tr((Σ_p^½ Σ_q Σ_p^½)^½)`` is the sum of the singular values of ``F_q^T F_p``
    (``F F^T = Σ``): the singular values are the square roots directly, so small
    eigenvalues keep their accuracy instead of losing half their digits to a
    square root of a rounded product.
    """
    cov_p, cov_q = symmetrize(cov_p), symmetrize(cov_q)
    delta = mean_p - mean_q
    cross = np.linalg.svd(np.swapaxes(_root_factor(cov_q), -1, -2) @ _root_factor(cov_p), compute_uv=False)
    value = np.sum(delta**2, axis=-1) + _trace(cov_p) + _trace(cov_q) - 2 * np.sum(cross, axis=-1)
    # Round-off can leave a tiny negative number for identical distributions.
    return np.asarray(np.maximum(value, 0.0))


def dopt(mean_p: FloatArray, cov_p: FloatArray, mean_q: FloatArray, cov_q: FloatArray) -> FloatArray:
    """D-optimal information gain ``½ ln(|Σ_q| / |Σ_p|)`` (nats); the means do not enter.

    After a rank-1 update of the information, ``Σ_p⁻¹ = Σ_q⁻¹ + g gᵀ``, it equals
    ``½ ln(1 + gᵀ Σ_q g)``. Scale-invariant: scaling both covariances leaves it unchanged.
    """
    return np.asarray(0.5 * (_logdet(symmetrize(cov_q)) - _logdet(symmetrize(cov_p))), dtype=np.float64)


def rank_one_scores(name: str, gamma: FloatArray, rows: FloatArray, alpha: float = 0.3) -> FloatArray | None:
    """A built-in criterion after a rank-1 information update with equal means, or ``None``.

    The look-ahead posterior ``p`` of the 6-D belief adds ``g gᵀ`` to the information of
    ``q``: ``Σ_p = Σ_q - Σ_q g gᵀ Σ_q / (1 + γ)``, ``γ = gᵀ Σ_q g``. Whitened by ``Σ_q``,
    ``Σ_p`` is the identity but for one eigenvalue ``1 / (1 + γ)``, so the affine-invariant
    criteria are functions of ``γ`` alone:

    * dopt ``½ ln(1 + γ)``;
    * KL ``½ [ln(1 + γ) - γ / (1 + γ)]``;
    * Rényi ``[ln(1 + αγ) - α ln(1 + γ)] / (2 (1 - α))``;
    * Bhattacharyya ``½ [ln(1 + γ/2) - ½ ln(1 + γ)]``.

    The Fisher divergence's ``tr(Σ_q⁻² D Σ_p⁻¹ D)``, with ``D = -Σ_q g gᵀ Σ_q / (1 + γ)``,
    is ``γ ‖g‖² / (1 + γ)``. The 2-Wasserstein distance has no such form, nor has a
    criterion registered under a built-in's name: for those the answer is ``None``.

    Parameters
    ----------
    name : str
    gamma : ndarray, shape (B,)
        ``gᵀ Σ_q g`` per candidate.
    rows : ndarray, shape (B, d)
        ``g`` per candidate (only Fisher reads them, for ``‖g‖²``).
    alpha : float
        Rényi's order.
    """
    function = CRITERIA.get(name)
    if function not in (dopt, kl, renyi, bhattacharyya, fisher):
        return None
    log1p = np.log1p(gamma)
    if function is dopt:
        return np.asarray(0.5 * log1p, dtype=np.float64)
    if function is kl:
        return np.asarray(0.5 * (log1p - gamma / (1.0 + gamma)), dtype=np.float64)
    if function is renyi:
        return np.asarray((np.log1p(alpha * gamma) - alpha * log1p) / (2.0 * (1.0 - alpha)), dtype=np.float64)
    if function is bhattacharyya:
        return np.asarray(0.5 * (np.log1p(0.5 * gamma) - 0.5 * log1p), dtype=np.float64)
    return np.asarray(gamma * np.einsum("bi,bi->b", rows, rows) / (1.0 + gamma), dtype=np.float64)


CRITERIA: dict[str, Criterion] = {
    "dopt": dopt,
    "kl": kl,
    "renyi": renyi,
    "fisher": fisher,
    "bhattacharyya": bhattacharyya,
    "wasserstein": wasserstein,
}


def register_criterion(name: str, function: Criterion) -> None:
    """Make ``function`` available as criterion ``name`` (for example in the planner).

    ``function(mean_p, cov_p, mean_q, cov_q)`` must accept batched arrays and
    return one score per batch element; larger means more informative.
    """
    if not isinstance(name, str) or not name or name == "random":
        raise InputError(f"a criterion needs a non-empty name other than 'random'; received {name!r}")
    if not callable(function):
        raise InputError(f"criterion {name!r} must be callable; received {type(function).__name__}")
    CRITERIA[name] = function


def get_criterion(
    name: str, *, alpha: float = 0.3
) -> Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]:
    """The criterion registered as ``name``; ``alpha`` is passed to Rényi."""
    if name not in CRITERIA:
        raise InputError(f"unknown criterion {name!r}; known: {', '.join(sorted(CRITERIA))}")
    function = CRITERIA[name]
    if function is renyi:
        return lambda mp, cp, mq, cq: renyi(mp, cp, mq, cq, alpha=alpha)
    return function
