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
    the point-to-plane distance to the surface is used instead, plus a penalty where
    the ray misses the hypothesis: ``miss_penalty`` nats, or with ``soft_miss`` the
    point-to-plane cost once more, ``½ (d / σ)²``, up to ``miss_penalty``. A ray that
    misses the posed surface passes it about as far off as its contact lies from it
    (the contact is on the ray), so the soft penalty grows with how far the ray passes
    and gives the search a slope toward the poses where it hits; the flat one is a
    plateau where a hypothesis a millimetre from the truth stays stuck. Each contact's cost
    is capped at ``cost_cap`` nats so that one outlier cannot dominate.
False contacts (``outlier_rate`` ε > 0)
    A finger stopped early by something else reports a contact on its ray before
    the surface. Such a contact is, with probability ε, uniform along the ray from
    its origin to the predicted surface (length ``L = lambda``):
    ``p = (1 - ε) N(lambda_obs; lambda, σ²) + ε / L``, for a contact before a
    usable predicted hit (one beyond the surface cannot have stopped early; one
    whose ray misses the hypothesis, or grazes it, and the point-to-plane pre-fit
    keep the sensor model, whose pull is what gives the search its wide basin). A
    measured normal's outlier density is uniform on the sphere. The Gauss-Newton
    rows are weighted by each contact's posterior probability of being an inlier
    (iteratively reweighted least squares).
A table (a :class:`~activetouch.estimation.prior.RestingPrior`)
    The lowest point of the posed model lies on the plane (s.d. ``height_sd``), and
    its orientation is near a stable pose (a mixture, s.d. ``tilt_sd``): an object
    through the table is all but impossible.
Missed rays
    A ray that was executed and touched nothing costs ``miss_penalty`` nats at
    every hypothesis where that ray would hit the mesh.
A ball fingertip (``probe_radius`` r > 0)
    The contact is the ball's centre at first contact, on its ray; a hypothesis
    predicts ``lambda`` as the first point along the ray at distance r from the
    posed mesh (the ray against the mesh offset by r: faces, edges and vertices,
    exactly), and the row uses the offset surface's normal there. The
    point-to-plane fallback is the centre's offset less r; a missed ray means the
    swept ball touched nothing.
A measured normal
    A contact may come with its outward normal ``m`` (s.d. ``s`` radians). It
    costs ``0.5 κ |n - m|²`` nats with ``κ = 1 / s²``, which for unit vectors is
    the von Mises-Fisher ``κ (1 - n·m)``, ``n`` the predicted outward normal: the
    touched triangle's, turned towards the ray's origin, for the ball too (at an
    edge or vertex the ball's own normal turns as it rolls, by the angle between
    the faces there: mesh detail, read as noise); without a usable hit, the nearest
    sample's, signed like ``m``. Its rows are
    ``sqrt(κ) (-[n]x)`` in the rotation, none in the position: a normal tells the
    orientation only. It counts within the contact's cost cap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import NumericalError
from ..objects import raycast
from ..objects.model import ObjectModel
from . import bank_kernels
from .evidence import Touches
from .prior import Prior

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


__all__ = ["Likelihood", "NormalEquations"]

#: A point probe's (empty) ball arrays for the kernel.
_NO_BALL = (np.zeros((0, 0)), np.zeros((0, 0, 3)))


@dataclass
class NormalEquations:
    """Objective and Gauss-Newton normal equations ``A = J^T J``, ``b = J^T r`` per hypothesis.

    Attributes
    ----------
    cost : ndarray, shape (H,)
        The objective, nats: capped contact costs, missed-ray penalties and the prior.
    a : ndarray, shape (H, 6, 6)
        ``J^T J`` of the whitened residuals in ``delta = (phi, du)``.
    b : ndarray, shape (H, 6)
        ``J^T r``.
    matches : ndarray of int, shape (H, n)
        Nearest surface-sample point of each contact (tree order; -1 where not searched).
    outliers : ndarray, shape (H, n), or None
        Each contact's posterior probability of being an outlier, where asked for.
    """

    cost: FloatArray
    a: FloatArray
    b: FloatArray
    matches: NDArray[np.int64]
    outliers: FloatArray | None = None


