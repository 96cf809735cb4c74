"""The bank's compiled kernels (numba): the hypotheses' objective, their LM step, the confidence's count.

``bank_objective`` (the hypothesis objective and its normal equations),
``lm_proposal`` (its damped Gauss-Newton step) and ``lm_accept`` (the step's
acceptance and the damping schedule) have NumPy references in
``tests/reference.py``; the tests compare them, finite differences included.
Compiled code is cached on disk
(``cache=True``), so only the first run on a machine compiles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..geometry.so3 import exp_matrix, log_matrix, rotate, rotate_back
from ..objects.kdtree import PointTree, nearest_one

__all__ = [
    "CostOptions",
    "DampingSchedule",
    "LMState",
    "MeshData",
    "PriorData",
    "RayEvidence",
    "bank_objective",
    "lm_accept",
    "lm_proposal",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: A hypothesis step's size is radians plus this many times metres (1e-7 m counts like
#: 1e-5 rad): one number for the convergence test, small only when both parts are small.
STEP_METRE_WEIGHT = 100.0
#: The shortest ray an outlier is uniform over, metres: a contact at the ray's origin
#: must not make the outlier's density unbounded.
MIN_OUTLIER_LENGTH = 0.01


class RayEvidence(NamedTuple):
    """The touches as flat arrays for :func:`bank_objective`."""

    #: Contacts (n, 3), world frame, metres, and the inverse of their noise s.d. (n,).
    contacts: FloatArray
    inv_noise: FloatArray
    #: Index of each contact's ray in ``origins`` (n,); -1 for a contact without one.
    ray_of: IntArray
    #: Observed distance along each contact's ray, ``d . (s - o)`` (k,).
    lam_obs: FloatArray
    #: The k contact rays, then the missed rays: origins and unit directions (k + m, 3).
    origins: FloatArray
    directions: FloatArray
    n_touch_rays: int
    #: Measured outward unit normals (n, 3) and their concentration ``κ = 1 / s.d.²`` (n,);
    #: ``κ = 0`` for a contact without a normal.
    normals: FloatArray
    kappa: FloatArray
    #: The outlier mixture (all 0: off): each contact's ``ε/(1-ε) σ sqrt(2π)`` (times
    #: ``1/(2κ)`` with a normal) (n,).
    outlier_scale: FloatArray


class MeshData(NamedTuple):
    """The model as :func:`bank_objective` needs it (object frame)."""

    face_normals: FloatArray
    face_origins: FloatArray
    tree: PointTree
    centroid: FloatArray


class PriorData(NamedTuple):
    """The prior as :func:`bank_objective` needs it.

    A Gaussian (``orientation_known``): its pose and whitening ``L^-1``. An unknown
    orientation: the centroid's box (``centre``, ``half_extent``, ``wall``, metres)
    and the square roots ``floor`` (6,) of the moment-matched information that the
    normal equations carry where the cost is flat.
    """

    orientation_known: bool
    rotation: FloatArray
    translation: FloatArray
    whitening: FloatArray
    centre: FloatArray
    half_extent: FloatArray
    wall: FloatArray
    floor: FloatArray


class LMState(NamedTuple):
    """A bank's refinement state for :func:`lm_accept`, updated in place.

    Hypotheses ``rot`` (H, 3, 3), ``u`` (H, 3); their objective ``cost`` (H,),
    normal equations ``a`` (H, 6, 6), ``b`` (H, 6) and closest-point ``matches``
    (H, n); each one's damping, run of rejected steps and last step size (H,).
    """

    rot: FloatArray
    u: FloatArray
    cost: FloatArray
    a: FloatArray
    b: FloatArray
    matches: IntArray
    damping: FloatArray
    rejected: IntArray
    last_step: FloatArray


class DampingSchedule(NamedTuple):
    """Levenberg-Marquardt damping: divided by ``down`` after an accepted step, times ``up``
    after a rejected one, within ``[lowest, highest]``; and when a hypothesis settles
    (``patience`` rejections in a row, more than ``settle_nats`` above the best)."""

    down: float
    up: float
    lowest: float
    highest: float
    patience: int
    settle_nats: float


class CostOptions(NamedTuple):
    """The likelihood's thresholds: grazing ``|cos|``, the miss penalty and the cost cap (nats);
    the probe's radius (m, 0 for a point probe); and whether a contact whose ray misses a
    hypothesis pays the flat penalty or the soft one (``HypothesesOptions.soft_miss``)."""

    min_cos: float
    miss_penalty: float
    cost_cap: float
    probe_radius: float
    soft_miss: bool


@jit
def bank_objective(
    rot: FloatArray,
    u: FloatArray,
    tri: IntArray,
    ball_lam: FloatArray,
    ball_normal: FloatArray,
    use_rays: bool,
    matches: IntArray,
    evidence: RayEvidence,
    mesh: MeshData,
    prior: PriorData,
    costs: CostOptions,
    outliers: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The hypothesis objective and its Gauss-Newton normal equations, compiled.

    Per hypothesis ``h`` (``rot`` (H, 3, 3), ``u`` (H, 3)) the capped cost (nats),
    ``A = J^T J`` and ``b = J^T r`` of the whitened residuals, the computation of
    the NumPy reference ``tests/reference.py`` (the tests compare them). ``tri``
    (H, rays) holds the first triangle each of ``evidence``'s rays hits at each
    hypothesis (-1: none); ``use_rays=False`` scores every contact point-to-plane
    and ignores the missed rays; ``matches`` (H, n) seeds and receives the nearest
    sample point of each contact.

    A ball probe (``costs.probe_radius > 0``): ``ball_lam`` (H, rays) is the travel
    of the ball's centre to first contact and ``ball_normal`` (H, rays, 3) the
    offset surface's unit normal there (object frame), from
    :meth:`~activetouch.objects.model.ObjectModel.sweep`; the contact is the
    centre, so the point-to-plane residual is the centre's offset less the radius. A
    ball that touches at the ray's origin (travel 0) predicts its contact there at any
    angle, with no slope: that travel is used as it is.
    A point probe passes empty arrays and computes its hit from the triangle.

    The outlier mixture (``evidence.outlier_scale > 0``): a contact that lies before
    the predicted surface along its ray (a usable hit at distance ``L``) may also
    have stopped on something else, uniformly along the ray: its cost is
    ``-log(exp(-c) + scale / L)``, ``c`` the sensor model's, and its rows are
    weighted by the posterior probability that it is not an outlier (IRLS).
    ``outliers`` (H, n), or (0, 0) for none, receives the posterior probability
    that each contact is an outlier.
    """
    contacts, inv_noise, ray_of = evidence.contacts, evidence.inv_noise, evidence.ray_of
    lam_obs, ray_o, ray_d, n_touch_rays = (
        evidence.lam_obs,
        evidence.origins,
        evidence.directions,
        evidence.n_touch_rays,
    )
    face_normals, face_v0, tree, centroid = mesh.face_normals, mesh.face_origins, mesh.tree, mesh.centroid
    prior_rot, prior_t, whiten = prior.rotation, prior.translation, prior.whitening
    min_cos, miss_penalty, cost_cap = costs.min_cos, costs.miss_penalty, costs.cost_cap
    radius = costs.probe_radius
    count = u.shape[0]
    n = contacts.shape[0]
    k_all = ray_o.shape[0]
    cost = np.zeros(count)
    a_out = np.zeros((count, 6, 6))
    b_out = np.zeros((count, 6))
    stack = np.empty(128, dtype=np.int64)
    bounds = np.empty(128)
    jac = np.empty(6)
    rows = np.empty((3, 3))
    res = np.empty(3)
    for h in range(count):
        r_mat = rot[h]
        rc0, rc1, rc2 = rotate(r_mat, centroid[0], centroid[1], centroid[2])
        t0, t1, t2 = u[h, 0] - rc0, u[h, 1] - rc1, u[h, 2] - rc2
        u0, u1, u2 = u[h, 0], u[h, 1], u[h, 2]
        total = 0.0
        a = np.zeros((6, 6))
        b = np.zeros(6)
        if use_rays:  # missed rays that would hit this hypothesis
            for j in range(n_touch_rays, k_all):
                if tri[h, j] >= 0:
                    total += miss_penalty
        for i in range(n):
            s0, s1, s2 = contacts[i, 0], contacts[i, 1], contacts[i, 2]
            usable = False
            missed = False
            r = 0.0
            lam = 0.0
            j = ray_of[i]
            if use_rays and j >= 0:
                f = tri[h, j]
                if f >= 0 and radius > 0.0 and ball_lam[h, j] == 0.0:
                    # The ball already touches at the ray's origin: every pose that keeps it
                    # touching there predicts a contact at the origin, however deep, so the
                    # travel is exact and flat (no slope), whatever the angle of the normal.
                    usable = True
                    r = lam_obs[j]
                    for x in range(6):
                        jac[x] = 0.0
                elif f >= 0 and radius > 0.0:
                    # The ball: the offset surface's plane at the centre, whose travel is known.
                    bn = ball_normal[h, j]
                    n0, n1, n2 = rotate(r_mat, bn[0], bn[1], bn[2])
                    d0, d1, d2 = ray_d[j, 0], ray_d[j, 1], ray_d[j, 2]
                    cos = n0 * d0 + n1 * d1 + n2 * d2
                    if abs(cos) >= min_cos:
                        usable = True
                        lam = ball_lam[h, j]
                        r = lam_obs[j] - lam
                        p0 = ray_o[j, 0] + lam * d0 - u0
                        p1 = ray_o[j, 1] + lam * d1 - u1
                        p2 = ray_o[j, 2] + lam * d2 - u2
                        jac[0] = -(p1 * n2 - p2 * n1) / cos
                        jac[1] = -(p2 * n0 - p0 * n2) / cos
                        jac[2] = -(p0 * n1 - p1 * n0) / cos
                        jac[3] = -n0 / cos
                        jac[4] = -n1 / cos
                        jac[5] = -n2 / cos
                elif f >= 0:
                    fn = face_normals[f]
                    n0, n1, n2 = rotate(r_mat, fn[0], fn[1], fn[2])
                    d0, d1, d2 = ray_d[j, 0], ray_d[j, 1], ray_d[j, 2]
                    cos = n0 * d0 + n1 * d1 + n2 * d2
                    if abs(cos) >= min_cos:
                        usable = True
                        v = face_v0[f]
                        o0, o1, o2 = ray_o[j, 0], ray_o[j, 1], ray_o[j, 2]
                        v0, v1, v2 = rotate(r_mat, v[0], v[1], v[2])
                        w0, w1, w2 = v0 + t0 - o0, v1 + t1 - o1, v2 + t2 - o2
                        lam = (n0 * w0 + n1 * w1 + n2 * w2) / cos
                        r = lam_obs[j] - lam
                        p0 = o0 + lam * d0 - u0
                        p1 = o1 + lam * d1 - u1
                        p2 = o2 + lam * d2 - u2
                        # dlambda = [(p - u) x n ; n] . delta / cos, and r = lambda_obs - lambda.
                        jac[0] = -(p1 * n2 - p2 * n1) / cos
                        jac[1] = -(p2 * n0 - p0 * n2) / cos
                        jac[2] = -(p0 * n1 - p1 * n0) / cos
                        jac[3] = -n0 / cos
                        jac[4] = -n1 / cos
                        jac[5] = -n2 / cos
                else:
                    missed = True
            if not usable:
                # R^T (s - t), the contact in the object frame.
                e0, e1, e2 = s0 - t0, s1 - t1, s2 - t2
                l0, l1, l2 = rotate_back(r_mat, e0, e1, e2)
                idx, _ = nearest_one(l0, l1, l2, tree, matches[h, i], stack, bounds)
                matches[h, i] = idx
                nl = tree.normals[idx]
                pt = tree.points[idx]
                off = (l0 - pt[0]) * nl[0] + (l1 - pt[1]) * nl[1] + (l2 - pt[2]) * nl[2]
                n0, n1, n2 = rotate(r_mat, nl[0], nl[1], nl[2])
                q0, q1, q2 = s0 - off * n0 - u0, s1 - off * n1 - u1, s2 - off * n2 - u2
                r = off
                if radius > 0.0:  # the ball's centre lies the radius off the surface
                    r = off - radius if off >= 0.0 else off + radius
                jac[0] = -(q1 * n2 - q2 * n1)
                jac[1] = -(q2 * n0 - q0 * n2)
                jac[2] = -(q0 * n1 - q1 * n0)
                jac[3] = -n0
                jac[4] = -n1
                jac[5] = -n2
            w = inv_noise[i]
            c_i = 0.5 * (r * w) ** 2
            # The row's weight: 2 where a soft miss doubles its point-to-plane cost.
            row = 1.0
            if missed:
                if costs.soft_miss and c_i < miss_penalty:
                    # The ray passes the posed surface about as far off as its contact lies
                    # from it: the miss costs that distance's ½ (d / σ)², with its slope.
                    c_i += c_i
                    row = 2.0
                else:
                    c_i += miss_penalty
            kappa = evidence.kappa[i]
            if kappa > 0.0:
                # The measured normal (von Mises-Fisher, 0.5 κ |n - m|² = κ (1 - n.m) for unit
                # vectors): the predicted outward normal faces the ray's origin, or without a
                # usable hit agrees in sign with the measured one.
                m0, m1, m2 = evidence.normals[i, 0], evidence.normals[i, 1], evidence.normals[i, 2]
                if usable:
                    # The touched triangle's normal, for the ball too: constant over the face, so
                    # that its rows are exact (a ball's own normal turns as it rolls over an edge).
                    fn = face_normals[tri[h, j]]
                    n0, n1, n2 = rotate(r_mat, fn[0], fn[1], fn[2])
                    flip = n0 * ray_d[j, 0] + n1 * ray_d[j, 1] + n2 * ray_d[j, 2] > 0.0
                else:
                    flip = n0 * m0 + n1 * m1 + n2 * m2 < 0.0
                if flip:
                    n0, n1, n2 = -n0, -n1, -n2
                e0, e1, e2 = n0 - m0, n1 - m1, n2 - m2
                c_i += 0.5 * kappa * (e0 * e0 + e1 * e1 + e2 * e2)
            inlier = 1.0
            early = 0.0
            scale = evidence.outlier_scale[i]
            if scale > 0.0 and usable and r < 0.0:
                # Stopped early on something else, uniformly along the ray up to the surface:
                # -log(exp(-c) + scale / L) by log-sum-exp, and the inlier's posterior. Only
                # before a usable hit: the pre-fit's point-to-plane pull, and a contact whose
                # ray misses the hypothesis, keep the sensor model's wide basin.
                log_a = np.log(scale / max(lam, MIN_OUTLIER_LENGTH))
                top = max(-c_i, log_a)
                mixed = -(top + np.log(np.exp(-c_i - top) + np.exp(log_a - top)))
                inlier = np.exp(mixed - c_i)
                c_i = mixed
                if lam > MIN_OUTLIER_LENGTH:
                    # The uniform's density 1/L moves with the hit: d log(1/L) = -dλ/λ = jac/λ,
                    # which the gradient of -log(exp(-c) + a) takes with the outlier's weight.
                    early = (1.0 - inlier) / lam
            if outliers.shape[0] > 0:
                outliers[h, i] = 1.0 - inlier
            if c_i > cost_cap:
                total += cost_cap
                continue
            total += c_i
            if inlier == 1.0 and row == 1.0:
                for x in range(6):
                    b[x] += jac[x] * w * r * w
                    for y in range(6):
                        a[x, y] += jac[x] * jac[y] * w * w
            elif inlier == 1.0:
                w2 = w * w * row
                for x in range(6):
                    b[x] += jac[x] * r * w2
                    for y in range(6):
                        a[x, y] += jac[x] * jac[y] * w2
            else:
                w2 = w * w * inlier
                kappa = kappa * inlier
                for x in range(6):
                    b[x] += jac[x] * r * w2 - early * jac[x]
                    for y in range(6):
                        a[x, y] += jac[x] * jac[y] * w2
            if kappa > 0.0:
                # d n / d phi = -[n]x: residual sqrt(κ) (n - m), rows sqrt(κ) (-[n]x), no translation part.
                rows[0, 0], rows[0, 1], rows[0, 2] = 0.0, n2, -n1
                rows[1, 0], rows[1, 1], rows[1, 2] = -n2, 0.0, n0
                rows[2, 0], rows[2, 1], rows[2, 2] = n1, -n0, 0.0
                res[0], res[1], res[2] = e0, e1, e2
                for k in range(3):
                    for x in range(3):
                        b[x] += rows[k, x] * res[k] * kappa
                        for y in range(3):
                            a[x, y] += rows[k, x] * rows[k, y] * kappa
        if prior.orientation_known:
            total = _gaussian_prior(total, r_mat, t0, t1, t2, rc0, rc1, rc2, prior_rot, prior_t, whiten, a, b)
        else:
            total = _box_prior(total, u0, u1, u2, prior, a, b)
        cost[h] = total
        a_out[h] = a
        b_out[h] = b
    return cost, a_out, b_out


