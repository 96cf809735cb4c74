"""The pose prior: a Gaussian belief about the pose before any touch."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import (
    as_float_array,
    as_positive,
    check_finite,
)
from ..errors import InputError
from ..geometry import so3
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["PosePrior"]


class PosePrior:
    """Gaussian belief about the pose before any touch.

    The cost of a pose ``(R, t)`` is ``1/2 e^T C^-1 e`` with
    ``e = (log(R R0^T), t - t0)``: a world-frame rotation vector (radians) and the
    translation offset (metres) from the initial pose ``(R0, t0)``.

    Parameters
    ----------
    pose : Pose
        The initial estimate (from vision, say).
    rotation_sd : float, optional
        Standard deviation of each rotation-vector component, radians.
    translation_sd : float, optional
        Standard deviation of each translation component, metres.
    covariance : array-like, shape (6, 6), optional
        The full covariance ``C`` of ``e`` instead of the two standard deviations
        (rotation first, radians and metres).

    Examples
    --------
    >>> import numpy as np
    >>> prior = PosePrior(Pose.identity(), np.radians(10), 0.02)
    >>> paper = PosePrior.uniform(Pose.identity(), np.radians(30), 0.05)
    """

    def __init__(
        self,
        pose: Pose,
        rotation_sd: float | None = None,
        translation_sd: float | None = None,
        *,
        covariance: Any = None,
    ) -> None:
        if not isinstance(pose, Pose):
            raise InputError(f"the prior's pose must be an activetouch.Pose; received {type(pose).__name__}")
        if covariance is not None:
            if rotation_sd is not None or translation_sd is not None:
                raise InputError("give the prior either rotation_sd and translation_sd, or covariance")
            cov = as_float_array(covariance, "prior covariance")
            if cov.shape != (6, 6):
                raise InputError(f"the prior covariance must have shape (6, 6); received shape {cov.shape}")
            check_finite(cov, "prior covariance")
            if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15):
                raise InputError("the prior covariance must be symmetric")
            cov = symmetrize(cov)
            if np.linalg.eigvalsh(cov).min() <= 0:
                raise InputError("the prior covariance must be positive definite")
        else:
            if rotation_sd is None or translation_sd is None:
                raise InputError("the prior needs rotation_sd (radians) and translation_sd (metres)")
            r = as_positive(rotation_sd, "prior rotation_sd (radians)")
            t = as_positive(translation_sd, "prior translation_sd (metres)")
            if r > math.pi:
                raise InputError(
                    f"prior rotation_sd is in radians and at most pi; received {rotation_sd!r} "
                    f"(degrees? use math.radians)"
                )
            cov = np.diag([r * r] * 3 + [t * t] * 3)
        self.pose = pose
        self.covariance: FloatArray = cov
        self._chol = np.linalg.cholesky(cov)
        self.whitening: FloatArray = np.linalg.inv(self._chol)
        """``L^-1`` (6, 6), with ``C = L L^T``: whitened residuals are ``L^-1 e``."""

    @classmethod
    def uniform(cls, pose: Pose, rotation_bound: float, translation_bound: float) -> PosePrior:
        """The moment-matched Gaussian of the paper's uniform initial error.

        The paper draws XYZ Euler angles uniformly in ``±rotation_bound`` (radians)
        and each translation component in ``±translation_bound`` (metres); a
        uniform variable on ``±b`` has standard deviation ``b / sqrt(3)``.
        """
        rb = as_positive(rotation_bound, "rotation_bound (radians)")
        tb = as_positive(translation_bound, "translation_bound (metres)")
        return cls(pose, rb / math.sqrt(3.0), tb / math.sqrt(3.0))

    @property
    def rotation_sd(self) -> FloatArray:
        """Standard deviations of the rotation components, radians, shape (3,)."""
        return np.sqrt(np.diag(self.covariance)[:3])

    @property
    def translation_sd(self) -> FloatArray:
        """Standard deviations of the translation components, metres, shape (3,)."""
        return np.sqrt(np.diag(self.covariance)[3:])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the pose and the covariance)."""
        return {
            "quaternion": self.pose.quaternion.tolist(),
            "translation": self.pose.translation.tolist(),
            "covariance": self.covariance.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PosePrior:
        """Inverse of :meth:`to_dict`."""
        try:
            pose = Pose(np.array(data["quaternion"]), np.array(data["translation"]))
            return cls(pose, covariance=data["covariance"])
        except (KeyError, TypeError) as exc:
            raise InputError(f"a prior needs quaternion, translation and covariance; {exc}") from None

    def sample(self, rng: np.random.Generator, count: int) -> tuple[FloatArray, FloatArray]:
        """Draw ``count`` poses: rotations ``(count, 3, 3)`` and translations ``(count, 3)``."""
        e = rng.standard_normal((count, 6)) @ self._chol.T
        rot = so3.exp(e[:, :3]) @ self.pose.rotation
        return rot, self.pose.translation + e[:, 3:]

    def cost(self, rot: FloatArray, trans: FloatArray) -> FloatArray:
        """Negative log density (nats, up to a constant) of poses ``(H, 3, 3)``, ``(H, 3)``."""
        e = np.concatenate([so3.log(rot @ self.pose.rotation.T), trans - self.pose.translation], axis=-1)
        w = e @ self.whitening.T
        return 0.5 * np.einsum("hi,hi->h", w, w)

    def residual(
        self, rot: FloatArray, trans: FloatArray, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Whitened residuals ``L^-1 e`` (H, 6) of poses and their Jacobians (H, 6, 6) in ``delta``.

        Parameters
        ----------
        rot : ndarray, shape (H, 3, 3)
        trans : ndarray, shape (H, 3)
            The poses, metres.
        centroid : ndarray, shape (3,)
            The model's area centroid (object frame): ``delta = (phi, du)`` moves the
            rotation on the left and the world position ``u = t + R c`` of the centroid.

        Notes
        -----
        ``J^T J`` of the result is the prior's information in centroid coordinates.
        """
        p = self.pose
        e_rot = so3.log(rot @ p.rotation.T)
        e = np.concatenate([e_rot, trans - p.translation], axis=1)
        count = rot.shape[0]
        jac = np.zeros((count, 6, 6))
        jac[:, :3, :3] = so3.left_jacobian_inverse(e_rot)
        # t = u - R c: the left perturbation moves R c by phi x R c, so dt/dphi = [R c]_x.
        jac[:, 3:, :3] = so3.skew(rot @ centroid)
        jac[:, 3:, 3:] = np.eye(3)
        whiten = self.whitening
        return e @ whiten.T, whiten @ jac