class Likelihood:
    """The estimator's objective for one set of touches, evaluated for many hypotheses at once.

    Parameters
    ----------
    model : ObjectModel
    prior : Prior
    data : Touches
    options : HypothesesOptions
        ``min_cos``, ``miss_penalty``, ``cost_cap``, ``soft_miss`` and ``outlier_rate`` are read.
    probe_radius : float
        The fingertip's radius, metres; 0 is the point probe (the sensor's geometry,
        not an option of the estimator).
    """

    def __init__(
        self, model: ObjectModel, prior: Prior, data: Touches, options: Any, probe_radius: float = 0.0
    ) -> None:
        self.model = model
        self.prior = prior = prior.bound(model)
        self.data = data
        self.opts = options
        self.centroid = model.centroid
        self.has_ray = data.has_ray
        rays = self.has_ray
        self.ray_index = np.flatnonzero(rays)
        self.lam_obs = np.einsum("ij,ij->i", data.contacts[rays] - data.origins[rays], data.directions[rays])
        self.ray_origins = np.concatenate([data.origins[rays], data.miss_origins])
        self.ray_directions = np.concatenate([data.directions[rays], data.miss_directions])
        self.inv_noise = 1.0 / data.noise
        self.ray_of = np.full(len(data), -1, dtype=np.int64)
        self.ray_of[self.ray_index] = np.arange(len(self.ray_index))
        normals, kappa = data.normal_terms()
        rate = float(options.outlier_rate)
        if rate > 0:
            # ε/(1-ε) times the Gaussian's normaliser σ sqrt(2π), and a measured normal's
            # uniform density on the sphere against the von Mises-Fisher's, 1/(2κ).
            scale = rate / (1.0 - rate) * data.noise * np.sqrt(2.0 * np.pi)
            scale = np.where(kappa > 0, scale / (2.0 * np.maximum(kappa, 1e-300)), scale)
        else:
            scale = np.zeros(len(data))
        self._evidence = bank_kernels.RayEvidence(
            data.contacts,
            self.inv_noise,
            self.ray_of,
            self.lam_obs,
            self.ray_origins,
            self.ray_directions,
            len(self.ray_index),
            normals,
            kappa,
            scale,
        )
        self._mesh = bank_kernels.MeshData(
            model.face_normals, model.face_origins, model.point_tree, self.centroid
        )
        pose = prior.pose
        # The kernel takes both kinds in one record: a Gaussian prior's box terms are unused.
        box = prior.box if prior.box is not None else (np.zeros(3), np.zeros(3), np.zeros(3))
        self._prior = bank_kernels.PriorData(
            prior.orientation_known,
            pose.rotation,
            pose.translation,
            prior.whitening,
            *box,
            prior.flat_information_root,
        )
        self.probe_radius = float(probe_radius)
        # On a table every ray ends where it comes down to it: a missed ray (a touch of the
        # table, say) says nothing of what lies beyond that point, under the table.
        self._miss_limit = (
            plane.ray_distance(data.miss_origins, data.miss_directions, self.probe_radius)
            if (plane := self.prior.support_plane) is not None and len(data.miss_origins)
            else None
        )
        self._costs = bank_kernels.CostOptions(
            float(options.min_cos),
            float(options.miss_penalty),
            float(options.cost_cap),
            self.probe_radius,
            bool(options.soft_miss),
        )

    def system(
        self,
        rot: FloatArray,
        u: FloatArray,
        use_rays: bool,
        guess: NDArray[np.int64] | None = None,
        want_outliers: bool = False,
    ) -> NormalEquations:
        """Objective and normal equations at hypotheses ``rot`` (H, 3, 3), ``u`` (H, 3).

        One ray cast for all hypotheses and rays, then one compiled kernel
        (:func:`activetouch.estimation.bank_kernels.bank_objective`). ``use_rays=False``
        is the pre-fit: point-to-plane residuals for every contact, no ray
        penalties. With rays, the closest-point search runs only for the contacts
        whose ray gives no usable hit at a hypothesis. ``guess`` (H, n) seeds that
        search with the matches of a nearby hypothesis. ``want_outliers``: also each
        contact's posterior probability of being an outlier (0 everywhere with the
        outlier model off).
        """
        count, n = u.shape[0], len(self.data)
        k_all = len(self.ray_origins)
        ball_lam, ball_normal = _NO_BALL
        if use_rays and k_all:
            origins, directions = raycast.rays_in_frames(
                rot, u, self.centroid, self.ray_origins, self.ray_directions
            )
            if self.probe_radius > 0:
                tri, ball_lam, ball_normal = self._swept(origins, directions, count, k_all)
            else:
                tri = self.model.first_triangles(origins, directions).reshape(count, k_all)
            if self._miss_limit is not None:
                tri = self._cut_at_table(tri, ball_lam, origins, directions, count, k_all)
        else:
            tri = np.full((count, max(k_all, 1)), -1, dtype=np.int64)
        matches = np.full((count, n), -1, dtype=np.int64) if guess is None else guess.copy()
        outliers = np.zeros((count, n) if want_outliers else (0, 0))
        cost, a, b = bank_kernels.bank_objective(
            rot,
            u,
            tri,
            ball_lam,
            ball_normal,
            bool(use_rays and k_all),
            matches,
            self._evidence,
            self._mesh,
            self._prior,
            self._costs,
            outliers,
        )
        support = self.prior.support_terms(rot, u)
        if support is not None:
            # The table: the lowest point on the plane, the tilt from a stable pose.
            extra_cost, extra_a, extra_b = support
            cost, a, b = cost + extra_cost, a + extra_a, b + extra_b
        return NormalEquations(cost, a, b, matches, outliers if want_outliers else None)

    def _swept(
        self, origins: FloatArray, directions: FloatArray, count: int, k_all: int
    ) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
        """The ball along every hypothesis's rays: the touched triangle (H, rays), the travel and the
        normal. The contacts' rays are swept in full; a missed ray counts only whether it would
        touch (:meth:`~activetouch.objects.model.ObjectModel.touched`), unless a table needs
        its travel."""
        k = len(self.ray_index)
        o3, d3 = origins.reshape(count, k_all, 3), directions.reshape(count, k_all, 3)
        tri = np.empty((count, k_all), dtype=np.int64)
        lam = np.full((count, k_all), np.inf)
        normal = np.full((count, k_all, 3), np.nan)
        for start, stop in ((0, k), (k, k_all)):
            if stop == start:
                continue
            o, d = o3[:, start:stop].reshape(-1, 3), d3[:, start:stop].reshape(-1, 3)
            if start == k and self._miss_limit is None:
                touched = self.model.touched(o, d, self.probe_radius)
                tri[:, start:stop] = np.where(touched, 0, -1).reshape(count, stop - start)
                continue
            swept = self.model.sweep(o, d, self.probe_radius)
            tri[:, start:stop] = swept.triangle.reshape(count, stop - start)
            lam[:, start:stop] = swept.distance.reshape(count, stop - start)
            normal[:, start:stop] = swept.normal.reshape(count, stop - start, 3)
        return tri, lam, normal

    def _cut_at_table(
        self,
        tri: NDArray[np.int64],
        ball_lam: FloatArray,
        origins: FloatArray,
        directions: FloatArray,
        count: int,
        k_all: int,
    ) -> NDArray[np.int64]:
        """The missed rays' hits beyond the table taken out (-1), for every hypothesis."""
        k = len(self.ray_index)
        limit = self._miss_limit
        assert limit is not None  # only on a table
        miss = tri[:, k:]
        if self.probe_radius > 0:
            travel = ball_lam[:, k:]
        else:
            # The first triangle's plane along the (object-frame) ray: its hit distance.
            o = origins.reshape(count, k_all, 3)[:, k:]
            d = directions.reshape(count, k_all, 3)[:, k:]
            face = np.where(miss >= 0, miss, 0)
            n = self.model.face_normals[face]
            with np.errstate(divide="ignore", invalid="ignore"):
                travel = np.einsum("hmi,hmi->hm", n, self.model.face_origins[face] - o) / np.einsum(
                    "hmi,hmi->hm", n, d
                )
        beyond = (miss >= 0) & ~(travel <= limit[None])
        if not np.any(beyond):
            return tri
        tri = tri.copy()
        tri[:, k:] = np.where(beyond, -1, miss)
        return tri

    def surface_distance(self, rot: FloatArray, u: FloatArray) -> FloatArray:
        """Mean distance (m) of the contacts to the surface at each hypothesis, shape (H,).

        The distance to the tangent plane of the nearest surface-sample point; for a
        ball probe, that of its centre less the radius.
        """
        count, n = u.shape[0], len(self.data)
        trans = u - rot @ self.centroid
        local = np.matmul(self.data.contacts[None] - trans[:, None], rot).reshape(-1, 3)
        offset = np.abs(self.model.plane_offsets(local))
        if self.probe_radius > 0:
            offset = np.abs(offset - self.probe_radius)
        return np.asarray(offset.reshape(count, n).mean(axis=1), dtype=np.float64)


def lm_proposal(
    rot: FloatArray,
    u: FloatArray,
    a: FloatArray,
    b: FloatArray,
    damping: FloatArray,
    max_rotation_step: float,
    max_translation_step: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Damped, capped Gauss-Newton steps: trial rotations ``(H, 3, 3)``, positions ``(H, 3)``, step sizes.

    Solves ``(A + damping diag(A)) delta = -b`` per hypothesis, scales the
    rotation and translation parts down to their caps (radians, metres) and
    applies ``R <- exp([phi]_x) R``, ``u <- u + du``. The size of a step is
    radians plus 100 times metres.

    Raises
    ------
    NumericalError
        A system is singular.
    """
    trial_rot, trial_u, size, ok = bank_kernels.lm_proposal(
        rot, u, a, b, damping, max_rotation_step, max_translation_step
    )
    if not ok:
        raise NumericalError("the hypothesis refinement met a singular system")
    return trial_rot, trial_u, size
