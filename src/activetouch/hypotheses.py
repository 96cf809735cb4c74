"""The ``hypotheses`` estimator: a bank of poses scored by the sensor's own likelihood.

A single local registration from the initial pose (TIQF, ICP) falls into a wrong
basin from a 30 degree error more often than not. This estimator instead keeps a
bank of pose hypotheses (the initial pose and draws from an explicit prior), refines
each against the touches with a batched Levenberg-Marquardt on the *ray*
likelihood, and keeps the best-scoring ones from touch to touch. The method, its
coordinates and the measurements behind every default are in
``docs/estimators.md``.

Coordinates
    A hypothesis is ``(R, u)``: the rotation and the world position ``u`` of the
    model's area centroid ``c`` (object frame), so the pose translation is
    ``t = u - R c``. A perturbation ``delta = (phi, du)`` (radians, metres) acts as
    ``R <- exp([phi]_x) R``, ``u <- u + du``. Covariances of a
    :class:`PoseBelief` are in these coordinates.
Likelihood of a touch
    The executed ray (origin ``o``, unit direction ``d``) and the contact ``s``
    give the observed distance along the ray, ``lambda_obs = d . (s - o)``; a
    hypothesis predicts ``lambda``, the first hit of that ray on the mesh posed at
    the hypothesis. With a sensor that returns the first hit plus isotropic
    Gaussian noise of s.d. ``sigma``, ``lambda_obs - lambda ~ N(0, sigma^2)``
    exactly. Where the predicted hit is grazing (``|cos| < min_cos``) or absent,
    the point-to-plane distance to the surface is used instead, plus
    ``miss_penalty`` nats where the ray misses the hypothesis. Each contact's cost
    is capped at ``cost_cap`` nats so that one outlier cannot dominate.
Missed rays
    A ray that was executed and touched nothing costs ``miss_penalty`` nats at
    every hypothesis where that ray would hit the mesh.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import _accel, _so3, raycast
from ._validation import (
    as_float_array,
    as_positive,
    as_positive_int,
    build_options,
    check_finite,
    check_magnitude,
)
from .errors import InputError, NumericalError
from .model import ObjectModel
from .pose import Pose
from .quaternion import matrix_from_quaternion, quaternion_from_matrix

if TYPE_CHECKING:
    from .tiqf import RegistrationResult

__all__ = [
    "ESTIMATORS",
    "HypothesesOptions",
    "HypothesisFilter",
    "PoseBelief",
    "PosePrior",
    "RayFallbackWarning",
    "Touches",
    "as_registration",
    "estimate_pose",
    "make_touches",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Estimator names: the paper's TIQF, and this module's bank of hypotheses.
ESTIMATORS = ("tiqf", "hypotheses")


class RayFallbackWarning(UserWarning):
    """Some contacts came without their executed ray; they are scored point-to-plane."""


# --- the prior -------------------------------------------------------------------------------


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
            cov = 0.5 * (cov + cov.T)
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
        self._whiten = np.linalg.inv(self._chol)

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
        rot = _so3.exp(e[:, :3]) @ self.pose.rotation
        return rot, self.pose.translation + e[:, 3:]

    def cost(self, rot: FloatArray, trans: FloatArray) -> FloatArray:
        """Negative log density (nats, up to a constant) of poses ``(H, 3, 3)``, ``(H, 3)``."""
        e = np.concatenate([_so3.log(rot @ self.pose.rotation.T), trans - self.pose.translation], axis=-1)
        w = e @ self._whiten.T
        return 0.5 * np.einsum("hi,hi->h", w, w)


# --- options, data and result ---------------------------------------------------------------


@dataclass(frozen=True)
class HypothesesOptions:
    """Tunable parts of the hypothesis estimator (defaults measured on the bunny).

    Attributes
    ----------
    initial_hypotheses : int
        Size of the first bank: the initial pose plus draws from the prior.
    keep : int
        Best distinct hypotheses carried from one touch to the next.
    fresh : int
        New draws from the prior added at every later update.
    prefit_iterations : int
        Point-to-plane Gauss-Newton steps for new draws (a smooth cost with a wide
        basin) before the ray likelihood.
    iterations : int
        Levenberg-Marquardt steps on the ray likelihood per update.
    min_cos : float
        ``|cos|`` of the angle between ray and surface normal below which a
        predicted hit counts as grazing and the point-to-plane residual is used.
    miss_penalty : float
        Nats paid where a touch's ray misses a hypothesis, and where a missed ray
        would hit it.
    cost_cap : float
        Largest cost of one contact, nats.
    max_rotation_step, max_translation_step : float
        Step caps of one iteration (radians, metres): the ray cost jumps at
        silhouettes, where a linearisation is no guide far away.
    ambiguity_rotation, ambiguity_translation : float
        A hypothesis this far from the best (radians; metres, centroid) counts
        as a different answer in :attr:`PoseBelief.ambiguity`.
    ambiguity_threshold : float
        :attr:`PoseBelief.ambiguous` when the mass away from the best exceeds this.
    duplicate_rotation, duplicate_translation : float
        Hypotheses closer than this to a better one are dropped when the bank is
        cut to ``keep`` (radians, metres), so that the bank stays diverse.
    """

    initial_hypotheses: int = 64
    keep: int = 16
    fresh: int = 16
    prefit_iterations: int = 5
    iterations: int = 10
    min_cos: float = 0.3
    miss_penalty: float = 12.5
    cost_cap: float = 50.0
    max_rotation_step: float = 0.1
    max_translation_step: float = 0.01
    ambiguity_rotation: float = math.radians(5.0)
    ambiguity_translation: float = 0.005
    ambiguity_threshold: float = 0.1
    duplicate_rotation: float = math.radians(0.5)
    duplicate_translation: float = 0.0005

    def __post_init__(self) -> None:
        for name in ("initial_hypotheses", "keep"):
            as_positive_int(getattr(self, name), name)
        for name in ("fresh", "prefit_iterations", "iterations"):
            as_positive_int(getattr(self, name), name, minimum=0)
        for name in (
            "miss_penalty",
            "cost_cap",
            "max_rotation_step",
            "max_translation_step",
            "ambiguity_rotation",
            "ambiguity_translation",
            "ambiguity_threshold",
            "duplicate_rotation",
            "duplicate_translation",
        ):
            as_positive(getattr(self, name), name)
        if not 0.0 <= self.min_cos < 1.0:
            raise InputError(f"min_cos must be in [0, 1); received {self.min_cos!r}")

    @classmethod
    def build(cls, options: HypothesesOptions | None = None, **overrides: Any) -> HypothesesOptions:
        """Options from an optional base and keyword overrides, with a clear error."""
        return build_options(cls, options, overrides, "hypotheses")


@dataclass(frozen=True)
class Touches:
    """Validated evidence: contacts with their rays, and missed rays (world frame, metres).

    Attributes
    ----------
    contacts : ndarray, shape (n, 3)
    origins, directions : ndarray, shape (n, 3)
        The executed ray of each contact (unit directions); NaN rows where unknown.
    sigma : ndarray, shape (n,)
        Contact noise standard deviations, metres.
    miss_origins, miss_directions : ndarray, shape (m, 3)
        Rays that touched nothing.
    """

    contacts: FloatArray
    origins: FloatArray
    directions: FloatArray
    sigma: FloatArray
    miss_origins: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    miss_directions: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def has_ray(self) -> BoolArray:
        """Which contacts came with their ray, shape (n,)."""
        return np.all(np.isfinite(self.directions), axis=1)

    def __len__(self) -> int:
        return int(self.contacts.shape[0])


def check_ray(origin: Any, direction: Any, name: str = "ray") -> tuple[FloatArray, FloatArray]:
    """Validate one ray: finite origin (3,), finite unit direction (3,)."""
    o = as_float_array(origin, f"{name} origin")
    d = as_float_array(direction, f"{name} direction")
    if o.shape != (3,) or d.shape != (3,):
        raise InputError(
            f"{name} origin and direction must have shape (3,); received {o.shape} and {d.shape}"
        )
    check_finite(o, f"{name} origin")
    check_finite(d, f"{name} direction")
    check_magnitude(o, f"{name} origin")
    norm = float(np.linalg.norm(d))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(f"{name} direction must be a unit vector; received norm {norm:.6g} (normalise it)")
    return o, d / norm


def check_contact_on_ray(
    contact: FloatArray, origin: FloatArray, direction: FloatArray, sigma: float
) -> None:
    """Refuse a contact that does not lie on its ray (within six noise s.d. and 1 mm)."""
    rel = contact - origin
    along = float(rel @ direction)
    off = float(np.linalg.norm(rel - along * direction))
    slack = max(6.0 * sigma, 1e-3)
    if off > slack:
        raise InputError(
            f"the contact {np.round(contact, 6).tolist()} lies {off:.4g} m from its ray, "
            f"more than {slack:.3g} m (six noise s.d.): is the ray the one executed, "
            "in the same frame and units?"
        )
    if along < -slack:
        raise InputError(
            f"the contact lies {-along:.4g} m behind its ray's origin; rays point towards contacts"
        )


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
        Weight on hypotheses farther than the ambiguity limits from the best.
    ambiguous : bool
        ``ambiguity`` above the options' threshold: the touches so far do not
        single out one pose; touch more before trusting the estimate.
    residual : float
        Mean distance (m) of the contacts to the surface at the estimate.
    iterations : int
        Levenberg-Marquardt iterations of the last update.
    converged : bool
        Whether the best hypothesis's last step was rejected or below about 1e-5 rad
        (1e-7 m counts as 1e-5).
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

    @property
    def pose(self) -> Pose:
        """The best hypothesis as a :class:`Pose`."""
        return Pose(self.quaternion, self.translation)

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
        phi = _so3.log(truth.rotation @ self.rotation.T)
        du = (truth.translation + truth.rotation @ self.centroid) - (
            self.translation + self.rotation @ self.centroid
        )
        e = np.concatenate([phi, du])
        return float(e @ np.linalg.solve(self.covariance, e))


# --- the likelihood, batched over hypotheses -------------------------------------------------


@dataclass
class _Linearisation:
    """Objective and whitened residuals/Jacobians of a batch of hypotheses."""

    cost: FloatArray  # (H,) total objective, nats
    residual: FloatArray  # (H, n + 6) whitened residuals (0 where capped)
    jacobian: FloatArray  # (H, n + 6, 6)
    matches: NDArray[np.int64]  # (H, n) nearest sample point per contact (search order)


class _Likelihood:
    """The estimator's objective for one set of touches, evaluated for many hypotheses at once."""

    def __init__(
        self, model: ObjectModel, prior: PosePrior, data: Touches, options: HypothesesOptions
    ) -> None:
        self.model = model
        self.prior = prior
        self.data = data
        self.opts = options
        self.centroid = model.centroid
        self.has_ray = data.has_ray
        rays = self.has_ray
        self.ray_index = np.flatnonzero(rays)
        self.lam_obs = np.einsum("ij,ij->i", data.contacts[rays] - data.origins[rays], data.directions[rays])
        self.ray_origins = np.concatenate([data.origins[rays], data.miss_origins])
        self.ray_directions = np.concatenate([data.directions[rays], data.miss_directions])
        self.inv_sigma = 1.0 / data.sigma
        self.ray_of = np.full(len(data), -1, dtype=np.int64)
        self.ray_of[self.ray_index] = np.arange(len(self.ray_index))
        if _accel.HAVE_NUMBA:
            self.tree = model.point_tree

    def _surface(
        self, local: FloatArray, guess: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """Closest sample point's tangent plane of object-frame points ``(k, 3)``.

        Returns signed offsets ``(k,)``, object-frame normals ``(k, 3)`` and the
        sample indices (search order). ``guess`` (the matches of a nearby
        hypothesis, or -1) seeds the exact search: it prunes most of the tree at once.
        """
        if _accel.HAVE_NUMBA:
            t = self.tree
            index, _ = _accel.nearest(local, t.lo, t.hi, t.left, t.right, t.start, t.stop, t.points, guess)
            points, normals = t.points[index], t.normals[index]
        else:
            _, index = self.model.tree.query(local)
            points, normals = self.model.surface_points[index], self.model.surface_normals[index]
        offset = np.einsum("ij,ij->i", local - points, normals)
        return offset, normals, np.asarray(index, dtype=np.int64)

    def evaluate(
        self, rot: FloatArray, u: FloatArray, use_rays: bool, guess: NDArray[np.int64] | None = None
    ) -> _Linearisation:
        """Objective and linearisation at hypotheses ``rot`` (H, 3, 3), ``u`` (H, 3).

        ``use_rays=False`` is the pre-fit: point-to-plane residuals for every
        contact, no ray penalties. With rays, the closest-point search runs only
        for the contacts whose ray gives no usable hit at a hypothesis.
        """
        opts, data = self.opts, self.data
        count, n = u.shape[0], len(data)
        trans = u - rot @ self.centroid
        residual = np.zeros((count, n))
        jac = np.zeros((count, n, 6))
        cost = np.zeros((count, n))
        extra = np.zeros(count)
        need = np.ones((count, n), dtype=bool)
        if use_rays and len(self.ray_origins):
            extra, ray_res, ray_jac, usable, missed = self._rays(rot, trans, u)
            k = self.ray_index
            residual[:, k] = np.where(usable, ray_res, 0.0)
            jac[:, k] = np.where(usable[..., None], ray_jac, 0.0)
            cost[:, k] = np.where(usable, 0.5 * (ray_res * self.inv_sigma[k]) ** 2, 0.0)
            cost[:, k] += np.where(missed, opts.miss_penalty, 0.0)
            need[:, k] = ~usable
        matches = np.full((count, n), -1, dtype=np.int64) if guess is None else guess.copy()
        surface = np.full((count, n), np.nan)
        h, c = np.nonzero(need)
        if len(h):
            local = np.einsum("ki,kij->kj", data.contacts[c] - trans[h], rot[h])  # R^T (s - t)
            offset, normal_local, index = self._surface(local, matches[h, c])
            matches[h, c] = index
            surface[h, c] = np.abs(offset)
            normal = np.einsum("kij,kj->ki", rot[h], normal_local)
            closest = data.contacts[c] - offset[:, None] * normal
            # r = n.(s - q); moving the surface by delta changes it by -[(q - u) x n; n].delta
            residual[h, c] = offset
            jac[h, c, :3] = -np.cross(closest - u[h], normal)
            jac[h, c, 3:] = -normal
            cost[h, c] += 0.5 * (offset * self.inv_sigma[c]) ** 2
        capped = cost > opts.cost_cap
        cost = np.minimum(cost, opts.cost_cap)
        w = np.where(capped, 0.0, self.inv_sigma)
        residual = residual * w
        jac = jac * w[..., None]
        prior_res, prior_jac = self._prior(rot, trans)
        total = cost.sum(axis=1) + extra + 0.5 * np.einsum("hi,hi->h", prior_res, prior_res)
        return _Linearisation(
            total,
            np.concatenate([residual, prior_res], axis=1),
            np.concatenate([jac, prior_jac], axis=1),
            matches,
        )

    def system(
        self, rot: FloatArray, u: FloatArray, use_rays: bool, guess: NDArray[np.int64] | None = None
    ) -> _System:
        """Objective and normal equations at hypotheses ``rot`` (H, 3, 3), ``u`` (H, 3).

        Compiled where numba is installed (one ray cast for all hypotheses and rays,
        then one kernel); otherwise :meth:`evaluate` in NumPy, its reference.
        """
        if not _accel.HAVE_NUMBA:
            return _normal_equations(self.evaluate(rot, u, use_rays, guess))
        count, n = u.shape[0], len(self.data)
        trans = u - rot @ self.centroid
        k_all = len(self.ray_origins)
        if use_rays and k_all:
            intersector, triangles, face_normals = self.model._ray_data()
            origins = np.matmul(self.ray_origins[None] - trans[:, None], rot).reshape(-1, 3)
            directions = np.matmul(self.ray_directions[None], rot).reshape(-1, 3)
            tri = np.asarray(intersector.intersects_first(origins, directions), dtype=np.int64)
            tri = tri.reshape(count, k_all)
        else:
            _, triangles, face_normals = self.model._ray_data()
            tri = np.full((count, max(k_all, 1)), -1, dtype=np.int64)
        matches = np.full((count, n), -1, dtype=np.int64) if guess is None else guess.copy()
        t = self.tree
        p = self.prior.pose
        cost, a, b = _accel.bank_objective(
            rot,
            u,
            self.data.contacts,
            self.inv_sigma,
            self.ray_of,
            self.lam_obs,
            self.ray_origins,
            self.ray_directions,
            len(self.ray_index),
            tri,
            face_normals,
            self._face_v0(triangles),
            bool(use_rays and k_all),
            self.opts.min_cos,
            self.opts.miss_penalty,
            self.opts.cost_cap,
            t.lo,
            t.hi,
            t.left,
            t.right,
            t.start,
            t.stop,
            t.points,
            t.normals,
            matches,
            self.centroid,
            p.rotation,
            p.translation,
            self.prior._whiten,
        )
        return _System(cost, a, b, matches)

    def _face_v0(self, triangles: FloatArray) -> FloatArray:
        """First vertex of every face, contiguous, cached on the model (one copy per model)."""
        cached = getattr(self.model, "_face_v0", None)
        if cached is None:
            cached = np.ascontiguousarray(triangles[:, 0])
            self.model._face_v0 = cached
        return cached

    def surface_distance(self, rot: FloatArray, u: FloatArray) -> FloatArray:
        """Mean distance (m) of the contacts to the surface at each hypothesis, shape (H,)."""
        count, n = u.shape[0], len(self.data)
        trans = u - rot @ self.centroid
        local = np.matmul(self.data.contacts[None] - trans[:, None], rot).reshape(-1, 3)
        offset, _, _ = self._surface(local, np.full(count * n, -1, dtype=np.int64))
        return np.asarray(np.abs(offset).reshape(count, n).mean(axis=1), dtype=np.float64)

    def _rays(
        self, rot: FloatArray, trans: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
        """Ray residuals of the touches and penalties of the missed rays, one ray cast for all."""
        count = u.shape[0]
        k = len(self.ray_index)
        intersector, _, face_normals = self.model._ray_data()
        origins = np.matmul(self.ray_origins[None] - trans[:, None], rot).reshape(-1, 3)
        directions = np.matmul(np.broadcast_to(self.ray_directions, (count, *self.ray_directions.shape)), rot)
        hits = raycast.first_hits(
            intersector, self.model._ray_data()[1], face_normals, origins, directions.reshape(-1, 3)
        )
        hit = hits.hit.reshape(count, -1)
        miss_penalty = self.opts.miss_penalty * np.count_nonzero(hit[:, k:], axis=1)
        hit_t = hit[:, :k]
        lam = np.where(hit_t, hits.distances.reshape(count, -1)[:, :k], 0.0)
        tri = np.where(hit_t, hits.triangles.reshape(count, -1)[:, :k], 0)
        normal = np.matmul(face_normals[tri], np.swapaxes(rot, 1, 2))
        d = self.ray_directions[:k]
        cos = np.einsum("hki,ki->hk", normal, d)
        usable = hit_t & (np.abs(cos) >= self.opts.min_cos)
        point = self.ray_origins[None, :k] + lam[..., None] * d
        safe_cos = np.where(usable, cos, 1.0)
        g = np.concatenate([np.cross(point - u[:, None], normal), normal], axis=-1) / safe_cos[..., None]
        return miss_penalty.astype(np.float64), self.lam_obs - lam, -g, usable, ~hit_t

    def _prior(self, rot: FloatArray, trans: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Whitened prior residual ``L^-1 e`` (H, 6) and its Jacobian (H, 6, 6) in ``delta``."""
        p = self.prior.pose
        e_rot = _so3.log(rot @ p.rotation.T)
        e = np.concatenate([e_rot, trans - p.translation], axis=1)
        count = rot.shape[0]
        jac = np.zeros((count, 6, 6))
        jac[:, :3, :3] = _so3.left_jacobian_inverse(e_rot)
        # t = u - R c: the left perturbation moves R c by phi x R c, so dt/dphi = [R c]_x.
        jac[:, 3:, :3] = _so3.skew(rot @ self.centroid)
        jac[:, 3:, 3:] = np.eye(3)
        whiten = self.prior._whiten
        return e @ whiten.T, whiten @ jac


@dataclass
class _System:
    """Objective and Gauss-Newton normal equations ``A = J^T J``, ``b = J^T r`` per hypothesis."""

    cost: FloatArray  # (H,)
    a: FloatArray  # (H, 6, 6)
    b: FloatArray  # (H, 6)
    matches: NDArray[np.int64]  # (H, n)


def _normal_equations(lin: _Linearisation) -> _System:
    a = np.einsum("hni,hnj->hij", lin.jacobian, lin.jacobian)
    b = np.einsum("hni,hn->hi", lin.jacobian, lin.residual)
    return _System(lin.cost, a, b, lin.matches)


def _lm_proposal(
    rot: FloatArray, u: FloatArray, a: FloatArray, b: FloatArray, damping: FloatArray, opts: HypothesesOptions
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Damped, capped Gauss-Newton steps: trial rotations, positions and step sizes.

    Compiled where numba is installed (``_accel.lm_proposal``); this NumPy form is
    its reference.
    """
    if _accel.HAVE_NUMBA:
        trial_rot, trial_u, size, ok = _accel.lm_proposal(
            rot, u, a, b, damping, opts.max_rotation_step, opts.max_translation_step
        )
        if not ok:
            raise NumericalError("the hypothesis refinement met a singular system")
        return trial_rot, trial_u, size
    diag = np.maximum(np.einsum("hii->hi", a), 1e-12)
    system = a + damping[:, None, None] * (diag[:, :, None] * np.eye(6))
    try:
        step = -np.linalg.solve(system, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise NumericalError("the hypothesis refinement met a singular system") from None
    phi, du = step[:, :3], step[:, 3:]
    phi = (
        phi
        * np.minimum(1.0, opts.max_rotation_step / np.maximum(np.linalg.norm(phi, axis=1), 1e-300))[:, None]
    )
    du = (
        du
        * np.minimum(1.0, opts.max_translation_step / np.maximum(np.linalg.norm(du, axis=1), 1e-300))[:, None]
    )
    size = np.linalg.norm(phi, axis=1) + 100.0 * np.linalg.norm(du, axis=1)
    return _so3.exp(phi) @ rot, u + du, size


def _refine(
    like: _Likelihood, rot: FloatArray, u: FloatArray, iterations: int, use_rays: bool
) -> tuple[FloatArray, FloatArray, _System, FloatArray]:
    """Batched Levenberg-Marquardt that accepts a step only where it lowers the objective.

    Returns the refined hypotheses, their linearisation and each one's last step
    length (radians plus 100 times metres; 0 where the last step was rejected).
    """
    lin = like.system(rot, u, use_rays)
    rot, u = rot.copy(), u.copy()
    damping = np.full(len(u), 1e-3)
    last_step = np.full(len(u), np.inf)
    for _ in range(iterations):
        trial_rot, trial_u, size = _lm_proposal(rot, u, lin.a, lin.b, damping, like.opts)
        trial = like.system(trial_rot, trial_u, use_rays, lin.matches)
        better = trial.cost < lin.cost
        rot[better], u[better] = trial_rot[better], trial_u[better]
        lin.cost[better], lin.a[better], lin.b[better] = trial.cost[better], trial.a[better], trial.b[better]
        lin.matches[better] = trial.matches[better]
        # A step that no longer lowers the objective counts as zero: the hypothesis sits at
        # a minimum of its basin at the current damping.
        last_step = np.where(better, size, 0.0)
        damping = np.clip(np.where(better, damping / 3.0, damping * 4.0), 1e-9, 1e9)
        if not np.all(np.isfinite(lin.cost)):
            raise NumericalError("the hypothesis objective became non-finite")
    return rot, u, lin, last_step


# --- the estimator ---------------------------------------------------------------------------


class HypothesisFilter:
    """The ``hypotheses`` estimator, incremental from touch to touch.

    Parameters
    ----------
    model : ObjectModel
        The object.
    prior : PosePrior
        Belief about the pose before any touch; its pose is the initial estimate.
    options : HypothesesOptions, optional
    seed : int
        Seed of the prior draws. The draws of the update after ``n`` contacts and
        ``k`` misses use the stream ``(seed, n, k)``, so replaying the same
        evidence in the same order gives the same bank bit for bit.

    Notes
    -----
    An update keeps the best ``keep`` distinct hypotheses of the previous bank and
    adds ``fresh`` draws, so its answer depends on the order of the evidence, not
    only on the evidence: rebuilding from scratch (:func:`estimate_pose`) draws a
    new bank of ``initial_hypotheses`` and may settle elsewhere where the
    likelihood has several basins. Both agree where one basin dominates.
    """

    def __init__(
        self,
        model: ObjectModel,
        prior: PosePrior,
        options: HypothesesOptions | None = None,
        *,
        seed: int = 0,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        if not isinstance(prior, PosePrior):
            raise InputError(f"prior must be an activetouch.PosePrior; received {type(prior).__name__}")
        self.model = model
        self.prior = prior
        self.options = options if options is not None else HypothesesOptions()
        self.seed = _check_seed(seed)
        self._rot: FloatArray = np.zeros((0, 3, 3))
        self._u: FloatArray = np.zeros((0, 3))
        self._result: PoseBelief | None = None
        self._warned = False

    @property
    def result(self) -> PoseBelief | None:
        """The latest estimate, or ``None`` before the first update."""
        return self._result

    def update(self, touches: Touches) -> PoseBelief:
        """Re-estimate from all the evidence so far (contacts with rays, missed rays)."""
        if len(touches) == 0:
            raise InputError("the hypothesis estimator needs at least one contact")
        if not self._warned and not np.all(touches.has_ray):
            self._warned = True
            warnings.warn(
                f"{int(np.count_nonzero(~touches.has_ray))} contact(s) came without their ray: they are "
                "scored point-to-plane (give the executed ray, origin and unit direction, for the exact "
                "likelihood)",
                RayFallbackWarning,
                stacklevel=2,
            )
        opts = self.options
        like = _Likelihood(self.model, self.prior, touches, opts)
        rng = np.random.default_rng([self.seed, len(touches), len(touches.miss_origins)])
        centroid = like.centroid
        if len(self._u) == 0:
            rot, trans = self.prior.sample(rng, opts.initial_hypotheses - 1)
            rot = np.concatenate([self.prior.pose.rotation[None], rot])
            trans = np.concatenate([self.prior.pose.translation[None], trans])
        else:
            rot, trans = self.prior.sample(rng, opts.fresh)
        u = trans + rot @ centroid
        if len(u) and opts.prefit_iterations:
            rot, u, _, _ = _refine(like, rot, u, opts.prefit_iterations, use_rays=False)
        rot = np.concatenate([self._rot, rot])
        u = np.concatenate([self._u, u])
        rot, u, lin, step = _refine(like, rot, u, opts.iterations, use_rays=True)
        keep = _distinct_best(rot, u, lin.cost, opts)
        self._rot, self._u = rot[keep], u[keep]
        residual = float(like.surface_distance(rot[keep[:1]], u[keep[:1]])[0])
        self._result = _belief(rot[keep], u[keep], lin, keep, step, centroid, residual, opts)
        return self._result


def estimate_pose(
    model: ObjectModel,
    touches: Touches,
    prior: PosePrior,
    options: HypothesesOptions | None = None,
    *,
    seed: int = 0,
) -> PoseBelief:
    """Estimate the pose from all touches at once, with a fresh bank of hypotheses.

    Parameters
    ----------
    model : ObjectModel
    touches : Touches
        Contacts with their executed rays, and missed rays (see :func:`make_touches`).
    prior : PosePrior
    options : HypothesesOptions, optional
    seed : int

    Returns
    -------
    PoseBelief
    """
    return HypothesisFilter(model, prior, options, seed=seed).update(touches)


def make_touches(
    contacts: Any,
    origins: Any = None,
    directions: Any = None,
    *,
    noise: Any = 0.005,
    miss_origins: Any = None,
    miss_directions: Any = None,
) -> Touches:
    """Validate contacts, their rays and missed rays into :class:`Touches`.

    Parameters
    ----------
    contacts : array-like, shape (n, 3)
        Contact points, world frame, metres.
    origins, directions : array-like, shape (n, 3), optional
        The executed ray of each contact; rows of NaN (or ``None`` for all) where
        unknown: those contacts are scored point-to-plane.
    noise : float or array-like, shape (n,)
        Contact noise standard deviation(s), metres.
    miss_origins, miss_directions : array-like, shape (m, 3), optional
        Rays that touched nothing.

    Raises
    ------
    InputError
        Non-finite values, non-unit directions, a contact that is not on its ray,
        or non-positive noise.
    """
    pts = as_float_array(contacts, "contacts")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"contacts must have shape (n, 3); received shape {pts.shape}")
    check_finite(pts, "contacts")
    check_magnitude(pts, "contacts")
    n = len(pts)
    sigma = np.broadcast_to(as_float_array(noise, "noise"), (n,)).astype(np.float64)
    if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
        raise InputError(f"noise must be positive finite standard deviations in metres; received {noise!r}")
    o = np.full((n, 3), np.nan) if origins is None else as_float_array(origins, "origins").reshape(-1, 3)
    d = (
        np.full((n, 3), np.nan)
        if directions is None
        else as_float_array(directions, "directions").reshape(-1, 3)
    )
    if o.shape != (n, 3) or d.shape != (n, 3):
        raise InputError(
            f"origins and directions need one row per contact ({n}); received {o.shape}, {d.shape}"
        )
    out_d = d.copy()
    for i in range(n):
        known = np.isfinite(o[i]).all() and np.isfinite(d[i]).all()
        if not known:
            if np.isfinite(o[i]).any() or np.isfinite(d[i]).any():
                raise InputError(f"contact {i}: its ray is partly NaN; give all six numbers or none")
            continue
        oi, di = check_ray(o[i], d[i], f"contact {i}'s ray")
        check_contact_on_ray(pts[i], oi, di, float(sigma[i]))
        out_d[i] = di
    mo = (
        np.zeros((0, 3))
        if miss_origins is None
        else as_float_array(miss_origins, "miss origins").reshape(-1, 3)
    )
    md = (
        np.zeros((0, 3))
        if miss_directions is None
        else as_float_array(miss_directions, "miss directions").reshape(-1, 3)
    )
    if mo.shape != md.shape:
        raise InputError(f"miss origins and directions must match; received {mo.shape} and {md.shape}")
    for i in range(len(mo)):
        mo[i], md[i] = check_ray(mo[i], md[i], f"missed ray {i}")
    return Touches(pts, o, out_d, sigma, mo, md)


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer; received {seed!r}")
    return int(seed)


def _distinct_best(rot: FloatArray, u: FloatArray, cost: FloatArray, opts: HypothesesOptions) -> list[int]:
    """Indices of the best ``keep`` hypotheses, skipping near-duplicates of better ones."""
    order = np.argsort(cost, kind="stable")
    angle = _so3.angle(rot[:, None] @ np.swapaxes(rot, 1, 2)[None])
    dist = np.linalg.norm(u[:, None] - u[None], axis=-1)
    same = (angle < opts.duplicate_rotation) & (dist < opts.duplicate_translation)
    kept: list[int] = []
    for i in order:
        if kept and np.any(same[i, kept]):
            continue
        kept.append(int(i))
        if len(kept) == opts.keep:
            break
    return kept


def _belief(
    rot: FloatArray,
    u: FloatArray,
    lin: _System,
    keep: list[int],
    step: FloatArray,
    centroid: FloatArray,
    residual: float,
    opts: HypothesesOptions,
) -> PoseBelief:
    scores = lin.cost[keep]
    info = lin.a[keep[0]]
    try:
        cov = np.linalg.inv(0.5 * (info + info.T))
    except np.linalg.LinAlgError:
        raise NumericalError("the information at the estimate is singular") from None
    cov = 0.5 * (cov + cov.T)
    weights = np.exp(-(scores - scores[0]))
    weights /= weights.sum()
    angle = _so3.angle(rot @ rot[0].T)
    far = (angle > opts.ambiguity_rotation) | (np.linalg.norm(u - u[0], axis=1) > opts.ambiguity_translation)
    ambiguity = float(weights[far].sum())
    quats = quaternion_from_matrix(rot)
    trans = u - rot @ centroid
    best_step = float(step[keep[0]])
    return PoseBelief(
        quaternion=quats[0],
        translation=trans[0],
        covariance=cov,
        centroid=centroid,
        hypothesis_quaternions=quats,
        hypothesis_translations=trans,
        scores=scores,
        weights=weights,
        ambiguity=ambiguity,
        ambiguous=bool(ambiguity > opts.ambiguity_threshold),
        residual=residual,
        iterations=opts.iterations,
        converged=bool(best_step < 1e-5),
    )


def as_registration(
    model: ObjectModel, belief: PoseBelief, contacts: FloatArray, options: Any = None
) -> RegistrationResult:
    """The TIQF 4x4 belief at a :class:`PoseBelief`, for the paper's criteria.

    The mean stays the bank's estimate; the covariance is one TIQF information
    update from the registration prior with the contacts' correspondences at that
    estimate (closest points, tangent-plane projected), so the planner's look-ahead
    works exactly as it does after a TIQF registration.

    Parameters
    ----------
    model : ObjectModel
    belief : PoseBelief
    contacts : ndarray, shape (n, 3)
        The contacts the belief was estimated from, in acquisition order.
    options : TIQFOptions, optional
        Pairing, rho and the registration prior.
    """
    from . import _filter
    from .quaternion import pseudo_measurement_matrix
    from .tiqf import RegistrationResult, TIQFOptions, pair_indices

    opts = options if options is not None else TIQFOptions()
    pose = belief.pose
    matched, _ = model.closest_points(pose.inverse_apply(contacts), method="plane")
    i, j = pair_indices(len(contacts), opts)
    h = pseudo_measurement_matrix(contacts[j] - contacts[i], matched[j] - matched[i])
    _, cov, norm = _filter.update_information(
        belief.quaternion, opts.prior_covariance * np.eye(4), h, opts.rho
    )
    if not np.isfinite(norm) or norm < _filter.MIN_STATE_NORM:
        raise NumericalError("the TIQF belief at the hypothesis estimate collapsed; increase rho")
    return RegistrationResult(
        quaternion=belief.quaternion,
        translation=belief.translation,
        covariance=cov,
        iterations=belief.iterations,
        converged=belief.converged,
        residual=belief.residual,
        model_points=matched,
    )
