"""TIQF's compiled loop (numba): correspondences, the 4x4 update, until the step is small.

The TIQF loop with unknown correspondences runs up to 100 iterations of a nearest-
neighbour search and a 4x4 update; in NumPy each iteration pays ~300 µs of call
overhead, compiled it costs a few µs. ``tiqf_loop`` is the same algorithm as
:func:`activetouch.estimation.tiqf._run` (information form, "sample" or "plane"
correspondences); ``tests/unit/estimation/test_kernels.py`` checks that the two agree.
Compiled code is cached on disk (``cache=True``), so only the first run on a machine
compiles.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..geometry.quaternion import quaternion_matrix
from ..objects.kdtree import PointTree, nearest

__all__ = ["tiqf_loop"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@jit
def _correspond(
    scene: FloatArray,
    x: FloatArray,
    t: FloatArray,
    plane: bool,
    tree: PointTree,
    guess: IntArray,
) -> tuple[FloatArray, FloatArray]:
    rot = quaternion_matrix(x)
    local = (scene - t) @ rot
    index, dist2 = nearest(local, tree, guess)
    pts, normals = tree.points, tree.normals
    guess[:] = index
    matched = np.empty_like(local)
    dist = np.empty(local.shape[0])
    for a in range(local.shape[0]):
        k = index[a]
        if plane:
            n = normals[k]
            off = (
                (local[a, 0] - pts[k, 0]) * n[0]
                + (local[a, 1] - pts[k, 1]) * n[1]
                + (local[a, 2] - pts[k, 2]) * n[2]
            )
            for ax in range(3):
                matched[a, ax] = local[a, ax] - off * n[ax]
            dist[a] = abs(off)
        else:
            for ax in range(3):
                matched[a, ax] = pts[k, ax]
            dist[a] = np.sqrt(dist2[a])
    return matched, dist


@jit
def _inv4(a: FloatArray) -> FloatArray:
    """Inverse of a 4x4 matrix by Gauss-Jordan elimination with partial pivoting.

    LAPACK through numba costs microseconds of call overhead on a 4x4; this is the
    same elimination, inline.
    """
    m = a.copy()
    inv = np.eye(4)
    for col in range(4):
        pivot = col
        for r in range(col + 1, 4):
            if abs(m[r, col]) > abs(m[pivot, col]):
                pivot = r
        if pivot != col:
            for c in range(4):
                m[col, c], m[pivot, c] = m[pivot, c], m[col, c]
                inv[col, c], inv[pivot, c] = inv[pivot, c], inv[col, c]
        p = m[col, col]
        for c in range(4):
            m[col, c] /= p
            inv[col, c] /= p
        for r in range(4):
            if r != col:
                f = m[r, col]
                if f != 0.0:
                    for c in range(4):
                        m[r, c] -= f * m[col, c]
                        inv[r, c] -= f * inv[col, c]
    return inv


@jit
def tiqf_loop(
    scene: FloatArray,
    pair_i: IntArray,
    pair_j: IntArray,
    x0: FloatArray,
    t0: FloatArray,
    prior: FloatArray,
    rho: float,
    carried: bool,
    max_iterations: int,
    rotation_tol: float,
    translation_tol: float,
    plane: bool,
    tree: PointTree,
    pair_scale: FloatArray,
    objective_tol: float,
    stall_patience: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, int, bool, float]:
    """The TIQF loop of :func:`activetouch.estimation.tiqf._run`, information form, compiled.

    Returns x, t, cov, the model points matched in the last update, the contacts'
    distances to the surface at the final estimate, iterations, converged, and the
    last unnormalised state norm (not finite or below 1e-12: the update collapsed,
    and the returned state is the one before it).
    """
    n = scene.shape[0]
    m = pair_i.shape[0]
    scene_mean = np.zeros(3)
    for a in range(n):
        scene_mean += scene[a]
    scene_mean /= n
    ds = scene[pair_j] - scene[pair_i]
    x = x0.copy()
    t = t0.copy()
    cov = prior.copy()
    eye = np.eye(4)
    guess = np.full(n, -1, dtype=np.int64)
    matched, dist = _correspond(scene, x, t, plane, tree, guess)
    best_objective = np.mean(dist * dist)
    best_x, best_cov, best_t, best_matched = x.copy(), cov.copy(), t.copy(), matched.copy()
    stalled = 0
    converged = False
    last_norm = 1.0
    iteration = 0
    h = np.zeros((4, 4))
    for iteration in range(1, max_iterations + 1):
        base = cov if carried else prior
        mm = np.outer(x, x) + base
        noise = (rho / 4.0) * ((mm[0, 0] + mm[1, 1] + mm[2, 2] + mm[3, 3]) * eye - mm)
        weight = _inv4(noise)
        info = np.zeros((4, 4))
        for k in range(m):
            s = ds[k]
            o = matched[pair_j[k]] - matched[pair_i[k]]
            f = pair_scale[k]
            d0, d1, d2 = f * (s[0] - o[0]), f * (s[1] - o[1]), f * (s[2] - o[2])
            p0, p1, p2 = f * (s[0] + o[0]), f * (s[1] + o[1]), f * (s[2] + o[2])
            h[0, 0] = 0.0
            h[0, 1], h[0, 2], h[0, 3] = -d0, -d1, -d2
            h[1, 0], h[2, 0], h[3, 0] = d0, d1, d2
            h[1, 1], h[1, 2], h[1, 3] = 0.0, -p2, p1
            h[2, 1], h[2, 2], h[2, 3] = p2, 0.0, -p0
            h[3, 1], h[3, 2], h[3, 3] = -p1, p0, 0.0
            # info += h^T W h, spelled out: small matmuls allocate and dominate otherwise.
            # Each entry sums (h[u, r] W[u, v]) h[v, c] over u, then v; the four entries of
            # a row share the first product, formed once.
            for r in range(4):
                a0 = a1 = a2 = a3 = 0.0
                for u in range(4):
                    hu_r = h[u, r]
                    if hu_r != 0.0:
                        for v in range(4):
                            hw = hu_r * weight[u, v]
                            a0 += hw * h[v, 0]
                            a1 += hw * h[v, 1]
                            a2 += hw * h[v, 2]
                            a3 += hw * h[v, 3]
                info[r, 0] += a0
                info[r, 1] += a1
                info[r, 2] += a2
                info[r, 3] += a3
        prior_info = _inv4(base)
        prior_info = 0.5 * (prior_info + prior_info.T)
        post_info = prior_info + 0.5 * (info + info.T)
        post_cov = _inv4(post_info)
        post_cov = 0.5 * (post_cov + post_cov.T)
        x_new = post_cov @ (prior_info @ x)
        norm = np.sqrt(np.sum(x_new * x_new))
        last_norm = norm
        if not norm >= 1e-12 or not np.all(np.isfinite(post_cov)):
            return x, t, cov, matched, dist, iteration, False, norm
        x_new /= norm
        post_cov /= norm * norm
        if np.dot(x_new, x) < 0.0:
            x_new = -x_new
        rot = quaternion_matrix(x_new)
        model_mean = np.zeros(3)
        for a in range(n):
            model_mean += matched[a]
        model_mean /= n
        t_new = scene_mean - rot @ model_mean
        diff = np.sqrt(np.sum((x - x_new) ** 2))
        total = np.sqrt(np.sum((x + x_new) ** 2))
        step_rot = 4.0 * np.arctan2(min(diff, total), max(diff, total))
        step_trans = np.sqrt(np.sum((t_new - t) ** 2))
        x, cov, t = x_new, post_cov, t_new
        if step_rot < rotation_tol and step_trans < translation_tol:
            converged = True
            break
        matched, dist = _correspond(scene, x, t, plane, tree, guess)
        # The stall test of tiqf._run: the best state after stall_patience iterations without a new best.
        objective = np.mean(dist * dist)
        if objective < best_objective * (1.0 - objective_tol):
            best_objective = objective
            best_x, best_cov, best_t, best_matched = x.copy(), cov.copy(), t.copy(), matched.copy()
            stalled = 0
        else:
            stalled += 1
        if stalled >= stall_patience:
            x, cov, t, matched = best_x, best_cov, best_t, best_matched
            converged = True
            break
    _, dist = _correspond(scene, x, t, plane, tree, guess)
    return x, t, cov, matched, dist, iteration, converged, last_norm
