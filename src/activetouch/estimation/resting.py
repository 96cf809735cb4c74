"""An object resting on a table: the box of its centroid, its draws and its cost terms, batched."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..geometry import so3
from ..geometry.plane import SupportPlane
from ..objects.stable import StablePoses

__all__ = ["region_bounds", "resting_poses", "support_terms"]

FloatArray = NDArray[np.float64]


def support_terms(
    plane: SupportPlane,
    hull: FloatArray,
    stable: StablePoses,
    height_sd: float,
    tilt_sd: float,
    rot: FloatArray,
    u: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The plane's cost (H,) and its Gauss-Newton terms ``J^T J`` (H, 6, 6), ``J^T r`` (H, 6).

    The height term: the lowest hull vertex ``p`` of each hypothesis (centroid
    coordinates: ``R``, ``u``) lies on the plane, residual ``(n · p - h) / height_sd``
    with row ``[(p - u) × n ; n] / height_sd``. The tilt term:
    ``-log Σ_k π_k exp(-|e_k|² / (2 tilt_sd²))``, ``e_k = (R d_k) × (-n)`` the sine
    of the tilt between the hypothesis' down and stable pose ``k``'s down ``d_k``;
    its Gauss-Newton terms are the poses' Gaussians' weighted by their responsibilities.

    Parameters
    ----------
    plane : SupportPlane
    hull : ndarray, shape (V, 3)
        The model's convex hull vertices, centroid coordinates (metres).
    stable : StablePoses
        The model's stable poses (their downward directions and probabilities).
    height_sd, tilt_sd : float
        Metres, radians.
    rot : ndarray, shape (H, 3, 3)
    u : ndarray, shape (H, 3)
        The poses' rotations and centroid positions, metres.
    """
    n = plane.normal
    count = len(u)
    # The lowest hull vertex in the normal's direction, for every hypothesis at once.
    local_n = np.einsum("hji,j->hi", rot, n)  # R^T n
    lowest = np.argmin(hull @ local_n.T, axis=0)
    p = u + np.einsum("hij,hj->hi", rot, hull[lowest])
    r_h = (p @ n - plane.offset) / height_sd
    g = np.zeros((count, 6))
    g[:, :3] = np.cross(p - u, n) / height_sd
    g[:, 3:] = n / height_sd
    cost = 0.5 * r_h**2
    a = np.einsum("hi,hj->hij", g, g)
    b = g * r_h[:, None]
    # The tilt: each stable pose's down, moved by the hypothesis, against the world's down.
    down = -n
    w = np.einsum("hij,kj->hki", rot, stable.down)  # (H, K, 3)
    e = np.cross(w, down) / tilt_sd
    tilt_cost = 0.5 * np.einsum("hki,hki->hk", e, e) - np.log(stable.probabilities)[None]
    low = tilt_cost.min(axis=1)
    weight = np.exp(-(tilt_cost - low[:, None]))
    cost += low - np.log(weight.sum(axis=1))
    weight /= weight.sum(axis=1, keepdims=True)
    # d e_k / d φ = (w_k aᵀ - (a · w_k) I) / tilt_sd, a = -n, for R ← exp(φ) R; the
    # mixture's gradient weighs each pose's by its responsibility.
    jac = (np.einsum("hki,j->hkij", w, down) - (w @ down)[..., None, None] * np.eye(3)) / tilt_sd
    a[:, :3, :3] += np.einsum("hk,hkli,hklj->hij", weight, jac, jac)
    b[:, :3] += np.einsum("hk,hkli,hkl->hi", weight, jac, e)
    return cost, a, b


def region_bounds(
    centre: FloatArray, half: FloatArray, frame: FloatArray, heights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The world-axis box (low, high corners, metres) that holds a centroid over the rectangle
    ``centre ± half`` of the plane (its frame's first two axes) at every stable height (and 1 cm more)."""
    corners = np.array(
        [
            centre + sx * half[0] * frame[:, 0] + sy * half[1] * frame[:, 1] + h * frame[:, 2]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for h in (heights.min() - 0.01, heights.max() + 0.01)
        ]
    )
    return corners.min(axis=0), corners.max(axis=0)


def resting_poses(
    rng: np.random.Generator,
    count: int,
    stable: StablePoses,
    frame: FloatArray,
    tilt_sd: float,
    centre: FloatArray,
    half: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """``count`` resting poses (rotations (count, 3, 3), centroids (count, 3)): a stable pose by its
    probability, a uniform turn about the normal, a small tilt of s.d. ``tilt_sd`` (radians), and
    the centroid over the rectangle ``centre ± half`` (metres) at that pose's height."""
    if count == 0:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    k = rng.choice(len(stable), size=count, p=stable.probabilities)
    psi = rng.uniform(0.0, 2.0 * math.pi, count)
    turn = np.zeros((count, 3))
    turn[:, 2] = psi
    f = frame
    tilt = (rng.standard_normal((count, 2)) * tilt_sd) @ f[:, :2].T
    rot = so3.exp(tilt) @ f @ so3.exp(turn) @ stable.rotations[k]
    spot = rng.uniform(-1.0, 1.0, (count, 2)) * half
    u = centre + spot @ f[:, :2].T + stable.heights[k, None] * f[:, 2]
    return rot, u
