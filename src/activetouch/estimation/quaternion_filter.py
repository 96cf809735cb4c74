"""The TIQF measurement update, batched, in covariance and information form.

Reference: Murali, Dahiya and Kaboli, "An Empirical Evaluation of Various Information
Gain Criteria for Active Tactile Action Selection for Pose Estimation" (2022), and
Choukroun, Bar-Itzhack and Oshman, "Novel quaternion Kalman filter", IEEE Trans.
Aerospace and Electronic Systems 42(1), 2006, doi:10.1109/TAES.2006.1603402, for the
state-dependent pseudo-measurement noise. Corrections: docs/method.md §2.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..geometry.linalg import symmetrize
from ..geometry.so3 import skew

FloatArray = NDArray[np.float64]

#: Below this norm the unnormalised posterior mean has lost its direction.
MIN_STATE_NORM = 1e-12


def pseudo_measurement_matrix(s: FloatArray, o: FloatArray) -> FloatArray:
    """TIQF pseudo-measurement matrix ``H(s, o)``.

    For a scene difference vector ``s = R(q) o``, the pure-quaternion identity
    ``s̃ ⊗ q - q ⊗ õ = 0`` reads ``H q = 0`` with::

        H = [[0,      -(s - o)^T],
             [s - o,  [s + o]_x ]]

    This corrects the two typos of the matrix printed by Murali et al. (2022); with
    ``-[s + o]_x`` the null vector would be the conjugate ``q*`` (docs/method.md §2).

    Parameters
    ----------
    s, o : ndarray, shape (..., 3)
        Scene and model difference vectors (metres); leading axes broadcast.

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    s, o = np.broadcast_arrays(s, o)
    d = s - o
    h = np.zeros((*s.shape[:-1], 4, 4))
    h[..., 0, 1:] = -d
    h[..., 1:, 0] = d
    h[..., 1:, 1:] = skew(s + o)
    return h


def measurement_noise(x: FloatArray, cov: FloatArray, rho: float) -> FloatArray:
    """State-dependent pseudo-measurement noise of one pair (Choukroun 2006).

    ``Σ_h = (ρ/4) [tr(M) I_4 - M]`` with ``M = x x^T + Σ``.

    Parameters
    ----------
    x : ndarray, shape (..., 4)
        Prior mean (unit quaternion).
    cov : ndarray, shape (..., 4, 4)
        Prior covariance.
    rho : float
        Noise scale (m^2 for difference vectors in metres).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    m = x[..., :, None] * x[..., None, :] + cov
    trace = np.trace(m, axis1=-2, axis2=-1)[..., None, None]
    return (rho / 4.0) * (trace * np.eye(4) - m)


def information(h: FloatArray, noise: FloatArray) -> FloatArray:
    """``Σ_k H_k^T Σ_h^{-1} H_k`` for pairs sharing one noise block.

    Parameters
    ----------
    h : ndarray, shape (..., m, 4, 4)
        Pseudo-measurement matrices of ``m`` pairs.
    noise : ndarray, shape (..., 4, 4)
        Their common noise covariance (symmetric positive definite).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    m = h.shape[-3]
    # Σ_k (H_k^T W) H_k as one (4 x 4m) @ (4m x 4) product; W is the inverse of a
    # well-conditioned 4x4 noise block, and batched 4x4 solves cost far more here.
    weight = np.linalg.inv(noise)[..., None, :, :]
    left = np.swapaxes(np.swapaxes(h, -1, -2) @ weight, -3, -2).reshape((*h.shape[:-3], 4, 4 * m))
    return symmetrize(left @ h.reshape((*h.shape[:-3], 4 * m, 4)))


