"""Unit-quaternion algebra, scalar first.

Conventions (see ``docs/method.md`` §1):

* quaternions are arrays ``(..., 4)`` ordered ``(w, x, y, z)``, Hamilton product;
* ``matrix_from_quaternion(q)`` is the *active* rotation, ``s = R(q) o``;
* SciPy's :class:`~scipy.spatial.transform.Rotation` stores ``(x, y, z, w)``; the
  conversion happens only in :func:`rotation_from_quaternion` and
  :func:`quaternion_from_rotation`.

Every function is vectorised over any number of leading batch axes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .._jit import jit
from .._validation import as_float_array, check_finite
from ..errors import InputError

__all__ = [
    "align_sign",
    "check_quaternion",
    "conjugate",
    "geodesic_angle",
    "matrix_from_quaternion",
    "multiply",
    "normalize",
    "quaternion_from_euler",
    "quaternion_from_matrix",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
]

FloatArray = NDArray[np.float64]


def check_quaternion(q: Any, name: str = "quaternion", *, unit: bool = True) -> FloatArray:
    """Validate an array of quaternions of shape ``(..., 4)``.

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Quaternions ``(w, x, y, z)``.
    name : str
        Argument name used in the error message.
    unit : bool
        If true, the norm must lie in [0.9, 1.1] and is then normalised away: a
        small deviation is rounding (a quaternion written with few digits); a large
        one is a mistake (a rotation vector, Euler angles, or the wrong order), so
        it is refused rather than silently turned into some rotation.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    arr = as_float_array(q, name)
    if arr.ndim < 1 or arr.shape[-1] != 4:
        raise InputError(f"{name} must have shape (..., 4) ordered (w, x, y, z); received shape {arr.shape}")
    check_finite(arr, name)
    if unit:
        norm = np.linalg.norm(arr, axis=-1, keepdims=True)
        # One quaternion (a pose's): its norm checked as a number, the same division below.
        if norm.size == 1 and 0.9 <= float(norm.flat[0]) <= 1.1:
            return arr / norm
        if np.any(norm < 1e-12):
            raise InputError(f"{name} must be non-zero to represent a rotation; received {arr!r}")
        far = (norm < 0.9) | (norm > 1.1)
        if np.any(far):
            raise InputError(
                f"{name} must be a unit quaternion (w, x, y, z); received norm {float(norm[far][0]):.4g}, "
                "outside [0.9, 1.1]: is it a rotation vector, Euler angles, or in scalar-last order?"
            )
        arr = arr / norm
    return arr


def multiply(p: FloatArray, q: FloatArray) -> FloatArray:
    """Hamilton product ``p ⊗ q``.

    Parameters
    ----------
    p, q : ndarray, shape (..., 4)
        Quaternions ``(w, x, y, z)``; the leading axes broadcast.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + _cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    # np.cross costs ~30 µs of overhead per call, which dominates the filter loop.
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def conjugate(q: FloatArray) -> FloatArray:
    """Quaternion conjugate ``(w, -x, -y, -z)``; the inverse of a unit quaternion."""
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def normalize(q: FloatArray) -> FloatArray:
    """Scale quaternions ``(..., 4)`` to unit norm."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def align_sign(q: FloatArray, reference: FloatArray) -> FloatArray:
    """Flip ``q`` to ``-q`` where ``q · reference < 0`` (same rotation, continuous sign)."""
    sign = np.where(np.sum(q * reference, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    return q * sign


def matrix_from_quaternion(q: FloatArray) -> FloatArray:
    """Rotation matrix of unit quaternions.

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        Unit quaternions ``(w, x, y, z)``.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Active rotation matrices, ``R @ o`` rotates ``o``.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty((*q.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rotation_from_quaternion(q: FloatArray) -> Rotation:
    """SciPy ``Rotation`` from scalar-first quaternions ``(..., 4)``.

    This and :func:`quaternion_from_rotation` are the only places where the
    package converts between its ``(w, x, y, z)`` and SciPy's ``(x, y, z, w)``.
    """
    return Rotation.from_quat(np.asarray(q, dtype=np.float64), scalar_first=True)


def quaternion_from_rotation(rotation: Rotation) -> FloatArray:
    """Scalar-first unit quaternions ``(..., 4)`` of a SciPy ``Rotation``, with ``w >= 0``."""
    q = np.asarray(rotation.as_quat(canonical=True, scalar_first=True), dtype=np.float64)
    return q


def quaternion_from_euler(seq: str, angles: FloatArray, *, degrees: bool = False) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` of Euler angles in SciPy's convention (``Rotation.from_euler``)."""
    return quaternion_from_rotation(Rotation.from_euler(seq, angles, degrees=degrees))


#: Largest deviation of ``M M^T`` from the identity of a matrix taken as a rotation as it is.
_ORTHONORMAL = 1e-13


def quaternion_from_matrix(matrix: FloatArray) -> FloatArray:
    """Unit quaternions ``(..., 4)``, ``w >= 0``, of rotation matrices ``(..., 3, 3)``.

    A matrix that is not orthonormal to 1e-12 is first replaced by the nearest
    rotation (SciPy's ``from_matrix``).
    """
    m = np.asarray(matrix, dtype=np.float64)
    # SciPy re-orthonormalises only where ``M M^T`` is off the identity by more than
    # 1e-12; checked here more strictly, and its slower checks skipped where all pass
    # (the answer is the same, bit for bit).
    gram = m @ np.swapaxes(m, -1, -2)
    valid = bool(np.all(np.abs(gram - np.eye(3)) <= _ORTHONORMAL)) and bool(np.all(np.linalg.det(m) > 0))
    return quaternion_from_rotation(Rotation.from_matrix(m, assume_valid=valid))


def geodesic_angle(p: FloatArray, q: FloatArray) -> FloatArray:
    """Angle of the rotation taking ``p`` to ``q``, in radians, in ``[0, pi]``.

    Parameters
    ----------
    p, q : ndarray, shape (..., 4)
        Unit quaternions; ``q`` and ``-q`` give the same angle.

    Returns
    -------
    ndarray, shape (...)
        ``arccos((tr(R_p R_q^T) - 1) / 2)``, computed as
        ``4 atan2(‖p - q‖, ‖p + q‖)`` with ``q`` sign-aligned to ``p``, which stays
        accurate near 0 and pi where ``arccos`` loses half the digits.
    """
    diff = np.linalg.norm(p - q, axis=-1)
    total = np.linalg.norm(p + q, axis=-1)
    return 4.0 * np.arctan2(np.minimum(diff, total), np.maximum(diff, total))


@jit
def quaternion_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion (w, x, y, z), compiled; NumPy: :func:`matrix_from_quaternion`."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r
