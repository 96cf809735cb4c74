"""The estimate of the ``hypotheses`` bank: :class:`PoseBelief`, its JSON, and its ROS form."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..geometry import so3
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..geometry.quaternion import matrix_from_quaternion
from .fit import Fit
from .modes import Mode

__all__ = ["COVARIANCE_COORDINATES", "PoseBelief", "pose_with_covariance"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PoseBelief:
    """Outcome of the hypothesis estimator.

    Attributes
    ----------
    quaternion : ndarray, shape (4,)
        Best hypothesis, ``(w, x, y, z)``.
    translation : ndarray, shape (3,)
        Best hypothesis, metres (``s = R o + t``).
    covariance : ndarray, shape (6, 6)
        Laplace covariance at the best hypothesis in centroid coordinates
        ``(phi, du)``: a left rotation vector (radians) and the world position of
        the model's area centroid (metres); see the module docstring.
    centroid : ndarray, shape (3,)
        The model's area centroid in the object frame, metres.
    hypothesis_quaternions : ndarray, shape (K, 4)
    hypothesis_translations : ndarray, shape (K, 3)
        The kept hypotheses, best first.
    scores : ndarray, shape (K,)
        Their objective (nats): capped ray cost, prior and missed-ray penalties.
    weights : ndarray, shape (K,)
        ``exp(-score)`` normalised over the kept hypotheses.
    ambiguity : float
        The weight of the modes other than the estimate's, ``1 - modes[0].weight``.
    ambiguous : bool
        The touches leave more than one pose plausible: the other modes weigh more
        than ``1 - confidence_threshold`` (0.1) together. Never true with one mode.
    residual : float
        Mean distance (m) of the contacts to the surface at the estimate.
    iterations : int
        Levenberg-Marquardt iterations of the last update.
    converged : bool
        Whether the refinement's last proposed step at the estimate was below the
        tolerance (about 1e-5 rad, 1e-7 m counting as 1e-5), accepted or not.
    modes : tuple of Mode
        The modes of the belief (:mod:`activetouch.estimation.modes`), the
        estimate's first, each with its pose, Laplace covariance and weight.
    confidence : float
        The probability that the estimate is within the tolerance of the truth
        (by default rotation < 5 deg and frame origin < 5 mm), integrated over the
        mixture of modes; 0 when the touches fail the test of fit.
    fit : Fit
        The test of fit at the estimate (:mod:`activetouch.estimation.fit`); its
        ``reason`` says what is wrong when it fails.
    tolerance_rotation, tolerance_translation : float
        The tolerance of ``confidence``: radians, and metres at the frame origin.
    confident : bool
        ``confidence`` at least the options' ``confidence_threshold`` (0.9): the
        estimate can be trusted; otherwise touch more before trusting it.
    outlier_probabilities : ndarray, shape (n,)
        Each contact's posterior probability, at the estimate, of being a false
        contact (stopped early by something else), in the order the contacts came;
        all 0 with the outlier model off (``outlier_rate=0``). Above 0.5: more
        likely false than not; :meth:`TouchSession.retract
        <activetouch.session.TouchSession.retract>` takes one back.
    symmetry : dict
        The symmetry group the estimate is up to
        (:meth:`SymmetryGroup.to_dict <activetouch.objects.symmetry.SymmetryGroup.to_dict>`:
        its ``label``, ``source``, axis and BOP form); empty for an estimate saved
        before groups.
    free_axes : ndarray, shape (k, 3)
        World directions (k ≤ 1) about which the part turns freely: its axis of
        revolution, along which :attr:`covariance` has no variance.
    """

    quaternion: FloatArray
    translation: FloatArray
    covariance: FloatArray
    centroid: FloatArray
    hypothesis_quaternions: FloatArray = field(repr=False)
    hypothesis_translations: FloatArray = field(repr=False)
    scores: FloatArray = field(repr=False)
    weights: FloatArray = field(repr=False)
    ambiguity: float
    ambiguous: bool
    residual: float
    iterations: int
    converged: bool
    modes: tuple[Mode, ...] = field(repr=False)
    confidence: float
    fit: Fit = field(repr=False)
    tolerance_rotation: float = field(repr=False)
    tolerance_translation: float = field(repr=False)
    confident: bool
    outlier_probabilities: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    symmetry: dict[str, Any] = field(default_factory=dict, repr=False)
    free_axes: FloatArray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)

    @property
    def likely_outliers(self) -> list[int]:
        """The contacts (0-based, in the order they came) more likely false than not."""
        return [int(i) for i in np.flatnonzero(self.outlier_probabilities > 0.5)]

    @cached_property
    def pose(self) -> Pose:
        """The best hypothesis as a :class:`Pose` (made once: a planner's decision reads it several times)."""
        return Pose(self.quaternion, self.translation)

    @property
    def rotation_sd(self) -> FloatArray:
        """Standard deviations of the rotation vector ``φ``, radians, shape (3,)."""
        return np.sqrt(np.diag(self.covariance)[:3])

    def to_dict(self) -> dict[str, Any]:
        """The estimate as JSON: what ``activetouch estimate --json``, the service and session tools print.

        :meth:`from_dict` gives the same numbers back. Keys: ``estimator``
        (``"hypotheses"``), ``pose`` (translation m, quaternion ``w, x, y, z``,
        matrix), ``covariance`` (6x6 on ``(φ, δu)``, see ``covariance_coordinates``),
        ``centroid`` (m, object frame), ``confidence`` with its ``tolerance``
        (radians, metres) and ``confident``, ``ambiguous``, ``ambiguity``, ``modes``
        (each with its weight, pose, covariance and its offset from the estimate),
        ``fit``, ``outliers`` (each contact's ``probabilities`` of being false, and
        the ``likely`` ones, above 0.5), ``residual`` (m), ``refinement`` (the last update's iterations, and
        whether its last step was below the tolerance), ``hypotheses`` (the kept
        bank), ``pose_with_covariance`` (ROS order), ``symmetry`` (the group the
        estimate is up to) and ``free_axes`` (world axes it turns freely about).
        """
        here = self.rotation
        return {
            "estimator": "hypotheses",
            "pose": {**self.pose.to_dict(), "quaternion": self.quaternion.tolist()},
            "covariance": self.covariance.tolist(),
            "covariance_coordinates": COVARIANCE_COORDINATES,
            "centroid": self.centroid.tolist(),
            "confidence": self.confidence,
            "tolerance": {"rotation": self.tolerance_rotation, "translation": self.tolerance_translation},
            "confident": self.confident,
            "ambiguous": self.ambiguous,
            "ambiguity": self.ambiguity,
            "modes": [
                {
                    **mode.to_dict(),
                    "rotation_from_estimate": float(so3.angle(mode.pose.rotation @ here.T)),
                    "translation_from_estimate": float(np.linalg.norm(mode.translation - self.translation)),
                }
                for mode in self.modes
            ],
            "fit": self.fit.to_dict(),
            "outliers": {
                "probabilities": self.outlier_probabilities.tolist(),
                "likely": self.likely_outliers,
            },
            "residual": self.residual,
            "refinement": {"iterations": self.iterations, "last_step_below_tolerance": self.converged},
            "hypotheses": {
                "quaternions": self.hypothesis_quaternions.tolist(),
                "translations": self.hypothesis_translations.tolist(),
                "scores": self.scores.tolist(),
                "weights": self.weights.tolist(),
            },
            "pose_with_covariance": pose_with_covariance(self),
            "symmetry": self.symmetry,
            "free_axes": self.free_axes.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PoseBelief:
        """Inverse of :meth:`to_dict` (derived keys are ignored)."""
        try:
            bank = data["hypotheses"]
            return cls(
                quaternion=np.asarray(data["pose"]["quaternion"], dtype=np.float64),
                translation=np.asarray(data["pose"]["translation"], dtype=np.float64),
                covariance=np.asarray(data["covariance"], dtype=np.float64),
                centroid=np.asarray(data["centroid"], dtype=np.float64),
                hypothesis_quaternions=np.asarray(bank["quaternions"], dtype=np.float64),
                hypothesis_translations=np.asarray(bank["translations"], dtype=np.float64),
                scores=np.asarray(bank["scores"], dtype=np.float64),
                weights=np.asarray(bank["weights"], dtype=np.float64),
                ambiguity=float(data["ambiguity"]),
                ambiguous=bool(data["ambiguous"]),
                residual=float(data["residual"]),
                iterations=int(data["refinement"]["iterations"]),
                converged=bool(data["refinement"]["last_step_below_tolerance"]),
                modes=tuple(Mode.from_dict(m) for m in data["modes"]),
                confidence=float(data["confidence"]),
                fit=Fit.from_dict(data["fit"]),
                tolerance_rotation=float(data["tolerance"]["rotation"]),
                tolerance_translation=float(data["tolerance"]["translation"]),
                confident=bool(data["confident"]),
                # An estimate written before the outlier model has none.
                outlier_probabilities=np.asarray(
                    data.get("outliers", {}).get("probabilities", []), dtype=np.float64
                ),
                # An estimate written before symmetry groups has neither.
                symmetry=dict(data.get("symmetry", {})),
                free_axes=np.asarray(data.get("free_axes", []), dtype=np.float64).reshape(-1, 3),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"not a hypotheses estimate ({type(exc).__name__}: {exc})") from None

    @property
    def rotation(self) -> FloatArray:
        """Rotation matrix of the best hypothesis, shape (3, 3)."""
        return matrix_from_quaternion(self.quaternion)

    @property
    def hypotheses(self) -> int:
        """Number of kept hypotheses."""
        return int(self.scores.shape[0])

    def nees(self, truth: Pose) -> float:
        """Normalised estimation error squared of ``truth`` under :attr:`covariance` (6-D)."""
        phi = so3.log(truth.rotation @ self.rotation.T)
        du = (truth.translation + truth.rotation @ self.centroid) - (
            self.translation + self.rotation @ self.centroid
        )
        e = np.concatenate([phi, du])
        if len(self.free_axes):
            # No variance about a free axis: the error is measured on the other directions
            # (``truth`` is the equivalent nearest the estimate, so its spin error is about 0).
            return float(e @ np.linalg.pinv(self.covariance, hermitian=True, rcond=1e-10) @ e)
        return float(e @ np.linalg.solve(self.covariance, e))


#: What the 6x6 ``covariance`` of an estimate is a covariance of.
COVARIANCE_COORDINATES = (
    "6x6: left rotation vector (rad), then world position of the model's area centroid (m)"
)


def pose_with_covariance(belief: PoseBelief) -> dict[str, Any]:
    """The estimate as ROS ``geometry_msgs/PoseWithCovariance``: pose and a row-major 6x6.

    ROS orders the covariance as the position of the frame origin (x, y, z), then
    rotations about the fixed x, y and z axes. The estimator's covariance is on
    ``δ = (φ, δu)``: a left (world-frame) rotation vector and the world position of
    the area centroid ``u = t + R c``. The frame origin moves by
    ``δt = δu + [R c]× φ`` and the fixed-axis rotation by ``φ`` (to first order), so
    the covariance is ``J Σ Jᵀ`` with ``J = [[[R c]×, I], [I, 0]]``.
    """
    rc = matrix_from_quaternion(belief.quaternion) @ belief.centroid
    jac = np.zeros((6, 6))
    jac[:3, :3] = so3.skew(rc)
    jac[:3, 3:] = np.eye(3)
    jac[3:, :3] = np.eye(3)
    cov = jac @ belief.covariance @ jac.T
    w, x, y, z = belief.quaternion.tolist()
    return {
        "pose": {
            "position": dict(zip("xyz", belief.translation.tolist(), strict=True)),
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        },
        "covariance": symmetrize(cov).ravel().tolist(),
    }
