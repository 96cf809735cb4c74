"""Compiled kernels for the registration loop (numba), with a reported fallback.

The TIQF loop with unknown correspondences runs up to 100 iterations of a nearest-
neighbour search and a 4x4 update; in NumPy each iteration pays ~300 µs of call
overhead, compiled it costs a few µs. The compiled loop is the same algorithm as
:func:`activetouch.tiqf._run` (information form, "sample" or "plane"
correspondences); ``tests/test_accel.py`` checks that the two agree.

Without numba everything still works through NumPy and SciPy's k-d tree, and the
first registration says so once with a :class:`PerformanceWarning`. Compiled code is
cached on disk (``cache=True``), so only the first run on a machine compiles.
"""

from __future__ import annotations

import importlib.util
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["HAVE_NUMBA", "PerformanceWarning", "PointTree", "acceleration", "build_tree"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
F = TypeVar("F", bound=Callable[..., Any])

HAVE_NUMBA = importlib.util.find_spec("numba") is not None


class PerformanceWarning(UserWarning):
    """An optional accelerator is missing and a slower path is used."""


def acceleration() -> str:
    """Which implementation runs the registration loop: ``"numba X.Y"`` or ``"numpy"``."""
    if not HAVE_NUMBA:
        return "numpy"
    import numba

    return f"numba {numba.__version__}"


_warned = False


def warn_fallback() -> None:
    """Say once per process that the NumPy path is in use."""
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(
            "numba is not installed: TIQF registration runs in NumPy, about 20 times slower. "
            "Run 'pip install numba' to speed it up.",
            PerformanceWarning,
            stacklevel=3,
        )


def _jit(fn: F) -> F:
    if not HAVE_NUMBA:
        return fn
    import numba

    return cast(F, numba.njit(cache=True, nogil=True)(fn))


@dataclass(frozen=True)
class PointTree:
    """A static k-d tree over surface sample points, as flat arrays for compiled search.

    Attributes
    ----------
    lo, hi : ndarray, shape (nodes, 3)
        Bounding box of each node's points.
    left, right : ndarray of int, shape (nodes,)
        Children of an inner node; -1 for leaves.
    start, stop : ndarray of int, shape (nodes,)
        A node's points are ``points[start:stop]``.
    order : ndarray of int, shape (n,)
        Indices into the sample, in tree order.
    points, normals : ndarray, shape (n, 3)
        ``sample[order]`` and the unit surface normals there, contiguous.
    """

    lo: FloatArray
    hi: FloatArray
    left: IntArray
    right: IntArray
    start: IntArray
    stop: IntArray
    order: IntArray
    points: FloatArray
    normals: FloatArray


def build_tree(points: FloatArray, normals: FloatArray, leaf_size: int = 12) -> PointTree:
    """Median-split k-d tree over ``points`` (n, 3), splitting the widest axis."""
    order = np.arange(len(points), dtype=np.int64)
    lo: list[FloatArray] = []
    hi: list[FloatArray] = []
    left: list[int] = []
    right: list[int] = []
    start: list[int] = []
    stop: list[int] = []
    stack = [(0, len(points), -1, 0)]
    while stack:
        begin, end, parent, side = stack.pop()
        node = len(lo)
        chunk = points[order[begin:end]]
        lo.append(chunk.min(axis=0))
        hi.append(chunk.max(axis=0))
        left.append(-1)
        right.append(-1)
        start.append(begin)
        stop.append(end)
        if parent >= 0:
            (left if side == 0 else right)[parent] = node
        if end - begin > leaf_size:
            axis = int(np.argmax(hi[node] - lo[node]))
            mid = (end - begin) // 2
            part = np.argpartition(chunk[:, axis], mid)
            order[begin:end] = order[begin:end][part]
            stack.append((begin + mid, end, node, 1))
            stack.append((begin, begin + mid, node, 0))
    return PointTree(
        np.array(lo),
        np.array(hi),
        np.array(left, dtype=np.int64),
        np.array(right, dtype=np.int64),
        np.array(start, dtype=np.int64),
        np.array(stop, dtype=np.int64),
        order,
        np.ascontiguousarray(points[order]),
        np.ascontiguousarray(normals[order]),
    )


@_jit
def _box_dist2(q0: float, q1: float, q2: float, lo: FloatArray, hi: FloatArray, node: int) -> float:
    d = 0.0
    v = lo[node, 0] - q0
    if v > 0.0:
        d += v * v
    v = q0 - hi[node, 0]
    if v > 0.0:
        d += v * v
    v = lo[node, 1] - q1
    if v > 0.0:
        d += v * v
    v = q1 - hi[node, 1]
    if v > 0.0:
        d += v * v
    v = lo[node, 2] - q2
    if v > 0.0:
        d += v * v
    v = q2 - hi[node, 2]
    if v > 0.0:
        d += v * v
    return d


@_jit
def nearest(
    queries: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    left: IntArray,
    right: IntArray,
    start: IntArray,
    stop: IntArray,
    pts: FloatArray,
    guess: IntArray,
) -> tuple[IntArray, FloatArray]:
    """Exact nearest tree point of each query: index into ``pts`` and squared distance.

    Depth-first, nearer child first, pruning nodes whose box is farther than the
    best point found so far. ``guess`` (index per query, or -1) seeds the best
    distance: the previous iteration's match prunes most of the tree at once.
    """
    n = queries.shape[0]
    index = np.empty(n, dtype=np.int64)
    dist2 = np.empty(n)
    stack = np.empty(128, dtype=np.int64)
    for a in range(n):
        q0, q1, q2 = queries[a, 0], queries[a, 1], queries[a, 2]
        best = np.inf
        best_i = -1
        g = guess[a]
        if g >= 0:
            best = (pts[g, 0] - q0) ** 2 + (pts[g, 1] - q1) ** 2 + (pts[g, 2] - q2) ** 2
            best_i = g
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            if _box_dist2(q0, q1, q2, lo, hi, node) > best:
                continue
            if left[node] < 0:
                for k in range(start[node], stop[node]):
                    d = (pts[k, 0] - q0) ** 2 + (pts[k, 1] - q1) ** 2 + (pts[k, 2] - q2) ** 2
                    if d < best or (d == best and k < best_i):
                        best = d
                        best_i = k
                continue
            dl = _box_dist2(q0, q1, q2, lo, hi, left[node])
            dr = _box_dist2(q0, q1, q2, lo, hi, right[node])
            # Push the farther child first so the nearer one is searched first.
            if dl < dr:
                stack[top] = right[node]
                stack[top + 1] = left[node]
            else:
                stack[top] = left[node]
                stack[top + 1] = right[node]
            top += 2
        index[a] = best_i
        dist2[a] = best
    return index, dist2


@_jit
def _rotation(q: FloatArray) -> FloatArray:
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@_jit
def _correspond(
    scene: FloatArray,
    x: FloatArray,
    t: FloatArray,
    plane: bool,
    lo: FloatArray,
    hi: FloatArray,
    left: IntArray,
    right: IntArray,
    start: IntArray,
    stop: IntArray,
    pts: FloatArray,
    normals: FloatArray,
    guess: IntArray,
) -> tuple[FloatArray, FloatArray]:
    rot = _rotation(x)
    local = (scene - t) @ rot
    index, dist2 = nearest(local, lo, hi, left, right, start, stop, pts, guess)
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


@_jit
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


@_jit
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
    lo: FloatArray,
    hi: FloatArray,
    left: IntArray,
    right: IntArray,
    start: IntArray,
    stop: IntArray,
    pts: FloatArray,
    normals: FloatArray,
    pair_scale: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, int, bool, float]:
    """The TIQF loop of :func:`activetouch.tiqf._run`, information form, compiled.

    Returns x, t, cov, the model points matched in the last update, the contacts'
    distances to the surface at the final estimate, iterations, converged, and the
    last unnormalised state norm (below 1e-12 means the update collapsed).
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
    matched, dist = _correspond(scene, x, t, plane, lo, hi, left, right, start, stop, pts, normals, guess)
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
            for r in range(4):
                for c in range(4):
                    acc = 0.0
                    for u in range(4):
                        hu_r = h[u, r]
                        if hu_r != 0.0:
                            for v in range(4):
                                acc += hu_r * weight[u, v] * h[v, c]
                    info[r, c] += acc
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
        rot = _rotation(x_new)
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
        matched, dist = _correspond(scene, x, t, plane, lo, hi, left, right, start, stop, pts, normals, guess)
    _, dist = _correspond(scene, x, t, plane, lo, hi, left, right, start, stop, pts, normals, guess)
    return x, t, cov, matched, dist, iteration, converged, last_norm