def update_information(
    x: FloatArray, cov: FloatArray, h: FloatArray, rho: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One TIQF update in information form, then normalisation.

    ``Σ⁺ = (Σ̄⁻¹ + Σ_k H_k^T Σ_h⁻¹ H_k)⁻¹``, ``x = Σ⁺ Σ̄⁻¹ x̄``, then
    ``x ← x/‖x‖``, ``Σ ← Σ⁺/‖x‖²``. Only 4x4 algebra, whatever the number of pairs.

    Parameters
    ----------
    x : ndarray, shape (..., 4)
    cov : ndarray, shape (..., 4, 4)
    h : ndarray, shape (..., m, 4, 4)
    rho : float

    Returns
    -------
    x : ndarray, shape (..., 4)
        Normalised posterior mean.
    cov : ndarray, shape (..., 4, 4)
        Normalised posterior covariance.
    norm : ndarray, shape (...)
        ``‖x‖`` before normalisation; tiny values mean the update collapsed.
    """
    noise = measurement_noise(x, cov, rho)
    # Σ̄⁻¹ x̄ and Σ̄⁻¹ in one solve, then Σ⁺ and x from one solve against the posterior information.
    rhs = np.concatenate([x[..., :, None], np.broadcast_to(np.eye(4), cov.shape)], axis=-1)
    prior = np.linalg.solve(cov, rhs)
    post_info = symmetrize(prior[..., 1:]) + information(h, noise)
    post = np.linalg.solve(post_info, np.concatenate([prior[..., :1], rhs[..., 1:]], axis=-1))
    return _normalise(post[..., 0], symmetrize(post[..., 1:]))


def update_shared_prior(
    x: FloatArray, cov: FloatArray, h: FloatArray, rho: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`update_information` of one prior against a batch of measurement sets.

    The look-ahead case: every candidate touch updates the same prior. The noise,
    its inverse and the prior information are computed once, then one batched
    solve gives all posteriors; the result equals :func:`update_information` per
    candidate.

    Parameters
    ----------
    x : ndarray, shape (4,)
    cov : ndarray, shape (4, 4)
    h : ndarray, shape (B, m, 4, 4)
    rho : float

    Returns
    -------
    x : ndarray, shape (B, 4)
    cov : ndarray, shape (B, 4, 4)
    norm : ndarray, shape (B,)
    """
    noise = measurement_noise(x, cov, rho)
    prior = np.linalg.solve(cov, np.concatenate([x[:, None], np.eye(4)], axis=1))
    post_info = symmetrize(prior[:, 1:]) + information(h, noise)
    rhs = np.broadcast_to(np.concatenate([prior[:, :1], np.eye(4)], axis=1), (*post_info.shape[:-1], 5))
    post = np.linalg.solve(post_info, rhs)
    return _normalise(post[..., 0], symmetrize(post[..., 1:]))


def update_covariance(
    x: FloatArray, cov: FloatArray, h: FloatArray, rho: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One TIQF update in covariance (Kalman gain) form, then normalisation.

    Stacks the ``m`` pairs into a ``4m x 4`` matrix with block-diagonal noise:
    ``K = Σ̄ H^T (H Σ̄ H^T + Σ_h)^-1``, ``x = x̄ - K H x̄``, ``Σ = (I - K H) Σ̄``.
    Same arguments and returns as :func:`update_information`.
    """
    m = h.shape[-3]
    stacked = h.reshape((*h.shape[:-3], 4 * m, 4))
    noise = measurement_noise(x, cov, rho)
    block = np.zeros((*h.shape[:-3], 4 * m, 4 * m))
    for k in range(m):
        block[..., 4 * k : 4 * k + 4, 4 * k : 4 * k + 4] = noise
    cov_ht = cov @ np.swapaxes(stacked, -1, -2)
    innovation = symmetrize(stacked @ cov_ht + block)
    gain = np.swapaxes(np.linalg.solve(innovation, np.swapaxes(cov_ht, -1, -2)), -1, -2)
    hx = np.einsum("...ij,...j->...i", stacked, x)
    post_x = x - np.einsum("...ij,...j->...i", gain, hx)
    post_cov = symmetrize((np.eye(4) - gain @ stacked) @ cov)
    return _normalise(post_x, post_cov)


def _normalise(x_post: FloatArray, cov_post: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    norm = np.linalg.norm(x_post, axis=-1)
    safe = np.where(norm > 0, norm, 1.0)
    return x_post / safe[..., None], cov_post / (safe**2)[..., None, None], norm
