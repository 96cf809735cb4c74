"""TIQF: the translation-invariant quaternion filter for point registration.

Rotation is a unit quaternion estimated by a linear Kalman filter fed with
pseudo-measurements ``H(s_ji, o_ji) q = 0`` built from difference vectors between
pairs of points, so translation cancels; translation follows from the rotation.
With unknown correspondences (contacts on a mesh) the filter runs inside an
ICP-like loop. Specification and corrections of the source paper (Murali et al.,
2022, arXiv:2205.04697): ``docs/method.md`` §2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import _notices as notices
from .._validation import (
    as_float_array,
    as_points,
    as_positive,
    as_positive_int,
    build_options,
    check_choice,
    check_finite,
    check_magnitude,
)
from ..errors import CovarianceWarning, InputError, NumericalError, ObservabilityError
from ..geometry.pose import Pose
from ..geometry.quaternion import (
    align_sign,
    check_quaternion,
    geodesic_angle,
    matrix_from_quaternion,
)
from . import quaternion_filter, tiqf_kernels
from .log import EvidenceLog
from .quaternion_filter import pseudo_measurement_matrix
from .registration import RegistrationResult

if TYPE_CHECKING:
    from ..objects.model import ObjectModel

__all__ = [
    "RegistrationResult",
    "TIQFOptions",
    "TouchFilter",
    "pair_indices",
    "register",
    "register_to_model",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

PAIRINGS = ("consecutive", "all", "random")
COVARIANCE_MODES = ("iterated", "carried")
FORMS = ("information", "covariance")
CORRESPONDENCES = ("plane", "sample", "exact")


@dataclass(frozen=True)
class TIQFOptions:
    """Options of a TIQF registration.

    Attributes
    ----------
    pairing : {"consecutive", "all", "random"}
        Which point pairs form difference vectors. ``"consecutive"`` pairs
        ``(k, k+1)`` in acquisition order, as in the paper (``n-1`` pairs);
        ``"all"`` uses every ``i < j``; ``"random"`` a seeded subset of all pairs.
    n_random_pairs : int or None
        Pairs drawn by ``"random"``; default ``3 n`` (capped at all pairs).
    pair_seed : int
        Seed of the ``"random"`` pairing.
    covariance_mode : {"iterated", "carried"}
        ``"iterated"`` (default) restarts every iteration from the registration's
        prior covariance, so each measurement enters the final covariance once;
        ``"carried"`` (the paper) feeds the posterior of one iteration to the next,
        which re-applies the same data and is slow and over-confident
        (``docs/method.md``, ``benchmarks/bench_tiqf.py``).
    form : {"information", "covariance"}
        Information form (4x4 algebra, default) or Kalman-gain form (``4m x 4m``);
        they agree to round-off.
    rho : float
        Scale of the state-dependent pseudo-measurement noise, in m^2. Default
        ``1e-3``, from the sweep in ``benchmarks/bench_tiqf.py``: with the iterated
        covariance the estimate does not depend on rho, convergence does.
    prior_covariance : float
        ``Σ_0 = prior_covariance * I_4``.
    rotation_tol : float
        Convergence threshold on the rotation change per iteration (radians).
    translation_tol : float
        Convergence threshold on the translation change per iteration (metres).
    max_iterations : int
        Iteration cap.
    objective_tol, stall_patience : float, int
        Unknown correspondences: the loop also stops, as converged, after
        ``stall_patience`` iterations that did not lower the mean squared distance
        of the contacts to their matches by this fraction below its best, and
        returns the best state (why: ``docs/method.md`` §2).
    correspondence : {"plane", "sample", "exact"}
        Unknown correspondences only. ``"plane"`` (default): the nearest point of
        the model's dense surface sample (k-d tree), then the contact projected
        onto that point's tangent plane; ``"sample"``: the sample point itself;
        ``"exact"``: the closest point on the triangles (about 40 times slower;
        how often each converges: ``docs/method.md``).
    """

    pairing: str = "consecutive"
    n_random_pairs: int | None = None
    pair_seed: int = 0
    covariance_mode: str = "iterated"
    form: str = "information"
    rho: float = 1e-3
    prior_covariance: float = 1e4
    rotation_tol: float = 1e-4
    translation_tol: float = 1e-5
    max_iterations: int = 100
    correspondence: str = "plane"
    objective_tol: float = 1e-3
    stall_patience: int = 5

    def __post_init__(self) -> None:
        check_choice(self.pairing, "pairing", PAIRINGS)
        check_choice(self.covariance_mode, "covariance_mode", COVARIANCE_MODES)
        check_choice(self.form, "form", FORMS)
        check_choice(self.correspondence, "correspondence", CORRESPONDENCES)
        if self.n_random_pairs is not None:
            as_positive_int(self.n_random_pairs, "n_random_pairs", minimum=2)
        as_positive_int(self.max_iterations, "max_iterations")
        as_positive_int(self.stall_patience, "stall_patience")
        for name in ("rho", "prior_covariance", "rotation_tol", "translation_tol", "objective_tol"):
            object.__setattr__(self, name, as_positive(getattr(self, name), name))

    @classmethod
    def build(cls, options: TIQFOptions | None = None, **overrides: Any) -> TIQFOptions:
        """Options from an optional base and keyword overrides, with a clear error."""
        return build_options(cls, options, overrides, "TIQF")


def pair_indices(n: int, options: TIQFOptions) -> tuple[IntArray, IntArray]:
    """Indices ``(i, j)`` of the point pairs used for difference vectors ``p_j - p_i``.

    Parameters
    ----------
    n : int
        Number of points.
    options : TIQFOptions
        ``pairing``, ``n_random_pairs`` and ``pair_seed`` are used.

    Returns
    -------
    i, j : ndarray of int, shape (m,)
    """
    if options.pairing == "consecutive":
        i = np.arange(n - 1)
        return i, i + 1
    i, j = np.triu_indices(n, k=1)
    if options.pairing == "all":
        return i, j
    wanted = options.n_random_pairs if options.n_random_pairs is not None else 3 * n
    wanted = min(wanted, len(i))
    rng = np.random.default_rng(options.pair_seed)
    chosen = np.sort(rng.choice(len(i), size=wanted, replace=False))
    return i[chosen], j[chosen]


def check_observable(points: FloatArray, name: str) -> None:
    """Raise :class:`ObservabilityError` unless the points span a plane or more."""
    if points.shape[0] < 3:
        raise ObservabilityError(
            f"{name} must hold at least 3 points to fix a rotation; received {points.shape[0]}"
        )
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    scale = max(float(np.abs(points).max()), 1e-300)
    if sv[0] <= 1e-12 * scale:
        raise ObservabilityError(
            f"the {points.shape[0]} points of {name} are all identical; the rotation is not observable"
        )
    if sv[1] <= 1e-9 * sv[0]:
        raise ObservabilityError(
            f"the {points.shape[0]} points of {name} are collinear (singular values "
            f"{sv[0]:.3g}, {sv[1]:.3g}); the rotation about their line is not observable"
        )


def _update(options: TIQFOptions) -> Callable[..., tuple[FloatArray, FloatArray, FloatArray]]:
    return (
        quaternion_filter.update_information
        if options.form == "information"
        else quaternion_filter.update_covariance
    )


def _run(
    scene: FloatArray,
    initial: Pose,
    correspond: Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]],
    options: TIQFOptions,
    prior_covariance: FloatArray | None = None,
    pair_scale: FloatArray | None = None,
    stall_stop: bool = True,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int, bool]:
    """The TIQF loop shared by known and unknown correspondences.

    ``pair_scale`` (m,) multiplies each pair's ``H``: since the pseudo-measurement
    is 0, scaling ``H`` by ``f`` is scaling that pair's noise by ``1/f²``.
    ``stall_stop`` enables the objective test (unknown correspondences only: with
    fixed ones the objective may rise on the way from a far start, and the steps
    converge anyway).
    """
    update = _update(options)
    i, j = pair_indices(scene.shape[0], options)
    ds = scene[j] - scene[i]
    prior = options.prior_covariance * np.eye(4) if prior_covariance is None else prior_covariance
    x, cov, t = initial.quaternion, prior, initial.translation
    scene_mean = scene.mean(axis=0)
    model, dist = correspond(x, t)
    best = (float(np.mean(dist**2)), x, cov, t, model)
    stalled = 0
    converged = False
    iteration = 0
    for iteration in range(1, options.max_iterations + 1):
        h = pseudo_measurement_matrix(ds, model[j] - model[i])
        if pair_scale is not None:
            h = h * pair_scale[:, None, None]
        base = cov if options.covariance_mode == "carried" else prior
        x_new, cov_new, norm = update(x, base, h, options.rho)
        _check_state(norm, cov_new, options, iteration)
        x_new = align_sign(x_new, x)
        t_new = scene_mean - matrix_from_quaternion(x_new) @ model.mean(axis=0)
        step_rot = float(geodesic_angle(x, x_new))
        step_trans = float(np.linalg.norm(t_new - t))
        x, cov, t = x_new, cov_new, t_new
        if step_rot < options.rotation_tol and step_trans < options.translation_tol:
            converged = True
            break
        model, dist = correspond(x, t)
        objective = float(np.mean(dist**2))
        # Under noise the correspondences keep shifting between neighbouring sample
        # points and the steps never fall below the tolerances, although the mean
        # squared distance to the surface has stopped falling: that is convergence
        # too. The objective may rise for a while on the way from a far start, so
        # the loop stops only after `stall_patience` iterations without a new best,
        # and returns the best state.
        if objective < best[0] * (1.0 - options.objective_tol):
            best, stalled = (objective, x, cov, t, model), 0
        else:
            stalled += 1
        if stall_stop and stalled >= options.stall_patience:
            _, x, cov, t, model = best
            converged = True
            break
    _check_covariance_inflation(cov, options, iteration)
    return x, t, cov, model, iteration, converged


def _check_state(norm: FloatArray, cov: FloatArray, options: TIQFOptions, iteration: int) -> None:
    """Stop when the update lost the state's direction (non-finite or zero norm)."""
    norm_value = float(norm)
    if not (np.isfinite(norm_value) and np.all(np.isfinite(cov))):
        raise NumericalError(
            f"TIQF update produced non-finite values at iteration {iteration} (state norm {norm_value}); "
            "the points' coordinates are too large or degenerate for this filter"
        )
    if norm_value < quaternion_filter.MIN_STATE_NORM:
        raise NumericalError(
            f"TIQF update collapsed at iteration {iteration}: the unnormalised state norm fell to "
            f"{norm_value:.3g}; rho={options.rho:g} m^2 is too small for these points: increase rho"
        )