@jit
def _gaussian_prior(
    total: float,
    r_mat: FloatArray,
    t0: float,
    t1: float,
    t2: float,
    rc0: float,
    rc1: float,
    rc2: float,
    prior_rot: FloatArray,
    prior_t: FloatArray,
    whiten: FloatArray,
    a: FloatArray,
    b: FloatArray,
) -> float:
    """``total`` plus the Gaussian prior's cost (nats); its normal equations are added into ``a``, ``b``."""
    # e = (log(R R0^T), t - t0), de/ddelta = [[Jl^-1(e_rot), 0], [[R c]_x, I]].
    rel = np.empty((3, 3))
    for x in range(3):
        for y in range(3):
            rel[x, y] = (
                r_mat[x, 0] * prior_rot[y, 0] + r_mat[x, 1] * prior_rot[y, 1] + r_mat[x, 2] * prior_rot[y, 2]
            )
    e_rot = log_matrix(rel)
    theta = np.sqrt(e_rot[0] ** 2 + e_rot[1] ** 2 + e_rot[2] ** 2)
    kx = np.zeros((3, 3))
    kx[0, 1], kx[0, 2] = -e_rot[2], e_rot[1]
    kx[1, 0], kx[1, 2] = e_rot[2], -e_rot[0]
    kx[2, 0], kx[2, 1] = -e_rot[1], e_rot[0]
    if theta < 1e-4:
        coef = 1.0 / 12.0
    else:
        coef = (1.0 - 0.5 * theta * np.sin(theta) / (1.0 - np.cos(theta))) / (theta * theta)
    # Small products spelled out: numba's @ goes through BLAS, microseconds a call.
    jp = np.zeros((6, 6))
    for x in range(3):
        for y in range(3):
            k2 = kx[x, 0] * kx[0, y] + kx[x, 1] * kx[1, y] + kx[x, 2] * kx[2, y]
            jp[x, y] = (1.0 if x == y else 0.0) - 0.5 * kx[x, y] + coef * k2
    jp[3, 1], jp[3, 2] = -rc2, rc1
    jp[4, 0], jp[4, 2] = rc2, -rc0
    jp[5, 0], jp[5, 1] = -rc1, rc0
    jp[3, 3] = jp[4, 4] = jp[5, 5] = 1.0
    e = np.empty(6)
    e[:3] = e_rot
    e[3], e[4], e[5] = t0 - prior_t[0], t1 - prior_t[1], t2 - prior_t[2]
    we = np.zeros(6)
    wj = np.zeros((6, 6))
    for x in range(6):
        for z in range(6):
            we[x] += whiten[x, z] * e[z]
            for y in range(6):
                wj[x, y] += whiten[x, z] * jp[z, y]
    for x in range(6):
        total += 0.5 * we[x] * we[x]
        for z in range(6):
            b[x] += wj[z, x] * we[z]
            for y in range(6):
                a[x, y] += wj[z, x] * wj[z, y]
    return total


