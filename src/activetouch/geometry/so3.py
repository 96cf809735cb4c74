"""Rotation vectors: exponential and logarithm maps of SO(3), batched over leading axes.

:func:`exp_matrix` is the exponential of one vector, compiled, for the kernels.

A rotation vector ``phi`` (radians, axis times angle) acts on the left of a rotation,
``R <- exp([phi]_x) R``; this is the perturbation the hypothesis estimator uses.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._jit import jit

FloatArray = NDArray[np.float64]

_SMALL = 1e-8


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrices ``[v]_x``, shape ``(..., 3, 3)``, of vectors ``(..., 3)``."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def exp(phi: FloatArray) -> FloatArray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (Rodrigues)."""
    angle = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = angle < _SMALL
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


@jit
def exp_matrix(p0: float, p1: float, p2: float) -> FloatArray:
    """``exp([p]_x)`` (3, 3) of one rotation vector, compiled: :func:`exp` for kernels.

    The same Rodrigues formula, ``I + (sin a / a) K + ((1 - cos a) / a^2) K^2``,
    element by element; every compiled kernel that turns a rotation vector into a
    matrix calls this one.
    """
    ang = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if ang < _SMALL:
        c1, c2 = 1.0, 0.5
    else:
        c1, c2 = np.sin(ang) / ang, (1.0 - np.cos(ang)) / (ang * ang)
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = -p2, p1, p2, -p0, -p1, p0
    e = np.empty((3, 3))
    for x in range(3):
        for y in range(3):
            kk = k[x, 0] * k[0, y] + k[x, 1] * k[1, y] + k[x, 2] * k[2, y]
            e[x, y] = (1.0 if x == y else 0.0) + c1 * k[x, y] + c2 * kk
    return e


def angle(rot: FloatArray) -> FloatArray:
    """Rotation angles (radians, in [0, pi]) of rotation matrices ``(..., 3, 3)``."""
    cos = 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def log(rot: FloatArray) -> FloatArray:
    """Rotation vectors ``(..., 3)`` of rotation matrices ``(..., 3, 3)``, angles in [0, pi].

    From the skew part, ``sin(a) axis``, and the angle from ``atan2`` of sine and
    cosine, accurate near 0; within 0.01 rad of pi, where the skew part vanishes,
    through the unit quaternion instead.
    """
    vee = 0.5 * np.stack(
        [rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0], rot[..., 1, 0] - rot[..., 0, 1]],
        axis=-1,
    )
    sin = np.linalg.norm(vee, axis=-1)
    cos = 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)
    theta = np.arctan2(sin, cos)
    scale = np.where(sin < _SMALL, 1.0, theta / np.where(sin < _SMALL, 1.0, sin))
    out = vee * scale[..., None]
    near_pi = theta > np.pi - 0.01
    if np.any(near_pi):
        from .quaternion import quaternion_from_matrix

        q = quaternion_from_matrix(rot[near_pi])
        vec = q[..., 1:]
        half = np.linalg.norm(vec, axis=-1)
        out[near_pi] = vec * (2.0 * np.arctan2(half, q[..., 0]) / half)[..., None]
    return out


def left_jacobian_inverse(phi: FloatArray) -> FloatArray:
    """``J_l(phi)^-1``, shape ``(..., 3, 3)``: ``log(exp(d) exp(phi)) = phi + J_l^-1 d + O(d^2)``."""
    angle = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    coef = np.where(small, 1.0 / 12.0, (1.0 - 0.5 * safe * np.sin(safe) / (1.0 - np.cos(safe))) / safe**2)
    return np.eye(3) - 0.5 * k + coef * (k @ k)


@jit
def log_matrix(m: FloatArray) -> FloatArray:
    """Rotation vector of a 3x3 rotation matrix, compiled (the NumPy reference is :func:`log`)."""
    v = np.empty(3)
    v[0] = 0.5 * (m[2, 1] - m[1, 2])
    v[1] = 0.5 * (m[0, 2] - m[2, 0])
    v[2] = 0.5 * (m[1, 0] - m[0, 1])
    s = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    c = 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)
    theta = np.arctan2(s, c)
    if theta <= np.pi - 0.01:
        scale = 1.0 if s < 1e-8 else theta / s
        return v * scale
    # Near pi the skew part vanishes. The symmetric part is cos I + (1 - cos) a a^T:
    # its column at the largest diagonal entry, less cos on the diagonal, is along a.
    k = 0
    if m[1, 1] > m[k, k]:
        k = 1
    if m[2, 2] > m[k, k]:
        k = 2
    axis = np.empty(3)
    for r in range(3):
        axis[r] = 0.5 * (m[r, k] + m[k, r])
    axis[k] = m[k, k] - c
    norm = np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    axis /= norm
    if axis[0] * v[0] + axis[1] * v[1] + axis[2] * v[2] < 0.0:
        axis = -axis
    return axis * theta


@jit
def rotate(m: FloatArray, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``m @ (x, y, z)`` for a 3x3 ``m``, as three floats.

    Spelled out and allocation-free: numba's ``@`` calls BLAS (microseconds a call)
    and a small array per contact and hypothesis would dominate the inner loop.
    """
    return (
        m[0, 0] * x + m[0, 1] * y + m[0, 2] * z,
        m[1, 0] * x + m[1, 1] * y + m[1, 2] * z,
        m[2, 0] * x + m[2, 1] * y + m[2, 2] * z,
    )


@jit
def rotate_back(m: FloatArray, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``m.T @ (x, y, z)`` for a 3x3 ``m``, as three floats."""
    return (
        m[0, 0] * x + m[1, 0] * y + m[2, 0] * z,
        m[0, 1] * x + m[1, 1] * y + m[2, 1] * z,
        m[0, 2] * x + m[1, 2] * y + m[2, 2] * z,
    )
