"""A static k-d tree over a surface sample, as flat arrays, with an exact compiled search.

The estimators' closest-point searches run inside compiled loops, where SciPy's
tree cannot be called; this tree is built once per model in NumPy and searched in
numba (``nearest``). ``tests/test_kdtree.py`` checks it against SciPy's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit

__all__ = ["PointTree", "build_tree", "nearest", "nearest_one"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class PointTree(NamedTuple):
    """A static k-d tree over surface sample points, as flat arrays for compiled search.

    A named tuple, so that compiled kernels take it as one argument.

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


@jit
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


@jit
def nearest_one(
    q0: float, q1: float, q2: float, tree: PointTree, g: int, stack: IntArray, bounds: FloatArray
) -> tuple[int, float]:
    """Exact nearest tree point of one query, seeded with the guess ``g`` (or -1).

    ``stack`` (int) and ``bounds`` (float) are scratch space of at least the tree's
    depth: the nodes left to search and their boxes' squared distances.
    """
    lo, hi, left, right, start, stop, pts = (
        tree.lo,
        tree.hi,
        tree.left,
        tree.right,
        tree.start,
        tree.stop,
        tree.points,
    )
    best = np.inf
    best_i = -1
    if g >= 0:
        best = (pts[g, 0] - q0) ** 2 + (pts[g, 1] - q1) ** 2 + (pts[g, 2] - q2) ** 2
        best_i = g
    stack[0] = 0
    bounds[0] = _box_dist2(q0, q1, q2, lo, hi, 0)
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        # A box's distance is kept with it: the best may have shrunk since it was pushed.
        if bounds[top] > best:
            continue
        # Down the nearer child, leaving the farther one for later unless it is out of reach.
        while left[node] >= 0:
            dl = _box_dist2(q0, q1, q2, lo, hi, left[node])
            dr = _box_dist2(q0, q1, q2, lo, hi, right[node])
            if dl < dr:
                near, far, d_near, d_far = left[node], right[node], dl, dr
            else:
                near, far, d_near, d_far = right[node], left[node], dr, dl
            if d_far <= best:
                stack[top] = far
                bounds[top] = d_far
                top += 1
            if d_near > best:
                node = -1
                break
            node = near
        if node < 0:
            continue
        for k in range(start[node], stop[node]):
            d = (pts[k, 0] - q0) ** 2 + (pts[k, 1] - q1) ** 2 + (pts[k, 2] - q2) ** 2
            # Ties go to the lower tree index, whatever order the leaves are visited in.
            if d < best or (d == best and k < best_i):
                best = d
                best_i = k
    return best_i, best


@jit
def nearest(queries: FloatArray, tree: PointTree, guess: IntArray) -> tuple[IntArray, FloatArray]:
    """Exact nearest tree point of each query: index into ``pts`` and squared distance.

    Depth-first, nearer child first, pruning nodes whose box is farther than the
    best point found so far. ``guess`` (index per query, or -1) seeds the best
    distance: the previous iteration's match prunes most of the tree at once.
    """
    n = queries.shape[0]
    index = np.empty(n, dtype=np.int64)
    dist2 = np.empty(n)
    stack = np.empty(128, dtype=np.int64)
    bounds = np.empty(128)
    for a in range(n):
        index[a], dist2[a] = nearest_one(
            queries[a, 0], queries[a, 1], queries[a, 2], tree, guess[a], stack, bounds
        )
    return index, dist2