@jit
def _box_prior(
    total: float, u0: float, u1: float, u2: float, prior: PriorData, a: FloatArray, b: FloatArray
) -> float:
    """``total`` plus the unknown-orientation prior's cost (nats), its normal equations into ``a``, ``b``.

    Flat in the rotation and inside the box, a Gaussian wall beyond it; where flat,
    ``a`` gets the moment-matched information (``PosePrior.residual``, the reference).
    """
    for x in range(3):
        a[x, x] += prior.floor[x] * prior.floor[x]
    pos = (u0, u1, u2)
    for x in range(3):
        d = pos[x] - prior.centre[x]
        excess = abs(d) - prior.half_extent[x]
        if excess > 0.0:
            inv = 1.0 / prior.wall[x]
            r = (excess if d > 0.0 else -excess) * inv
            total += 0.5 * r * r
            b[3 + x] += inv * r
            a[3 + x, 3 + x] += inv * inv
        else:
            a[3 + x, 3 + x] += prior.floor[3 + x] * prior.floor[3 + x]
    return total


@jit
def lm_proposal(
    rot: FloatArray,
    u: FloatArray,
    a: FloatArray,
    b: FloatArray,
    damping: FloatArray,
    max_rotation: float,
    max_translation: float,
) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
    """Damped Gauss-Newton steps of a batch of hypotheses, capped, applied on the left.

    The same computation as ``tests/reference.lm_proposal`` in NumPy (its reference):
    solve ``(A + damping diag(A)) delta = -b``, scale the rotation and translation
    parts down to their caps, ``R <- exp([phi]_x) R``, ``u <- u + du``. Returns the
    trial rotations and positions, each step's size (radians plus 100 times metres)
    and whether every system was solvable.
    """
    count = u.shape[0]
    out_rot = np.empty_like(rot)
    out_u = np.empty_like(u)
    size = np.empty(count)
    ok = True
    m = np.empty((6, 7))
    for h in range(count):
        for x in range(6):
            for y in range(6):
                m[x, y] = a[h, x, y]
            m[x, x] += damping[h] * max(a[h, x, x], 1e-12)
            m[x, 6] = -b[h, x]
        # Gaussian elimination with partial pivoting on the augmented 6x7 system.
        for col in range(6):
            pivot = col
            for r in range(col + 1, 6):
                if abs(m[r, col]) > abs(m[pivot, col]):
                    pivot = r
            if m[pivot, col] == 0.0:
                ok = False
                break
            if pivot != col:
                for c in range(7):
                    m[col, c], m[pivot, c] = m[pivot, c], m[col, c]
            for r in range(col + 1, 6):
                f = m[r, col] / m[col, col]
                for c in range(col, 7):
                    m[r, c] -= f * m[col, c]
        step = np.zeros(6)
        for x in range(5, -1, -1):
            acc = m[x, 6]
            for y in range(x + 1, 6):
                acc -= m[x, y] * step[y]
            step[x] = acc / m[x, x]
        nr = np.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
        nt = np.sqrt(step[3] ** 2 + step[4] ** 2 + step[5] ** 2)
        sr = min(1.0, max_rotation / max(nr, 1e-300))
        st = min(1.0, max_translation / max(nt, 1e-300))
        p0, p1, p2 = step[0] * sr, step[1] * sr, step[2] * sr
        size[h] = nr * sr + STEP_METRE_WEIGHT * nt * st
        for x in range(3):
            out_u[h, x] = u[h, x] + step[3 + x] * st
        e = exp_matrix(p0, p1, p2)
        for x in range(3):
            for y in range(3):
                out_rot[h, x, y] = e[x, 0] * rot[h, 0, y] + e[x, 1] * rot[h, 1, y] + e[x, 2] * rot[h, 2, y]
    return out_rot, out_u, size, ok


