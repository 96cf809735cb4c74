"""Rigid poses: ``s = R o + t`` maps object-frame points to world points."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, as_vector, check_finite
from ..errors import InputError
from . import so3
from .quaternion import (
    check_quaternion,
    matrix_from_quaternion,
    quaternion_from_euler,
    quaternion_from_matrix,
)

__all__ = ["Pose"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pose:
    """A rigid transform from the object frame to the world frame.

    Attributes
    ----------
    quaternion : ndarray, shape (4,)
        Unit quaternion ``(w, x, y, z)`` of the rotation.
    translation : ndarray, shape (3,)
        Translation in metres.
    """

    quaternion: FloatArray
    translation: FloatArray

    def __post_init__(self) -> None:
        q = check_quaternion(self.quaternion, "Pose.quaternion")
        if q.shape != (4,):
            raise InputError(f"Pose.quaternion must have shape (4,); received {q.shape}")
        # The pose's own normalised copy, read-only: the rotation below is computed from it once.
        q.flags.writeable = False
        object.__setattr__(self, "quaternion", q)
        object.__setattr__(self, "translation", as_vector(self.translation, "Pose.translation", 3))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``translation`` (m), ``quaternion`` (w, x, y, z) and the 4x4 ``matrix``."""
        return {
            "translation": self.translation.tolist(),
            "quaternion": self.quaternion.tolist(),
            "matrix": self.matrix.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "pose") -> Pose:
        """Inverse of :meth:`to_dict`: ``{translation, quaternion}`` (the quaternion wins over a
        matrix beside it, as it round-trips exactly) or ``{matrix}``; metres."""
        try:
            if isinstance(data, dict) and "quaternion" in data:
                return cls(
                    np.asarray(data["quaternion"], dtype=float),
                    np.asarray(data.get("translation", [0.0, 0.0, 0.0]), dtype=float),
                )
            if isinstance(data, dict) and "matrix" in data:
                return cls.from_matrix(data["matrix"])
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        except (TypeError, ValueError):
            raise InputError(f"{where}: pose values must be numbers") from None
        raise InputError(
            f'{where}: expected {{"translation": [x, y, z], "quaternion": [w, x, y, z]}} '
            'or {"matrix": 4x4 list}'
        )

    @classmethod
    def identity(cls) -> Pose:
        """The identity pose."""
        return cls(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))

    @classmethod
    def from_matrix(cls, matrix: Any) -> Pose:
        """Pose from a 4x4 homogeneous matrix whose upper-left block is a rotation."""
        m = as_float_array(matrix, "matrix")
        if m.shape != (4, 4):
            raise InputError(f"a pose matrix must have shape (4, 4); received shape {m.shape}")
        check_finite(m, "matrix")
        rot = m[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise InputError(
                "the upper-left 3x3 block of a pose matrix must be a rotation "
                f"(orthonormal, det +1); received det {np.linalg.det(rot):.6g}"
            )
        if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
            raise InputError(f"the last row of a pose matrix must be [0, 0, 0, 1]; received {m[3]}")
        return cls(quaternion_from_matrix(rot), m[:3, 3].copy())

    @classmethod
    def from_rotvec(cls, rotvec: Any, translation: Any = (0.0, 0.0, 0.0)) -> Pose:
        """Pose from a rotation vector (axis times angle, radians, shape (3,)) and a translation (m)."""
        vector = as_vector(rotvec, "rotvec", 3)
        if float(np.linalg.norm(vector)) > 4 * np.pi:
            raise InputError(
                f"rotvec is axis times angle in radians; received a norm of {np.linalg.norm(vector):.4g} "
                "(degrees? use numpy.radians)"
            )
        return cls(quaternion_from_matrix(so3.exp(vector)), as_vector(translation, "translation", 3))

    @classmethod
    def from_euler(
        cls, seq: str, angles: Any, translation: Any = (0.0, 0.0, 0.0), *, degrees: bool = False
    ) -> Pose:
        """Pose from Euler angles, SciPy's convention (``"xyz"``: extrinsic, ``"XYZ"``: intrinsic).

        Parameters
        ----------
        seq : str
            Three axes, e.g. ``"xyz"``; lower case for extrinsic (fixed-axis) rotations,
            upper case for intrinsic ones.
        angles : array-like, shape (3,)
            Radians, or degrees with ``degrees=True``.
        translation : array-like, shape (3,)
            Metres.
        """
        if not (
            isinstance(seq, str) and len(seq) == 3 and (set(seq) <= set("xyz") or set(seq) <= set("XYZ"))
        ):
            raise InputError(f"seq must be three axes, all of 'xyz' or all of 'XYZ'; received {seq!r}")
        values = as_vector(angles, "angles", 3)
        return cls(
            quaternion_from_euler(seq, values, degrees=degrees), as_vector(translation, "translation", 3)
        )

    @functools.cached_property
    def rotation(self) -> FloatArray:
        """Rotation matrix, shape (3, 3), read-only (computed on first use)."""
        rot = matrix_from_quaternion(self.quaternion)
        rot.flags.writeable = False
        return rot

    @property
    def matrix(self) -> FloatArray:
        """Homogeneous matrix, shape (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def apply(self, points: FloatArray) -> FloatArray:
        """Map object-frame points ``(..., 3)`` to the world frame."""
        return points @ self.rotation.T + self.translation

    def inverse_apply(self, points: FloatArray) -> FloatArray:
        """Map world points ``(..., 3)`` to the object frame, ``R^T (s - t)``."""
        return (points - self.translation) @ self.rotation