def _check_covariance_inflation(cov: FloatArray, options: TIQFOptions, iterations: int) -> None:
    """Warn when the final covariance claims less than the prior knew.

    With a small rho, or with the carried covariance on noisy data, every update
    pulls the unnormalised state towards zero and ``Σ/‖x‖²`` grows (docs/method.md
    §2): the mean stays usable, the covariance does not. Only the three directions
    orthogonal to the state count; the one along it is never measured.
    """
    tangent = float(np.linalg.eigvalsh(cov)[2])
    if tangent > 100.0 * options.prior_covariance:
        notices.warn(
            f"TIQF covariance inflated to {tangent:.3g} orthogonal to the state after {iterations} "
            f"iterations (prior {options.prior_covariance:g}): the normalisation divided by a shrinking "
            f"state norm. rho={options.rho:g} m^2 is too small"
            + (
                " for covariance_mode='carried'; use covariance_mode='iterated'"
                if options.covariance_mode == "carried"
                else ""
            )
            + " or increase rho; the estimate's covariance is not meaningful",
            CovarianceWarning,
            stacklevel=4,
        )


def register(
    model_points: Any,
    scene_points: Any,
    *,
    initial_quaternion: Any = None,
    options: TIQFOptions | None = None,
    **overrides: Any,
) -> RegistrationResult:
    """Register points with known correspondences, ``scene ≈ R model + t``.

    Parameters
    ----------
    model_points : array-like, shape (n, 3)
        Object-frame points, metres, ``n >= 3``, not collinear.
    scene_points : array-like, shape (n, 3)
        The matching world points, same order.
    initial_quaternion : array-like, shape (4,), optional
        Initial rotation ``(w, x, y, z)``; identity by default.
    options : TIQFOptions, optional
        Filter options; keyword arguments override single fields
        (``register(o, s, pairing="all")``).

    Returns
    -------
    RegistrationResult
    """
    opts = TIQFOptions.build(options, **overrides)
    model = as_points(model_points, "model_points")
    scene = as_points(scene_points, "scene_points")
    if model.shape != scene.shape:
        raise InputError(
            f"model_points and scene_points must have the same shape; received "
            f"{model.shape} and {scene.shape}"
        )
    check_observable(model, "model_points")
    check_magnitude(scene, "scene_points")
    check_observable(scene, "scene_points")
    q0 = _initial_quaternion(initial_quaternion)
    initial = Pose(q0, scene.mean(axis=0) - matrix_from_quaternion(q0) @ model.mean(axis=0))

    def known(x: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return model, np.linalg.norm(scene - (model @ matrix_from_quaternion(x).T + t), axis=1)

    x, t, cov, matched, iterations, converged = _run(scene, initial, known, opts, stall_stop=False)
    residual = float(np.mean(np.linalg.norm(scene - (matched @ matrix_from_quaternion(x).T + t), axis=1)))
    return RegistrationResult(x, t, cov, iterations, converged, residual, matched)


def register_to_model(
    model: ObjectModel,
    contacts: Any,
    initial_pose: Pose,
    *,
    options: TIQFOptions | None = None,
    prior_covariance: Any = None,
    noise: Any = None,
    **overrides: Any,
) -> RegistrationResult:
    """Register contact points against an object model (unknown correspondences).

    Each iteration maps the contacts into the object frame with the current
    estimate, matches each to its closest model point, updates the filter and
    recomputes the translation (docs/method.md §2).

    Parameters
    ----------
    model : ObjectModel
        The object.
    contacts : array-like, shape (n, 3)
        Contact points in the world frame, metres, ``n >= 3``, not collinear.
    initial_pose : Pose
        Initial estimate of the object's pose.
    options : TIQFOptions, optional
        Filter options; keyword arguments override single fields.
    prior_covariance : array-like, shape (4, 4), optional
        Full prior covariance; overrides ``options.prior_covariance * I``.
    noise : array-like, shape (n,), optional
        Standard deviation of each contact's error, metres. A pair ``(i, j)`` then
        gets ``rho = 4 (σ_i² + σ_j²)``, the variance scale of its difference
        vector, instead of ``options.rho``, so precise contacts weigh more.

    Returns
    -------
    RegistrationResult
        ``residual`` is the mean distance of the contacts to the model surface.
    """
    opts = TIQFOptions.build(options, **overrides)
    scene = as_points(contacts, "contacts")
    check_magnitude(scene, "contacts")
    check_observable(scene, "contacts")
    if not isinstance(initial_pose, Pose):
        raise InputError(f"initial_pose must be an activetouch.Pose; received {type(initial_pose).__name__}")
    prior = None if prior_covariance is None else _check_covariance(prior_covariance)
    pair_scale = None if noise is None else _pair_scale(noise, scene.shape[0], opts)
    if opts.form == "information" and opts.correspondence in ("sample", "plane"):
        return _register_compiled(model, scene, initial_pose, opts, prior, pair_scale)

    def correspond(x: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        local = (scene - t) @ matrix_from_quaternion(x)
        return model.closest_points(local, method=opts.correspondence)

    x, t, cov, matched, iterations, converged = _run(scene, initial_pose, correspond, opts, prior, pair_scale)
    local = (scene - t) @ matrix_from_quaternion(x)
    residual = float(np.mean(model.closest_points(local, method=opts.correspondence)[1]))
    return RegistrationResult(x, t, cov, iterations, converged, residual, matched)


def _register_compiled(
    model: ObjectModel,
    scene: FloatArray,
    initial: Pose,
    opts: TIQFOptions,
    prior: FloatArray | None,
    pair_scale: FloatArray | None,
) -> RegistrationResult:
    """:func:`register_to_model` through the compiled loop (same algorithm as :func:`_run`)."""
    i, j = pair_indices(scene.shape[0], opts)
    x, t, cov, matched, dist, iterations, converged, norm = tiqf_kernels.tiqf_loop(
        scene,
        i.astype(np.int64),
        j.astype(np.int64),
        initial.quaternion,
        initial.translation,
        opts.prior_covariance * np.eye(4) if prior is None else prior,
        opts.rho,
        opts.covariance_mode == "carried",
        opts.max_iterations,
        opts.rotation_tol,
        opts.translation_tol,
        opts.correspondence == "plane",
        model.point_tree,
        np.ones(len(i)) if pair_scale is None else pair_scale,
        opts.objective_tol,
        opts.stall_patience,
    )
    _check_state(np.asarray(norm), cov, opts, iterations)
    _check_covariance_inflation(cov, opts, iterations)
    return RegistrationResult(x, t, cov, iterations, converged, float(np.mean(dist)), matched)


def _pair_scale(noise: Any, n: int, opts: TIQFOptions) -> FloatArray:
    sigma = as_float_array(noise, "noise")
    if sigma.shape != (n,):
        raise InputError(f"noise must have shape ({n},), one value per contact; received {sigma.shape}")
    if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
        raise InputError("noise must hold finite positive standard deviations in metres")
    i, j = pair_indices(n, opts)
    # Scaling H by f scales the pair's noise by 1/f²: rho_k = 4 (σ_i² + σ_j²) means f² = rho / rho_k.
    return np.sqrt(opts.rho / (4.0 * (sigma[i] ** 2 + sigma[j] ** 2)))


def _initial_quaternion(value: Any) -> FloatArray:
    if value is None:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = check_quaternion(value, "initial_quaternion")
    if q.shape != (4,):
        raise InputError(f"initial_quaternion must have shape (4,); received shape {q.shape}")
    return q


def _check_covariance(value: Any) -> FloatArray:
    cov = as_float_array(value, "prior_covariance")
    if cov.shape != (4, 4) or not np.all(np.isfinite(cov)):
        raise InputError(f"prior_covariance must be a finite (4, 4) array; received shape {cov.shape}")
    if not np.allclose(cov, cov.T) or np.linalg.eigvalsh(cov).min() <= 0:
        raise InputError("prior_covariance must be symmetric positive definite")
    return cov


class TouchFilter:
    """Incremental registration: add contacts one at a time.

    After each contact from the third on, all contacts so far are registered
    against the model from ``initial_pose`` and the prior, exactly as the batch
    :func:`register_to_model` would on the same contacts; so the answer does not
    depend on whether the contacts came one by one or together.

    Parameters
    ----------
    model : ObjectModel
    initial_pose : Pose
    options : TIQFOptions, optional
    default_noise : float
        Standard deviation (m) assumed for contacts added without one, once any
        contact has one (see ``noise`` of :func:`register_to_model`).
    **overrides
        Single option fields.
    """

    def __init__(
        self,
        model: ObjectModel,
        initial_pose: Pose,
        options: TIQFOptions | None = None,
        *,
        default_noise: float = 0.005,
        **overrides: Any,
    ) -> None:
        if not isinstance(initial_pose, Pose):
            raise InputError(
                f"initial_pose must be an activetouch.Pose; received {type(initial_pose).__name__}"
            )
        self.model = model
        self.initial_pose = initial_pose
        self.options = TIQFOptions.build(options, **overrides)
        self.default_noise = as_positive(default_noise, "default_noise")
        self._log = EvidenceLog()
        self._result: RegistrationResult | None = None

    @property
    def contacts(self) -> FloatArray:
        """Contacts added so far, shape (n, 3)."""
        return self._log.contacts

    @property
    def given_noise(self) -> list[float | None]:
        """The standard deviation given with each contact (``None`` where none was)."""
        return self._log.given_noise

    @property
    def noise(self) -> FloatArray | None:
        """Per-contact standard deviations (m), ``default_noise`` where none was given, or ``None``."""
        return self._log.noise(self.default_noise)

    @property
    def result(self) -> RegistrationResult | None:
        """The latest registration, or ``None`` before three contacts."""
        return self._result

    @property
    def pose(self) -> Pose:
        """Current estimate: the latest registration, else the initial pose."""
        return self._result.pose if self._result is not None else self.initial_pose

    def add(self, contact: Any, noise: float | None = None) -> RegistrationResult | None:
        """Add one contact (shape (3,), metres), optionally with its s.d. (m); re-register.

        Raises :class:`ObservabilityError` while the contacts are collinear; the
        contact is kept, and the next one may make the pose observable.
        """
        return self.extend([contact], [noise])

    def extend(self, contacts: Any, noise: list[float | None] | None = None) -> RegistrationResult | None:
        """Add several contacts ``(k, 3)`` (and their s.d. or ``None``) and register once."""
        points = as_float_array(contacts, "contacts")
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"contact must have shape (3,); received shape {points.shape[1:]}")
        check_finite(points, "contact")
        sigmas = [None] * len(points) if noise is None else list(noise)
        if len(sigmas) != len(points):
            raise InputError(f"noise needs one value (or None) per contact; received {len(sigmas)}")
        checked = [None if v is None else as_positive(v, "noise") for v in sigmas]
        for point, sd in zip(points, checked, strict=True):
            self._log.add_contact(point, sd)
        if len(self.contacts) >= 3:
            self._result = None
            self._result = register_to_model(
                self.model,
                self.contacts,
                self.initial_pose,
                options=self.options,
                noise=self.noise,
            )
        return self._result
