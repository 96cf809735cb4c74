"""The estimate of a TIQF registration: :class:`RegistrationResult` and its JSON."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..geometry.pose import Pose
from ..geometry.quaternion import conjugate, matrix_from_quaternion, multiply

__all__ = ["RegistrationResult"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of a TIQF registration.

    Attributes
    ----------
    quaternion : ndarray, shape (4,)
        Estimated rotation ``(w, x, y, z)``.
    translation : ndarray, shape (3,)
        Estimated translation, metres.
    quaternion_covariance : ndarray, shape (4, 4)
        Covariance of ``quaternion`` after normalisation (the TIQF belief; the
        ``hypotheses`` estimator's 6x6 pose covariance is
        :attr:`PoseBelief.covariance <activetouch.estimation.hypotheses.PoseBelief.covariance>`).
    iterations : int
        Iterations run.
    converged : bool
        Whether the loop stopped before the iteration cap: both step thresholds met,
        or (unknown correspondences) the stall rule of ``objective_tol`` and
        ``stall_patience``, which returns the best state.
    residual : float
        Mean distance (m) of the scene points to their matches at the estimate:
        to the model surface for :func:`register_to_model`, to the transformed
        model points for :func:`register`.
    model_points : ndarray, shape (n, 3)
        The object-frame points matched to the scene points in the last iteration.
    """

    quaternion: FloatArray
    translation: FloatArray
    quaternion_covariance: FloatArray
    iterations: int
    converged: bool
    residual: float
    model_points: FloatArray = field(repr=False)

    @property
    def rotation(self) -> FloatArray:
        """Estimated rotation matrix, shape (3, 3)."""
        return matrix_from_quaternion(self.quaternion)

    @cached_property
    def pose(self) -> Pose:
        """The estimate as a :class:`Pose` (made once: a planner's decision reads it several times)."""
        return Pose(self.quaternion, self.translation)

    @property
    def rotation_covariance(self) -> FloatArray:
        """The quaternion covariance as a covariance of the left rotation vector ``φ``, rad², (3, 3).

        A small rotation ``φ`` applied on the left moves the quaternion by
        ``δq = ½ (0, φ) ⊗ q``, so ``φ = 2 vec(δq ⊗ q*)``, a linear map ``J`` (3x4),
        and the covariance is ``J Σ_q Jᵀ``.
        """
        q_conj = conjugate(self.quaternion)
        jac = np.stack([2.0 * multiply(e, q_conj)[1:] for e in np.eye(4)], axis=1)
        return jac @ self.quaternion_covariance @ jac.T

    @property
    def rotation_sd(self) -> FloatArray:
        """Standard deviations of the rotation vector, radians, shape (3,) (TIQF's own, uncalibrated)."""
        return np.sqrt(np.maximum(np.diag(self.rotation_covariance), 0.0))

    def to_dict(self) -> dict[str, Any]:
        """The estimate as JSON (:meth:`from_dict` gives the same numbers back).

        Keys: ``estimator`` (``"tiqf"``), ``pose``, ``quaternion_covariance`` (4x4),
        ``rotation_sd`` (radians, from :attr:`rotation_covariance`), ``residual``
        (m), ``iterations``, ``converged`` (the loop stopped before its iteration
        cap) and ``model_points`` (object frame, m).
        """
        return {
            "estimator": "tiqf",
            "pose": {**self.pose.to_dict(), "quaternion": self.quaternion.tolist()},
            "quaternion_covariance": self.quaternion_covariance.tolist(),
            "rotation_sd": self.rotation_sd.tolist(),
            "residual": self.residual,
            "iterations": self.iterations,
            "converged": self.converged,
            "model_points": self.model_points.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RegistrationResult:
        """Inverse of :meth:`to_dict` (derived keys are ignored)."""
        try:
            return cls(
                np.asarray(data["pose"]["quaternion"], dtype=np.float64),
                np.asarray(data["pose"]["translation"], dtype=np.float64),
                np.asarray(data["quaternion_covariance"], dtype=np.float64),
                int(data["iterations"]),
                bool(data["converged"]),
                float(data["residual"]),
                np.asarray(data["model_points"], dtype=np.float64).reshape(-1, 3),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"not a tiqf estimate ({type(exc).__name__}: {exc})") from None