@jit
def lm_accept(
    active: IntArray,
    trial_rot: FloatArray,
    trial_u: FloatArray,
    trial_cost: FloatArray,
    trial_a: FloatArray,
    trial_b: FloatArray,
    trial_matches: IntArray,
    size: FloatArray,
    state: LMState,
    schedule: DampingSchedule,
) -> tuple[IntArray, bool]:
    """One Levenberg-Marquardt bookkeeping step, in place: accept the trials that lower the objective.

    The trials (``trial_*``, one per index in ``active``) replace their hypotheses
    where their cost is lower; each active hypothesis' damping is divided by
    ``schedule.down`` after an acceptance, multiplied by ``schedule.up`` after a
    rejection, and clipped to ``[schedule.lowest, schedule.highest]``; its run of
    rejections and last step size are recorded. Returns the hypotheses active in the
    next step (fewer than ``schedule.patience`` rejections in a row, or within
    ``schedule.settle_nats`` of the best; all when ``patience`` is 0) and whether
    every objective is finite.
    """
    cost = state.cost
    for k in range(active.shape[0]):
        h = active[k]
        state.last_step[h] = size[k]
        if trial_cost[k] < cost[h]:
            state.rot[h] = trial_rot[k]
            state.u[h] = trial_u[k]
            cost[h] = trial_cost[k]
            state.a[h] = trial_a[k]
            state.b[h] = trial_b[k]
            state.matches[h] = trial_matches[k]
            state.rejected[h] = 0
            damping = state.damping[h] / schedule.down
        else:
            state.rejected[h] += 1
            damping = state.damping[h] * schedule.up
        state.damping[h] = min(max(damping, schedule.lowest), schedule.highest)
    finite = True
    best = np.inf
    for h in range(cost.shape[0]):
        if not np.isfinite(cost[h]):
            finite = False
        best = min(best, cost[h])
    if schedule.patience == 0:
        return np.arange(cost.shape[0]), finite
    limit = best + schedule.settle_nats
    keep = np.empty(cost.shape[0], dtype=np.int64)
    count = 0
    for h in range(cost.shape[0]):
        if state.rejected[h] < schedule.patience or cost[h] <= limit:
            keep[count] = h
            count += 1
    return keep[:count], finite
