"""The pose prior: what is known about the pose before any touch.

Three siblings behind one interface, :class:`Prior` (``sample``, ``cost``, ``residual``,
``to_dict``, ``covariance``, ``orientation_known``, ``box``, ``support_plane``,
``bound``): :class:`PosePrior`, a Gaussian about an
initial estimate (from vision, say); :class:`UnknownOrientationPrior`, an unknown
orientation (uniform on SO(3)) with the object's centroid in a box or about a point,
for global localization (:meth:`Prior.unknown_orientation` builds one); and
:class:`RestingPrior`, an object resting on a table in one of its stable poses
(:meth:`Prior.resting_on`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import (
    as_float_array,
    as_noise,
    as_positive,
    check_finite,
    check_spread,
)
from ..errors import InputError
from ..geometry import so3
from ..geometry.linalg import symmetrize
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..geometry.sampling import uniform_rotations
from ..objects.model import ObjectModel
from .resting import region_bounds, resting_poses, support_terms

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "BOX_WALL",
    "RESTING_HEIGHT_SD",
    "RESTING_TILT_SD",
    "UNIFORM_ROTATION_VARIANCE",
    "PosePrior",
    "Prior",
    "RestingPrior",
    "UnknownOrientationPrior",
]

#: Variance (rad^2) of each rotation-vector component of a rotation uniform on SO(3):
#: the angle has density (1 - cos a) / pi on [0, pi], so E[a^2] = pi^2 / 3 + 2, shared
#: by three components.
UNIFORM_ROTATION_VARIANCE = (math.pi**2 / 3.0 + 2.0) / 3.0
#: Beyond the walls of a position box the cost rises as a Gaussian of this s.d. (m):
#: steep against a 5 mm touch noise, yet smooth for Gauss-Newton.
BOX_WALL = 0.002
#: Defaults of :class:`RestingPrior`: the s.d. of the tilt away from a stable pose
#: (radians; a table that is not quite level, an object not quite settled) and of the
#: lowest point's height about the plane (metres; an uneven table, its stated height).
RESTING_TILT_SD = math.radians(2.0)
RESTING_HEIGHT_SD = 0.002


class Prior:
    """What is known about the pose before any touch: the interface every kind of prior shares.

    Three siblings implement it: :class:`PosePrior` (a Gaussian about an initial pose),
    :class:`UnknownOrientationPrior` (no orientation, the centroid in a box or about a
    point) and :class:`RestingPrior` (on a table, in a stable pose). The estimator and
    the planner ask the prior what they need instead of asking which kind it is: its
    cost and whitened residuals, draws, whether the orientation is known, the box the
    centroid is held in (:attr:`box`), the table it rests on (:attr:`support_plane`).

    Attributes
    ----------
    pose : Pose
        The prior's pose: the initial estimate, or (orientation unknown) a placeholder
        at the centre of the box.
    covariance : ndarray, shape (6, 6)
        The covariance of ``e = (log(R R0^T), t - t0)`` (moment-matched where the cost is
        not Gaussian).
    whitening : ndarray, shape (6, 6)
        ``L^-1`` with ``C = L L^T``: whitened residuals are ``L^-1 e``.
    """

    #: Whether the orientation is known up to the Gaussian.
    orientation_known: bool = True
    pose: Pose
    covariance: FloatArray
    whitening: FloatArray

    def _gaussian(self, pose: Pose, covariance: FloatArray) -> None:
        """Set the pose, the covariance and their Cholesky factor and whitening."""
        self.pose = pose
        self.covariance = covariance
        self._chol = np.linalg.cholesky(covariance)
        self.whitening = np.linalg.inv(self._chol)

    @staticmethod
    def unknown_orientation(
        centre: Any, half_extent: Any = None, *, translation_sd: Any = None
    ) -> UnknownOrientationPrior:
        """An :class:`UnknownOrientationPrior`: no knowledge of the orientation, the centroid in a
        box (``half_extent``) or Gaussian about a point (``translation_sd``), metres."""
        return UnknownOrientationPrior(centre, half_extent, translation_sd=translation_sd)

    @staticmethod
    def resting_on(
        plane: SupportPlane,
        centre: Any,
        half_extent: Any,
        *,
        model: ObjectModel | None = None,
        tilt_sd: float = RESTING_TILT_SD,
        height_sd: float = RESTING_HEIGHT_SD,
    ) -> RestingPrior:
        """A :class:`RestingPrior`: the object rests on ``plane`` in one of its stable poses, its
        centroid over the rectangle ``centre ± half_extent`` of the plane (metres)."""
        return RestingPrior(plane, centre, half_extent, tilt_sd=tilt_sd, height_sd=height_sd, model=model)

    @property
    def flat_information_root(self) -> FloatArray:
        """Square roots (6,) of the information the normal equations carry where an
        unknown orientation's cost is flat: one over the moment-matched s.d.s."""
        return np.sqrt(np.diag(self.whitening.T @ self.whitening))

    @property
    def rotation_sd(self) -> FloatArray:
        """Standard deviations of the rotation components, radians, shape (3,)."""
        return np.sqrt(np.diag(self.covariance)[:3])

    @property
    def translation_sd(self) -> FloatArray:
        """Standard deviations of the translation components, metres, shape (3,)."""
        return np.sqrt(np.diag(self.covariance)[3:])

    @property
    def box(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """``(centre, half_extent, wall)`` (3,) each, metres, where the centroid is held in a box
        (an unknown orientation, a table); ``None`` for a Gaussian about a pose."""
        return None

    @property
    def support_plane(self) -> SupportPlane | None:
        """The table the object rests on, or ``None``."""
        return None

    def bound(self, model: ObjectModel) -> Prior:
        """This prior for ``model`` (a resting prior learns its stable poses; the others are themselves)."""
        return self

    def support_terms(
        self, rot: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """The table's cost and Gauss-Newton terms beyond :meth:`residual`'s (``None``: no table)."""
        return None

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Prior:
        """Inverse of :meth:`to_dict`, of either kind (an unknown orientation says so)."""
        try:
            if data.get("orientation") == "resting":
                extra = {k: data[k] for k in ("tilt_sd", "height_sd") if k in data}
                unknown = sorted(
                    set(data) - {"orientation", "plane", "centre", "half_extent", "tilt_sd", "height_sd"}
                )
                if unknown:
                    raise InputError(f"unknown resting prior field(s) {', '.join(unknown)}")
                return RestingPrior(
                    SupportPlane.from_dict(data["plane"]), data["centre"], data["half_extent"], **extra
                )
            if data.get("orientation") == "unknown":
                return UnknownOrientationPrior(
                    data["centre"], data.get("half_extent"), translation_sd=data.get("translation_sd")
                )
            pose = Pose(np.array(data["quaternion"]), np.array(data["translation"]))
            return PosePrior(pose, covariance=data["covariance"])
        except (KeyError, TypeError, AttributeError) as exc:
            raise InputError(
                "a prior needs quaternion, translation and covariance, orientation 'unknown' with "
                "centre and half_extent or translation_sd, or orientation 'resting' with plane, centre "
                f"and half_extent; {exc}"
            ) from None

    def cost(self, rot: FloatArray, trans: FloatArray, centroid: FloatArray) -> FloatArray:
        """Negative log density (nats, up to a constant) of poses ``(H, 3, 3)``, ``(H, 3)``."""
        w, _ = self.residual(rot, trans, centroid)
        return 0.5 * np.einsum("hi,hi->h", w, w)

    def sample(
        self, rng: np.random.Generator, count: int, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Draw ``count`` poses: rotations ``(count, 3, 3)`` and centroid positions ``(count, 3)``."""
        raise NotImplementedError

    def residual(
        self, rot: FloatArray, trans: FloatArray, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Whitened residuals (H, 6) of poses and their Jacobians (H, 6, 6) in ``delta``."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (:meth:`from_dict` reads every kind back)."""
        raise NotImplementedError


class PosePrior(Prior):
    """Belief about the pose before any touch: a Gaussian about an initial estimate.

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
    >>> lost = PosePrior.unknown_orientation([0.4, 0.0, 0.1], 0.05)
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
            check_spread(np.array([t]), "prior translation_sd")
            if r > math.pi:
                raise InputError(
                    f"prior rotation_sd is in radians and at most pi; received {rotation_sd!r} "
                    f"(degrees? use math.radians)"
                )
            cov = np.diag([r * r] * 3 + [t * t] * 3)
        self._gaussian(pose, cov)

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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: the pose and the covariance."""
        return {
            "quaternion": self.pose.quaternion.tolist(),
            "translation": self.pose.translation.tolist(),
            "covariance": self.covariance.tolist(),
        }

    def sample(
        self, rng: np.random.Generator, count: int, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Draw ``count`` poses: rotations ``(count, 3, 3)`` and centroid positions ``(count, 3)``.

        ``centroid`` (3,) is the model's area centroid in the object frame.
        """
        e = rng.standard_normal((count, 6)) @ self._chol.T
        rot = so3.exp(e[:, :3]) @ self.pose.rotation
        return rot, self.pose.translation + e[:, 3:] + rot @ centroid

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


class UnknownOrientationPrior(Prior):
    """No knowledge of the orientation (uniform on SO(3)); the centroid in a box or about a point.

    Parameters
    ----------
    centre : array-like, shape (3,)
        World position (metres) about which the model's area centroid lies.
    half_extent : float or array-like, shape (3,), optional
        The centroid is uniform in ``centre ± half_extent`` per axis (metres).
    translation_sd : float or array-like, shape (3,), optional
        Instead of a box: the centroid is Gaussian about ``centre`` with this s.d. per
        axis (metres).

    Attributes
    ----------
    centre, half_extent, wall : ndarray, shape (3,)
        The centroid's world position is about ``centre``, within ``half_extent``
        per axis, and beyond it the cost rises as a Gaussian of s.d. ``wall``, all
        metres. A Gaussian position is a box of zero half extent whose wall is its s.d.

    Notes
    -----
    The cost is flat in the orientation and inside the box, and rises as a Gaussian
    of s.d. ``BOX_WALL`` (2 mm) beyond its walls. The normal equations carry the
    information of the moment-matched Gaussian (rotation variance ``pi^2/9 + 2/3``
    rad² per component, ``half_extent^2 / 3`` per axis), so that a pose fixed by few
    contacts keeps a covariance no wider than the prior's spread. :attr:`pose` is
    only a placeholder: the identity rotation with the frame origin at ``centre``.
    """

    orientation_known = False

    def __init__(self, centre: Any, half_extent: Any = None, *, translation_sd: Any = None) -> None:
        c = as_float_array(centre, "centre of the prior's position")
        if c.shape != (3,):
            raise InputError(f"the prior's centre must have shape (3,); received shape {c.shape}")
        check_finite(c, "centre of the prior's position")
        if (half_extent is None) == (translation_sd is None):
            raise InputError(
                "give the unknown-orientation prior either half_extent or translation_sd (metres)"
            )
        name = "half_extent" if translation_sd is None else "translation_sd"
        spread = np.broadcast_to(
            as_float_array(half_extent if translation_sd is None else translation_sd, name), (3,)
        ).copy()
        check_finite(spread, name)
        if np.any(spread <= 0):
            raise InputError(f"the prior's {name} must be positive metres; received {spread.tolist()}")
        check_spread(spread, f"the prior's {name}")
        if translation_sd is None:
            half, wall, sd = spread, np.full(3, BOX_WALL), spread / math.sqrt(3.0)
        else:
            half, wall, sd = np.zeros(3), spread, spread
        cov = np.diag(np.concatenate([np.full(3, UNIFORM_ROTATION_VARIANCE), sd**2]))
        self._gaussian(Pose(np.array([1.0, 0.0, 0.0, 0.0]), c), symmetrize(cov))
        self.centre: FloatArray = c
        self.half_extent: FloatArray = half
        self.wall: FloatArray = wall

    @property
    def is_box(self) -> bool:
        """Whether the centroid is uniform in a box (given ``half_extent``), not Gaussian about a point."""
        return bool(np.all(self.half_extent > 0))

    @property
    def box(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        return self.centre, self.half_extent, self.wall

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``orientation: "unknown"`` and the position's terms."""
        spread = {"half_extent": self.half_extent} if self.is_box else {"translation_sd": self.wall}
        return {
            "orientation": "unknown",
            "centre": self.centre.tolist(),
            **{key: value.tolist() for key, value in spread.items()},
        }

    def sample(
        self, rng: np.random.Generator, count: int, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Draw ``count`` poses: an even set of rotations turned at random
        (:func:`~activetouch.geometry.sampling.uniform_rotations`) and centroid positions."""
        if count == 0:
            return np.zeros((0, 3, 3)), np.zeros((0, 3))
        rot = uniform_rotations(rng, count)
        if self.is_box:
            u = self.centre + rng.uniform(-1.0, 1.0, (count, 3)) * self.half_extent
        else:
            u = self.centre + rng.standard_normal((count, 3)) * self.wall
        return rot, u

    def residual(
        self, rot: FloatArray, trans: FloatArray, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Whitened residuals (H, 6) and Jacobians (H, 6, 6), as :meth:`PosePrior.residual`.

        The residual is zero in the rotation and inside the box, where the Jacobian
        carries the moment-matched Gaussian's information instead.
        """
        d = trans + rot @ centroid - self.centre
        excess = np.maximum(np.abs(d) - self.half_extent, 0.0)
        outside = excess > 0
        count = rot.shape[0]
        res = np.zeros((count, 6))
        res[:, 3:] = np.sign(d) * excess / self.wall
        floor = self.flat_information_root
        jac = np.zeros((count, 6, 6))
        jac[:, [0, 1, 2], [0, 1, 2]] = floor[:3]
        jac[:, [3, 4, 5], [3, 4, 5]] = np.where(outside, 1.0 / self.wall, floor[3:])
        return res, jac


class RestingPrior(Prior):
    """The object rests on a support plane: in one of its stable poses, turned freely about the normal.

    The orientation is ``R = exp(τ) F Rz(ψ) R_k``: ``R_k`` the model's ``k``-th stable
    pose (:func:`~activetouch.objects.stable.stable_poses`, drawn with its
    probability), ``ψ`` uniform, ``F`` the plane's frame (its third axis the normal)
    and ``τ`` a small tilt about the plane's own axes, s.d. ``tilt_sd``. The
    centroid lies over a rectangle of the plane, at the height the pose gives.

    Its centroid is held in a box as an :class:`UnknownOrientationPrior`'s is (the
    rectangle, at the stable heights), whose cost, draws' spread and moment-matched
    Gaussian it shares; besides it the cost has two terms (:meth:`support_terms`): the lowest point
    of the posed model lies on the plane, with s.d. ``height_sd`` (an object through
    the table, or floating above it, is all but impossible), and the tilt from the
    nearest stable pose, a mixture over the stable poses of Gaussians of s.d.
    ``tilt_sd``.

    Parameters
    ----------
    plane : SupportPlane
    centre : array-like, shape (3,)
        The middle of the region the centroid lies over, world frame, metres (moved
        onto the plane along its normal).
    half_extent : float or array-like, shape (2,)
        Half sides of the region, metres, along the plane frame's first two axes
        (:meth:`SupportPlane.frame`; for the plane ``z = h`` they are x and y).
    tilt_sd, height_sd : float
        Radians and metres.
    model : ObjectModel, optional
        The object, for its stable poses and its hull. A prior read from JSON has
        none until a session or an estimator binds it (:meth:`bound`).
    """

    def __init__(
        self,
        plane: SupportPlane,
        centre: Any,
        half_extent: Any,
        *,
        tilt_sd: float = RESTING_TILT_SD,
        height_sd: float = RESTING_HEIGHT_SD,
        model: ObjectModel | None = None,
    ) -> None:
        if not isinstance(plane, SupportPlane):
            raise InputError(f"plane must be an activetouch.SupportPlane; received {type(plane).__name__}")
        c = as_float_array(centre, "centre of the resting region")
        if c.shape != (3,):
            raise InputError(f"the resting region's centre must have shape (3,); received shape {c.shape}")
        check_finite(c, "centre of the resting region")
        half = np.broadcast_to(as_float_array(half_extent, "half_extent of the resting region"), (2,)).copy()
        check_finite(half, "half_extent of the resting region")
        if np.any(half <= 0):
            raise InputError(
                f"the resting region's half_extent must be positive metres; received {half.tolist()}"
            )
        self.tilt_sd = as_positive(tilt_sd, "tilt_sd (radians)")
        self.height_sd = as_noise(height_sd, "height_sd")
        if self.tilt_sd > 0.5:
            raise InputError(f"tilt_sd is radians and at most 0.5; received {tilt_sd!r} (degrees?)")
        self.plane = plane
        self.region_centre: FloatArray = c - plane.height(c[None])[0] * plane.normal
        self.region_half: FloatArray = half
        self.frame: FloatArray = plane.frame()
        self.model = model
        heights = np.zeros(1)
        if model is not None:
            from ..objects.stable import stable_poses

            self.stable = stable_poses(model)
            heights = self.stable.heights
            self._hull: FloatArray = (
                np.asarray(model.mesh.convex_hull.vertices, dtype=np.float64) - model.centroid
            )
        lo, hi = region_bounds(self.region_centre, half, self.frame, heights)
        #: The box that holds the centroid: its cost and moment-matched Gaussian are this prior's.
        self.region_box = UnknownOrientationPrior(0.5 * (lo + hi), 0.5 * (hi - lo))
        self._gaussian(self.region_box.pose, self.region_box.covariance)

    orientation_known = False

    @property
    def centre(self) -> FloatArray:
        """The middle of the box that holds the centroid, world frame, metres."""
        return self.region_box.centre

    @property
    def half_extent(self) -> FloatArray:
        """Half sides of the box that holds the centroid (3,), metres."""
        return self.region_box.half_extent

    @property
    def box(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        return self.region_box.box

    @property
    def support_plane(self) -> SupportPlane | None:
        return self.plane

    def residual(
        self, rot: FloatArray, trans: FloatArray, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The box's residuals (:meth:`UnknownOrientationPrior.residual`); the table's terms are
        :meth:`support_terms`."""
        return self.region_box.residual(rot, trans, centroid)

    @property
    def is_bound(self) -> bool:
        """Whether the prior knows its model (its stable poses)."""
        return self.model is not None

    def bound(self, model: ObjectModel) -> RestingPrior:
        """This prior for ``model``: itself if bound to it, else a copy that knows its stable poses."""
        if self.model is model:
            return self
        return RestingPrior(
            self.plane,
            self.region_centre,
            self.region_half,
            tilt_sd=self.tilt_sd,
            height_sd=self.height_sd,
            model=model,
        )

    def _require_model(self) -> None:
        if self.model is None:
            raise InputError("a resting prior needs its model: bind it with prior.bound(model)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``orientation: "resting"``, the plane, the region and the two s.d.s."""
        return {
            "orientation": "resting",
            "plane": self.plane.to_dict(),
            "centre": self.region_centre.tolist(),
            "half_extent": self.region_half.tolist(),
            "tilt_sd": self.tilt_sd,
            "height_sd": self.height_sd,
        }

    def sample(
        self, rng: np.random.Generator, count: int, centroid: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Draw ``count`` resting poses: a stable pose by its probability, a uniform turn, a small tilt,
        and the centroid over the region at that pose's height."""
        self._require_model()
        return resting_poses(
            rng, count, self.stable, self.frame, self.tilt_sd, self.region_centre, self.region_half
        )

    def support_terms(
        self, rot: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """The plane's cost (H,) and its Gauss-Newton terms (:func:`~.support.support_terms`)."""
        self._require_model()
        return support_terms(self.plane, self._hull, self.stable, self.height_sd, self.tilt_sd, rot, u)
