"""The test of fit: do the touches fit the mesh at the estimate at all?

The mixture of modes says nothing about poses the search never found. A test of fit
does: at the estimate the noise-normalised squared residuals of ``n`` contacts sum
to about ``χ²_n`` under the sensor model (along each executed ray, or point-to-plane
where the ray grazes or misses the surface there). A sum far above its ``χ²_n``
quantile, or contacts whose median distance to the posed surface is many noise
standard deviations, means that no pose found explains the touches: the object, the
mesh, its units or the frame is wrong (or the noise is far larger than stated).

The search is tested too. The objective of the best pose found (the whole ray
likelihood: residuals, contacts whose ray misses the pose, missed rays that would hit
it, measured normals, the prior) is at most what the true pose would score, had the
search found the basin that holds it; and at the true pose twice the objective is about
``χ²`` with one degree of freedom per contact (three with a normal) and six for a
Gaussian prior. A best objective far above that quantile means a better pose exists that
the search has not found: the contacts may each fit, yet the pose is wrong (a twin
that explains a contact as false, or whose silhouette the missed rays cross).

Missed rays are tested too. A ray that touched nothing, but whose path at the
estimate runs deep inside the object, is impossible there: the estimate, the mesh or
the frame is wrong. Its depth (how far inside the posed surface its path reaches,
less the probe's radius) is compared with what the noise and the estimate's own
uncertainty allow at that point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects import kdtree
from ..objects.model import ObjectModel
from .evidence import Touches
from .information import information_rows

__all__ = ["Fit", "fit_test", "miss_depths", "residuals"]

FloatArray = NDArray[np.float64]

#: The reason given when the test fails.
NO_FIT = "the touches do not fit the mesh at any pose found: wrong mesh, units or frame?"
#: The reason when only the objective's test fails: the search, not the mesh.
NOT_FOUND = "a better pose than any found must exist: touch more, and the search looks again"
#: Points sampled along a missed ray's path through the posed object, for its depth.
MISS_SAMPLES = 64
#: Crossings of the mesh followed along one missed ray, and the step past each, metres.
MAX_CROSSINGS = 32
CROSSING_STEP = 1e-6


@dataclass(frozen=True)
class Fit:
    """Outcome of the test of fit.

    Attributes
    ----------
    statistic : float
        ``Σ (r_i / σ_i)²`` over the contacts at the estimate (with the outlier model,
        over those not read as false).
    dof : int
        Degrees of freedom, the number of contacts it sums over.
    p_value : float
        ``P(χ²_dof ≥ statistic)``.
    median_distance_sd : float
        Median distance of the contacts to the posed surface, in noise s.d.
    ok : bool
        Whether the touches fit: ``p_value >= alpha``, the median distance is
        within ``max_distance_sd``, and no missed ray runs deeper inside the
        estimated object than ``max_miss_depth_sd`` s.d.
    reason : str or None
        Why not, in words (``None`` when ``ok``).
    misses_inside : int
        Missed rays whose path runs inside the estimated object deeper than allowed.
    max_miss_depth : float
        The deepest any missed ray's path runs inside the estimated object, metres
        (0 when none enters it).
    """

    statistic: float
    dof: int
    p_value: float
    median_distance_sd: float
    ok: bool
    reason: str | None
    misses_inside: int = 0
    max_miss_depth: float = 0.0
    objective: float = 0.0
    objective_dof: int = 0
    objective_p_value: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; an infinite median distance (no contact hit) is ``null``."""
        return {
            "ok": self.ok,
            "reason": self.reason,
            "chi2": self.statistic if math.isfinite(self.statistic) else None,
            "dof": self.dof,
            "p_value": self.p_value,
            "median_distance_sd": self.median_distance_sd if math.isfinite(self.median_distance_sd) else None,
            "misses_inside": self.misses_inside,
            "max_miss_depth": self.max_miss_depth,
            "objective": self.objective,
            "objective_dof": self.objective_dof,
            "objective_p_value": self.objective_p_value,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Fit:
        """Inverse of :meth:`to_dict` (a file from before the misses were tested has none inside)."""
        chi2, distance = data["chi2"], data["median_distance_sd"]
        return cls(
            math.inf if chi2 is None else float(chi2),
            int(data["dof"]),
            float(data["p_value"]),
            math.inf if distance is None else float(distance),
            bool(data["ok"]),
            data["reason"],
            int(data.get("misses_inside", 0)),
            float(data.get("max_miss_depth", 0.0)),
            float(data.get("objective", 0.0)),
            int(data.get("objective_dof", 0)),
            float(data.get("objective_p_value", 1.0)),
        )


def residuals(
    model: ObjectModel, touches: Touches, pose: Pose, min_cos: float, probe_radius: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Residuals of the contacts at ``pose``, metres, and their distances to the surface, shape (n,) each.

    Along the executed ray, ``d . (s - o) - λ`` with ``λ`` the first hit at ``pose``,
    where that hit exists and meets the surface at ``|cos| >= min_cos``; otherwise
    (no ray, a grazing hit, a miss) the point-to-plane offset, as in the likelihood.
    With a ball probe (``probe_radius`` > 0, metres) the contact is the ball's
    centre: ``λ`` is the swept ball's and the offsets are the centre's less the radius.
    """
    local = pose.inverse_apply(touches.contacts)
    plane = model.plane_offsets(local)
    if probe_radius > 0:
        plane = plane - np.where(plane >= 0, probe_radius, -probe_radius)
    out = plane.copy()
    rays = touches.has_ray
    if np.any(rays):
        origins, directions = touches.origins[rays], touches.directions[rays]
        hits = model.cast(origins, directions, pose, radius=probe_radius)
        normals = model.hit_normals(hits, pose)
        cos = np.abs(np.einsum("ij,ij->i", normals, directions))
        usable = hits.hit & (cos >= min_cos)
        observed = np.einsum("ij,ij->i", touches.contacts[rays] - origins, directions)
        along = np.where(usable, observed - np.where(usable, hits.distances, 0.0), plane[rays])
        out[rays] = along
    return out, np.abs(plane)


def miss_depths(
    model: ObjectModel,
    origins: FloatArray,
    directions: FloatArray,
    pose: Pose,
    probe_radius: float = 0.0,
    limit: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """How deep each missed ray's path runs inside the object posed at ``pose``.

    Parameters
    ----------
    model : ObjectModel
    origins, directions : ndarray, shape (m, 3)
        The missed rays, world frame; unit directions.
    pose : Pose
    probe_radius : float
        The fingertip's radius, metres: the ball's centre travels the ray, and the
        ball reaches as deep as the centre's depth plus the radius.
    limit : ndarray, shape (m,), optional
        How far along each ray its path goes at most, metres (on a table, where it
        comes down to it); the path beyond is not the ray's.

    Returns
    -------
    depth : ndarray, shape (m,)
        The largest depth along the path, metres: ``max(r - offset)`` over
        ``MISS_SAMPLES`` points between the path's first and last contact with the
        object, ``offset`` the centre's distance to the nearest surface sample,
        negative inside. Inside is decided by the ray's own crossings of the mesh
        (odd or even), not by the mesh's normals, which many meshes orient inward.
        0 where the ray misses the posed object.
    points : ndarray, shape (m, 3)
        The deepest point of each path, world frame (the origin for a ray that
        misses the object).
    normals : ndarray, shape (m, 3)
        The normal of the surface sample nearest that point, world frame; its sign
        is arbitrary.
    """
    m = len(origins)
    depth, points = np.zeros(m), origins.copy()
    normals = np.tile([0.0, 0.0, 1.0], (m, 1))
    if m == 0:
        return depth, points, normals
    hits = model.cast(origins, directions, pose, radius=probe_radius)
    if not np.any(hits.hit):
        return depth, points, normals
    reached = hits.hit if limit is None else hits.hit & (hits.distances <= limit)
    if not np.any(reached):
        return depth, points, normals
    rows = np.flatnonzero(reached)
    o, d = origins[rows], directions[rows]
    crossings = _crossings(model, o, d, pose)
    # From the ball's first contact (the point's first hit for r = 0) to the ray's last
    # crossing, or a ball's width past the first contact where the centre never enters.
    first = hits.distances[rows]
    last = np.maximum(np.max(np.where(np.isfinite(crossings), crossings, -np.inf), axis=1), first)
    last = last + 2.0 * probe_radius
    if limit is not None:
        last = np.minimum(last, limit[rows])
    step = (last - first) / (MISS_SAMPLES - 1)
    along = first[:, None] + np.arange(MISS_SAMPLES)[None, :] * step[:, None]
    penetration, index = _penetration(model, o, d, along, crossings, pose, probe_radius)
    # Once more, finely, about the deepest sample: the depth peaks sharply where a path
    # passes close to the middle of a body.
    best = along[np.arange(len(rows)), np.argmax(penetration, axis=1)]
    along = best[:, None] + np.linspace(-1.0, 1.0, MISS_SAMPLES)[None, :] * step[:, None]
    penetration, index = _penetration(model, o, d, along, crossings, pose, probe_radius)
    deepest = np.argmax(penetration, axis=1)
    pick = np.arange(len(rows))
    depth[rows] = np.maximum(penetration[pick, deepest], 0.0)
    points[rows] = o + along[pick, deepest, None] * d
    normals[rows] = model.point_tree.normals[index[pick, deepest]] @ pose.rotation.T
    return depth, points, normals


def _penetration(
    model: ObjectModel,
    origins: FloatArray,
    directions: FloatArray,
    along: FloatArray,
    crossings: FloatArray,
    pose: Pose,
    probe_radius: float,
) -> tuple[FloatArray, NDArray[np.int64]]:
    """How far the ball reaches into the object at distances ``along`` (m, k) of each path, and the
    nearest surface sample of each point."""
    path = origins[:, None, :] + along[..., None] * directions[:, None, :]
    local = pose.inverse_apply(path.reshape(-1, 3))
    tree = model.point_tree
    index, dist2 = kdtree.nearest(local, tree, np.full(len(local), -1, dtype=np.int64))
    # The nearest sample overstates the distance near the surface, its tangent plane far
    # inside: the smaller is close to the truth in both.
    plane = np.abs(np.einsum("ij,ij->i", local - tree.points[index], tree.normals[index]))
    distance = np.minimum(np.sqrt(dist2), plane).reshape(along.shape)
    inside = np.count_nonzero(crossings[:, None, :] < along[..., None], axis=2) % 2 == 1
    return probe_radius + np.where(inside, distance, -distance), index.reshape(along.shape)


def _crossings(model: ObjectModel, origins: FloatArray, directions: FloatArray, pose: Pose) -> FloatArray:
    """Every distance at which the point rays cross the posed mesh, shape (m, k), ``inf`` padded."""
    found: list[FloatArray] = []
    travelled = np.zeros(len(origins))
    live = np.arange(len(origins))
    o = origins
    for _ in range(MAX_CROSSINGS):
        hits = model.cast(o, directions[live], pose)
        if not np.any(hits.hit):
            break
        column = np.full(len(origins), np.inf)
        column[live[hits.hit]] = travelled[live[hits.hit]] + hits.distances[hits.hit]
        found.append(column)
        live = live[hits.hit]
        # Past the crossing by a hair, or the caster (single precision) finds it again.
        travelled[live] = column[live] + CROSSING_STEP
        o = origins[live] + travelled[live, None] * directions[live]
    return np.stack(found, axis=1) if found else np.full((len(origins), 1), np.inf)


def fit_test(
    model: ObjectModel,
    touches: Touches,
    pose: Pose,
    *,
    min_cos: float = 0.3,
    alpha: float = 1e-3,
    max_distance_sd: float = 5.0,
    probe_radius: float = 0.0,
    max_miss_depth_sd: float = 5.0,
    covariance: FloatArray | None = None,
    centre: FloatArray | None = None,
    outlier_probabilities: FloatArray | None = None,
    outlier_rate: float = 0.0,
    support_plane: SupportPlane | None = None,
    objective: tuple[float, int] | None = None,
) -> Fit:
    """Test whether the touches fit the mesh at ``pose``: a χ² test, a distance test, and the misses.

    Parameters
    ----------
    model : ObjectModel
    touches : Touches
    pose : Pose
        The estimate (or, in a test, the truth).
    min_cos : float
        Grazing threshold of the ray residual (the likelihood's).
    alpha : float
        Significance of the χ² test: at the true pose and with the stated noise it
        fails this often.
    max_distance_sd : float
        Largest median distance of the contacts to the surface, in noise s.d.
    probe_radius : float
        The fingertip's radius, metres (0: a point probe), as in the likelihood.
    max_miss_depth_sd : float
        Largest depth of a missed ray's path inside the posed object
        (:func:`miss_depths`), in s.d. of that depth: ``sqrt(σ² + gᵀ Σ g)``, ``σ``
        the contacts' median noise and ``g = [(p - u) × n ; n]`` the deepest
        point's row under the estimate's covariance ``Σ``.
    covariance : ndarray, shape (6, 6), optional
        The estimate's covariance (centroid coordinates); without it only the noise counts.
    centre : ndarray, shape (3,), optional
        World position of the model's centroid at ``pose`` (required with ``covariance``).
    outlier_probabilities : ndarray, shape (n,), optional
        With the outlier model (``outlier_rate`` ε > 0): each contact's posterior of
        being false. The contacts more likely false than not leave the χ² and the
        distance tests (the sensor model is tested on the others), and their count
        ``k`` is itself tested: ``P(Binomial(n, ε) >= k) < alpha`` fails the fit,
        since more false contacts than ε allows means the model, not the contacts,
        is wrong.
    outlier_rate : float
    support_plane : SupportPlane, optional
        The table the object rests on: a missed ray's path ends where it comes down to it.
    objective : (float, int), optional
        The best pose's objective (nats) over the contacts not read as false, with the
        missed rays and the prior, and its degrees of freedom: it fails the test when
        ``P(χ²_dof ≥ 2 objective) < alpha`` (a better pose exists that the search did
        not find; the module's docstring).
    """
    # chi2.sf is this function behind scipy.stats' dispatch, which costs more than the test.
    from scipy.special import bdtrc, chdtrc

    r, distance = residuals(model, touches, pose, min_cos, probe_radius)
    problems = []
    true = np.ones(len(r), dtype=bool)
    if outlier_probabilities is not None and outlier_rate > 0:
        true = outlier_probabilities <= 0.5
        false = len(r) - int(np.count_nonzero(true))
        # P(Binomial(n, ε) >= k) is bdtrc(k - 1, n, ε).
        if false and float(bdtrc(false - 1, len(r), outlier_rate)) < alpha:
            problems.append(
                f"{false} of {len(r)} contacts read as false, more than an outlier rate of "
                f"{outlier_rate:g} explains"
            )
        if not np.any(true):
            true = np.ones(len(r), dtype=bool)
    z = r[true] / touches.noise[true]
    statistic = float(z @ z)
    dof = len(z)
    p_value = float(chdtrc(dof, statistic))
    median_sd = float(np.median(distance[true] / touches.noise[true]))
    if median_sd > max_distance_sd:
        problems.append(f"the contacts lie {median_sd:.3g} noise s.d. from the surface on median")
    if p_value < alpha:
        problems.append(
            f"their residuals fail the χ² test (χ² = {statistic:.4g} on {dof} contacts, p = {p_value:.2g})"
        )
    limit = (
        None
        if support_plane is None
        else support_plane.ray_distance(touches.miss_origins, touches.miss_directions, probe_radius)
    )
    depth, points, normals = miss_depths(
        model, touches.miss_origins, touches.miss_directions, pose, probe_radius, limit
    )
    inside, deepest = 0, float(depth.max()) if len(depth) else 0.0
    if deepest > 0:
        allowed = np.full(len(depth), float(np.median(touches.noise)) ** 2)
        if covariance is not None and centre is not None:
            g = information_rows(points, normals, centre)
            allowed = allowed + np.einsum("ij,jk,ik->i", g, covariance, g)
        over = depth / np.sqrt(allowed)
        inside = int(np.count_nonzero(over > max_miss_depth_sd))
        if inside:
            problems.append(
                f"{inside} missed ray{'s' if inside > 1 else ''} of {len(depth)} pass through the "
                f"estimated object, up to {1000 * deepest:.3g} mm inside ({float(over.max()):.3g} s.d.)"
            )
    others = len(problems)
    objective_nats, objective_dof, objective_p = 0.0, 0, 1.0
    if objective is not None:
        objective_nats, objective_dof = float(objective[0]), int(objective[1])
        objective_p = float(chdtrc(objective_dof, 2.0 * objective_nats)) if objective_dof else 1.0
        if objective_p < alpha:
            problems.append(
                f"the best pose found scores {objective_nats:.4g} nats, more than the true pose would "
                f"(p = {objective_p:.2g} on {objective_dof} degrees of freedom): "
                "a better pose is not found yet"
            )
    # Every other test passed: the contacts fit the mesh, and only the search fell short.
    headline = NOT_FOUND if others == 0 and len(problems) == 1 else NO_FIT
    reason = None if not problems else f"{headline} ({'; '.join(problems)})"
    return Fit(
        statistic,
        dof,
        p_value,
        median_sd if math.isfinite(median_sd) else math.inf,
        not problems,
        reason,
        inside,
        deepest,
        objective_nats,
        objective_dof,
        objective_p,
    )
