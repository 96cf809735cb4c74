"""NumPy references of the compiled kernels: written for clarity, compared with the kernels in the tests.

The package runs only the compiled kernels (numba is required); these references
are the independent computation the tests check them against.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from activetouch.estimation.information import information_rows
from activetouch.estimation.likelihood import Likelihood, NormalEquations
from activetouch.geometry import so3
from activetouch.objects import raycast
from activetouch.objects.model import ObjectModel
from activetouch.objects.sphere_cast import sphere_cast

FloatArray = NDArray[np.float64]


@dataclass
class Linearisation:
    """Objective and whitened residuals/Jacobians of a batch of hypotheses."""

    cost: FloatArray  # (H,) total objective, nats
    residual: FloatArray  # (H, n + 6) whitened residuals (0 where capped)
    jacobian: FloatArray  # (H, n + 6, 6)
    matches: NDArray[np.int64]  # (H, n) nearest sample point per contact (SciPy's order)
    gradient: FloatArray | None = None  # (H, 6) what b has beyond J^T r (the outliers' 1/L)


@functools.cache
def scipy_tree(model: ObjectModel) -> cKDTree:
    """SciPy's k-d tree over the model's surface sample: the independent reference of the compiled one."""
    return cKDTree(model.surface_points)


def _surface(like: Likelihood, local: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """Tangent plane of the nearest sample point (SciPy's k-d tree): offsets, normals, indices."""
    model = like.model
    _, index = scipy_tree(model).query(local)
    points, normals = model.surface_points[index], model.surface_normals[index]
    offset = np.einsum("ij,ij->i", local - points, normals)
    return offset, normals, np.asarray(index, dtype=np.int64)


def _rays(like: Likelihood, rot: FloatArray, trans: FloatArray, u: FloatArray) -> tuple:
    """Ray residuals of the touches and penalties of the missed rays, through trimesh's caster."""
    model, opts = like.model, like.opts
    count = u.shape[0]
    k = len(like.ray_index)
    intersector = raycast.make_intersector(model.mesh, model.ray_backend)
    triangles = model.vertices[model.faces]
    face_normals = model.face_normals
    origins = np.matmul(like.ray_origins[None] - trans[:, None], rot).reshape(-1, 3)
    directions = np.matmul(np.broadcast_to(like.ray_directions, (count, *like.ray_directions.shape)), rot)
    if like.probe_radius > 0:
        # The ball: the swept sphere's travel and the offset surface's normal (sweep.py,
        # tested against its own NumPy reference), as the kernel receives them.
        # The rays as the kernel's caller moves them (rays_in_frames): at an edge two triangles
        # touch at the same travel, and the same rays pick the same one for the normal term.
        moved_o, moved_d = raycast.rays_in_frames(
            rot, u, like.centroid, like.ray_origins, like.ray_directions
        )
        swept = sphere_cast(model.vertices, model.faces, moved_o, moved_d, like.probe_radius)
        hit = swept.hit.reshape(count, -1)
        hit_t = hit[:, :k]
        lam = np.where(hit_t, swept.distance.reshape(count, -1)[:, :k], 0.0)
        local_normal = np.where(hit_t[..., None], swept.normal.reshape(count, -1, 3)[:, :k], 0.0)
        normal = np.matmul(local_normal, np.swapaxes(rot, 1, 2))
        tri = np.where(hit_t, swept.triangle.reshape(count, -1)[:, :k], 0)
    else:
        hits = first_hits(intersector, triangles, face_normals, origins, directions.reshape(-1, 3))
        hit = hits.hit.reshape(count, -1)
        hit_t = hit[:, :k]
        lam = np.where(hit_t, hits.distances.reshape(count, -1)[:, :k], 0.0)
        tri = np.where(hit_t, hits.triangles.reshape(count, -1)[:, :k], 0)
        normal = np.matmul(face_normals[tri], np.swapaxes(rot, 1, 2))
    miss_penalty = opts.miss_penalty * np.count_nonzero(hit[:, k:], axis=1)
    d = like.ray_directions[:k]
    cos = np.einsum("hki,ki->hk", normal, d)
    usable = hit_t & (np.abs(cos) >= opts.min_cos)
    # A ball touching at the origin predicts its contact there at any angle, with no slope.
    at_start = hit_t & (lam == 0.0) if like.probe_radius > 0 else np.zeros_like(hit_t)
    usable |= at_start
    point = like.ray_origins[None, :k] + lam[..., None] * d
    safe_cos = np.where(usable & ~at_start, cos, 1.0)
    g = np.stack([information_rows(point[h], normal[h], u[h]) for h in range(count)]) / safe_cos[..., None]
    g = np.where(at_start[..., None], 0.0, g)
    # The normal term's prediction is the touched triangle's normal, for either probe.
    face = np.matmul(face_normals[tri], np.swapaxes(rot, 1, 2))
    return miss_penalty.astype(np.float64), like.lam_obs - lam, -g, usable, ~hit_t, face


def evaluate(like: Likelihood, rot: FloatArray, u: FloatArray, use_rays: bool) -> Linearisation:
    """The objective and its linearisation at hypotheses ``rot`` (H, 3, 3), ``u`` (H, 3), in NumPy."""
    opts, data = like.opts, like.data
    count, n = u.shape[0], len(data)
    trans = u - rot @ like.centroid
    residual = np.zeros((count, n))
    jac = np.zeros((count, n, 6))
    cost = np.zeros((count, n))
    extra = np.zeros(count)
    need = np.ones((count, n), dtype=bool)
    missed_contact = np.zeros((count, n), dtype=bool)
    inv_noise = like.inv_noise
    # Each contact's predicted normal (world, unoriented) and whether it came from a usable ray hit.
    predicted = np.zeros((count, n, 3))
    from_ray = np.zeros((count, n), dtype=bool)
    if use_rays and len(like.ray_origins):
        extra, ray_res, ray_jac, usable, missed, ray_normal = _rays(like, rot, trans, u)
        k = like.ray_index
        predicted[:, k] = ray_normal
        from_ray[:, k] = usable
        residual[:, k] = np.where(usable, ray_res, 0.0)
        jac[:, k] = np.where(usable[..., None], ray_jac, 0.0)
        cost[:, k] = np.where(usable, 0.5 * (ray_res * inv_noise[k]) ** 2, 0.0)
        need[:, k] = ~usable
        missed_contact[:, k] = missed
    matches = np.full((count, n), -1, dtype=np.int64)
    h, c = np.nonzero(need)
    if len(h):
        local = np.einsum("ki,kij->kj", data.contacts[c] - trans[h], rot[h])  # R^T (s - t)
        offset, normal_local, index = _surface(like, local)
        plane_offset = offset
        if like.probe_radius > 0:  # the ball's centre sits the radius off the surface
            offset = offset - np.where(offset >= 0, like.probe_radius, -like.probe_radius)
        matches[h, c] = index
        normal = np.einsum("kij,kj->ki", rot[h], normal_local)
        predicted[h, c] = normal
        closest = data.contacts[c] - plane_offset[:, None] * normal
        # r = n.(s - q); moving the surface by delta changes it by -[(q - u) x n; n].delta
        residual[h, c] = offset
        jac[h, c, :3] = -np.cross(closest - u[h], normal)
        jac[h, c, 3:] = -normal
        plane_cost = 0.5 * (offset * inv_noise[c]) ** 2
        cost[h, c] += plane_cost
        # A contact whose ray misses: the flat penalty, or (soft) its plane cost again, up to it.
        gone = missed_contact[h, c]
        soft = gone & bool(opts.soft_miss) & (plane_cost < opts.miss_penalty)
        cost[h, c] += np.where(soft, plane_cost, np.where(gone, opts.miss_penalty, 0.0))
        jac[h, c] *= np.where(soft, np.sqrt(2.0), 1.0)[:, None]
        residual[h, c] *= np.where(soft, np.sqrt(2.0), 1.0)
    # Measured normals: residual sqrt(κ) (n - m) with n the outward prediction, rows sqrt(κ) (-[n]x).
    measured, kappa = data.normal_terms()
    d_of = np.zeros((n, 3))
    d_of[like.ray_index] = like.ray_directions[: len(like.ray_index)]
    towards_ray = np.einsum("hni,ni->hn", predicted, d_of) > 0
    against_measured = np.einsum("hni,ni->hn", predicted, measured) < 0
    flip = np.where(from_ray, towards_ray, against_measured)
    outward = np.where(flip[..., None], -predicted, predicted)
    normal_res = np.sqrt(kappa)[None, :, None] * (outward - measured[None])
    normal_jac = np.zeros((count, n, 3, 6))
    normal_jac[..., :3] = -np.sqrt(kappa)[None, :, None, None] * so3.skew(outward)
    cost += 0.5 * np.einsum("hni,hni->hn", normal_res, normal_res)
    # False contacts: before a usable hit at distance lam, -log(exp(-c) + a), a = eps/(1-eps)
    # sigma sqrt(2 pi) / lam (over 2 kappa with a normal); the rows weighted by the inlier's posterior.
    early = from_ray & (residual < 0)
    inlier = np.ones((count, n))
    extra_gradient = np.zeros((count, 6))
    if opts.outlier_rate > 0 and np.any(early):
        sigma = 1.0 / inv_noise
        scale = opts.outlier_rate / (1 - opts.outlier_rate) * sigma * np.sqrt(2 * np.pi)
        scale = np.where(kappa > 0, scale / (2 * np.where(kappa > 0, kappa, 1.0)), scale)
        lam = np.zeros((count, n))
        lam[:, like.ray_index] = like.lam_obs[None] - residual[:, like.ray_index]
        a = scale[None] / np.maximum(lam, 0.01)
        with np.errstate(divide="ignore"):
            mixed = -np.logaddexp(-cost, np.log(np.where(early, a, 1.0)))
        inlier = np.where(early, np.exp(mixed - cost), 1.0)
        # The density 1/lam moves with the hit: d log a = jac / lam (jac = d r), weighted by 1 - inlier.
        moving = early & (lam > 0.01)
        weight = np.where(moving, (1 - inlier) / np.where(moving, lam, 1.0), 0.0)
        uncapped = mixed <= opts.cost_cap
        extra_gradient = -np.einsum("hn,hni->hi", np.where(uncapped, weight, 0.0), jac)
        cost = np.where(early, mixed, cost)
        root = np.sqrt(inlier)
        residual, jac = residual * root, jac * root[..., None]
        normal_res, normal_jac = normal_res * root[..., None], normal_jac * root[..., None, None]
    capped = cost > opts.cost_cap
    cost = np.minimum(cost, opts.cost_cap)
    w = np.where(capped, 0.0, inv_noise)
    residual = residual * w
    jac = jac * w[..., None]
    keep = np.where(capped, 0.0, 1.0)
    normal_res = (normal_res * keep[..., None]).reshape(count, -1)
    normal_jac = (normal_jac * keep[..., None, None]).reshape(count, -1, 6)
    prior_res, prior_jac = like.prior.residual(rot, trans, like.centroid)
    total = cost.sum(axis=1) + extra + 0.5 * np.einsum("hi,hi->h", prior_res, prior_res)
    return Linearisation(
        total,
        np.concatenate([residual, normal_res, prior_res], axis=1),
        np.concatenate([jac, normal_jac, prior_jac], axis=1),
        matches,
        extra_gradient,
    )


def normal_equations(lin: Linearisation) -> NormalEquations:
    """``A = J^T J`` and ``b = J^T r`` of a linearisation."""
    a = np.einsum("hni,hnj->hij", lin.jacobian, lin.jacobian)
    b = np.einsum("hni,hn->hi", lin.jacobian, lin.residual)
    if lin.gradient is not None:
        b = b + lin.gradient
    return NormalEquations(lin.cost, a, b, lin.matches)


def lm_proposal(
    rot: FloatArray,
    u: FloatArray,
    a: FloatArray,
    b: FloatArray,
    damping: FloatArray,
    max_rotation_step: float,
    max_translation_step: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Damped, capped Gauss-Newton steps in NumPy: trial rotations, positions and step sizes."""
    diag = np.maximum(np.einsum("hii->hi", a), 1e-12)
    system = a + damping[:, None, None] * (diag[:, :, None] * np.eye(6))
    step = -np.linalg.solve(system, b[..., None])[..., 0]
    phi, du = step[:, :3], step[:, 3:]
    phi = phi * np.minimum(1.0, max_rotation_step / np.maximum(np.linalg.norm(phi, axis=1), 1e-300))[:, None]
    du = du * np.minimum(1.0, max_translation_step / np.maximum(np.linalg.norm(du, axis=1), 1e-300))[:, None]
    size = np.linalg.norm(phi, axis=1) + 100.0 * np.linalg.norm(du, axis=1)
    return so3.exp(phi) @ rot, u + du, size


def mass_within(
    z: FloatArray,
    root: FloatArray,
    mode_rot: FloatArray,
    mode_u: FloatArray,
    centroid: FloatArray,
    reported_rot: FloatArray,
    reported_t: FloatArray,
    tolerance_rotation: float,
    tolerance_translation: float,
    axis: FloatArray | None = None,
    revolution: bool = False,
) -> int:
    """The draws of a mode within the tolerance of a reported pose, batched in NumPy.

    With ``revolution`` each draw is spun about ``axis`` (object frame, through the
    centroid) by the angle that brings it nearest the reported rotation, found by a
    numeric search (a grid of 360 turns, then a bounded scalar minimisation), not by
    the kernel's closed form.
    """
    from scipy.optimize import minimize_scalar

    e = z @ root.T
    rot = so3.exp(e[:, :3]) @ mode_rot
    if revolution:
        assert axis is not None
        grid = np.linspace(0.0, 2.0 * np.pi, 360, endpoint=False)
        for k in range(len(rot)):

            def angle_at(theta: float, k: int = k) -> float:
                return float(so3.angle(reported_rot.T @ rot[k] @ so3.exp(theta * axis)))

            start = grid[int(np.argmin([angle_at(t) for t in grid]))]
            step = grid[1]
            best = minimize_scalar(
                angle_at, bounds=(start - step, start + step), method="bounded", options={"xatol": 1e-12}
            )
            rot[k] = rot[k] @ so3.exp(best.x * axis)
    trans = mode_u + e[:, 3:] - rot @ centroid
    inside = (so3.angle(rot @ reported_rot.T) < tolerance_rotation) & (
        np.linalg.norm(trans - reported_t, axis=1) < tolerance_translation
    )
    return int(np.count_nonzero(inside))


def rays_at_draws(
    e: FloatArray,
    rot: FloatArray,
    translation: FloatArray,
    centroid: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """World rays ``(B, 3)`` in the object frame of each pose drawn as ``e`` (S, 6), batched in NumPy."""
    draws = so3.exp(e[:, :3]) @ rot
    u = translation + rot @ centroid + e[:, 3:]
    trans = u - draws @ centroid
    local_o = np.matmul(origins[None] - trans[:, None], draws).reshape(-1, 3)
    local_d = np.matmul(np.broadcast_to(directions, (len(draws), *directions.shape)), draws).reshape(-1, 3)
    return local_o, local_d


def first_hits(
    intersector: object,
    triangles: FloatArray,
    normals: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
) -> raycast.RayHits:
    """First hits of unit-direction rays, in NumPy: the caster's triangles, then each one's plane."""
    n = origins.shape[0]
    tri = np.asarray(intersector.intersects_first(origins, directions), dtype=np.int64)  # type: ignore[attr-defined]
    hit = tri >= 0
    distances = np.full(n, np.inf)
    locations = np.full((n, 3), np.nan)
    nrm = normals[tri[hit]]
    denom = np.einsum("ij,ij->i", nrm, directions[hit])
    dist = np.einsum("ij,ij->i", nrm, triangles[tri[hit], 0] - origins[hit]) / denom
    distances[hit] = dist
    locations[hit] = origins[hit] + dist[:, None] * directions[hit]
    return raycast.RayHits(hit, locations, tri, distances)


def embree_rays(
    origins: FloatArray, directions: FloatArray, shift: FloatArray, scale: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The float32 rays handed to Embree, in NumPy, as trimesh's Embree intersector prepares them."""
    o = (origins.astype(np.float32).astype(np.float64) - shift) * scale
    d = directions.astype(np.float32)
    length = np.sqrt(np.dot(d * d, np.ones(3)))
    inverse = np.zeros_like(length)
    np.divide(1.0, length, out=inverse, where=length > 1e-12)
    return o.astype(np.float32), (d * inverse[:, None]).astype(np.float32)


def lm_accept(
    active: NDArray[np.int64],
    trial: dict[str, FloatArray],
    state: dict[str, FloatArray],
    schedule: tuple[float, float, float, float, int, float],
) -> NDArray[np.int64]:
    """The refinement's bookkeeping in NumPy, on dicts of arrays (in place); the next active indices."""
    down, up, lowest, highest, patience, settle = schedule
    better = trial["cost"] < state["cost"][active]
    moved = active[better]
    for key in ("rot", "u", "cost", "a", "b", "matches"):
        state[key][moved] = trial[key][better]
    state["last_step"][active] = trial["size"]
    state["rejected"][active] = np.where(better, 0, state["rejected"][active] + 1)
    damping = state["damping"][active]
    state["damping"][active] = np.clip(np.where(better, damping / down, damping * up), lowest, highest)
    if patience == 0:
        return np.arange(len(state["cost"]))
    return np.flatnonzero((state["rejected"] < patience) | (state["cost"] <= state["cost"].min() + settle))


def box_rays(
    bounds: FloatArray, margin: float, rotation: FloatArray, translation: FloatArray, count: int, rng: Any
) -> tuple[FloatArray, FloatArray]:
    """:func:`activetouch.planning.candidates.box_rays` in NumPy: faces drawn by area, inward normals."""
    lo, hi = bounds[0] - margin, bounds[1] + margin
    size = hi - lo
    areas = np.repeat([size[1] * size[2], size[0] * size[2], size[0] * size[1]], 2)
    cdf = np.cumsum(areas / areas.sum())
    cdf /= cdf[-1]
    face = np.searchsorted(cdf, rng.random(count), side="right")
    local = lo + rng.random((count, 3)) * size
    axis = face // 2
    positive = face % 2 == 1
    rows = np.arange(count)
    local[rows, axis] = np.where(positive, hi[axis], lo[axis])
    normal = np.zeros((count, 3))
    normal[rows, axis] = np.where(positive, -1.0, 1.0)
    return local @ rotation.T + translation, normal @ rotation.T


def ball_everywhere(
    vertices: FloatArray, faces: NDArray[np.int64], origins: FloatArray, directions: FloatArray, radius: float
) -> tuple[FloatArray, FloatArray]:
    """A swept ball's first contact by every feature of every triangle, no tree, no pruning:
    its travel ``λ`` (n,) (inf: none) and the touched point (n, 3) (NaN: none)."""
    tri = vertices[faces]  # (f, 3, 3)
    o, d = origins[:, None], directions[:, None]  # (n, 1, 3)
    candidates: list[FloatArray] = []
    points: list[FloatArray] = []
    # Faces: the plane moved by r towards the centre, its foot inside the triangle.
    a, b = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n = np.cross(a, b)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = np.einsum("nfi,fi->nf", o - tri[None, :, 0], n)
    dn = np.einsum("nfi,fi->nf", np.broadcast_to(d, (*h.shape, 3)), n)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(np.abs(h) <= radius, 0.0, (np.sign(h) * radius - h) / dn)
    lam = np.where((np.abs(h) > radius) & (dn * np.sign(h) >= 0), np.inf, lam)
    centre = o + np.where(np.isfinite(lam), lam, 0.0)[..., None] * d
    foot = centre - (h + np.where(np.isfinite(lam), lam, 0.0) * dn)[..., None] * n
    # Barycentric coordinates by least squares on the two edge vectors.
    m = np.stack([a, b], axis=2)  # (f, 3, 2)
    coef = np.einsum("fij,nfj->nfi", np.linalg.pinv(m), foot - tri[None, :, 0])
    inside = (coef[..., 0] >= -1e-12) & (coef[..., 1] >= -1e-12) & (coef.sum(axis=2) <= 1 + 1e-12)
    candidates.append(np.where(inside, lam, np.inf))
    points.append(foot)
    if radius > 0:
        for j in range(3):
            p, q = tri[:, j], tri[:, (j + 1) % 3]
            e = q - p
            ee = (e * e).sum(1)
            w = o - p[None]
            we = np.einsum("nfi,fi->nf", w, e) / ee
            de = np.einsum("ni,fi->nf", directions, e) / ee
            pp = w - we[..., None] * e
            qq = d - de[..., None] * e
            aa, bb = (qq * qq).sum(2), (pp * qq).sum(2)
            cc = (pp * pp).sum(2) - radius**2
            disc = bb * bb - aa * cc
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = np.where(cc <= 0, 0.0, (-bb - np.sqrt(np.maximum(disc, 0))) / aa)
            lam = np.where((cc > 0) & ((bb >= 0) | (disc < 0) | (aa <= 1e-300)), np.inf, lam)
            t = we + np.where(np.isfinite(lam), lam, 0.0) * de
            candidates.append(np.where((t >= 0) & (t <= 1), lam, np.inf))
            points.append(p[None] + t[..., None] * e)
            # The corner p: the quadratic |o + λ d - p|² = r².
            c2 = (w * w).sum(2) - radius**2
            b2 = np.einsum("nfi,ni->nf", w, directions)
            disc2 = b2 * b2 - c2
            lam = np.where(c2 <= 0, 0.0, -b2 - np.sqrt(np.maximum(disc2, 0)))
            candidates.append(np.where((c2 > 0) & ((b2 >= 0) | (disc2 < 0)), np.inf, lam))
            points.append(np.broadcast_to(p[None], w.shape))
    every = np.concatenate(candidates, axis=1)  # (n, f * features)
    where = np.concatenate(points, axis=1)
    first = np.argmin(every, axis=1)
    rows = np.arange(len(origins))
    lam = every[rows, first]
    return lam, np.where(np.isfinite(lam)[:, None], where[rows, first], np.nan)
