"""A static k-d tree over a surface sample, as flat arrays, with an exact compiled search.

The estimators' closest-point searches run inside compiled loops, where SciPy's
tree cannot be called; this tree is built once per model in NumPy and searched in
numba (``nearest``). ``tests/unit/estimation/test_kernels.py`` checks it against SciPy's.

Most searches come with a guess, the previous iteration's match, and most of them
lie far from the surface (a contact whose ray misses a hypothesis lies a median 15
mm off it). There the tree spends its time proving that no other point is nearer:
every box within the guess's distance is opened. A tree built with ``links`` also
holds the sample's Delaunay graph, and answers those searches by walking it: from
the guess to whichever neighbour is nearest the query, until none is nearer. That
walk ends at the exact nearest point, because a point that is not the nearest has
a Delaunay neighbour nearer the query (the query lies beyond one of its Voronoi
cell's faces, and each face is a Delaunay edge). Where the walk's end has a
neighbour at the same distance, or within rounding of it, the tree settles it, so
every answer is the tree's own (about 2.3 times faster on the bunny's searches in a session).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit

__all__ = ["PointTree", "build_tree", "nearest", "nearest_one", "with_links"]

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
    link_start : ndarray of int, shape (n + 1,), or (0,) without the graph
        Point ``k``'s Delaunay neighbours are ``links[link_start[k]:link_start[k + 1]]``.
    links : ndarray of int, shape (m,)
        The neighbours, as tree indices.
    link_points : ndarray, shape (m, 3)
        ``points[links]``, so that a walk reads its neighbours in order.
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
    link_start: IntArray
    links: IntArray
    link_points: FloatArray


def build_tree(points: FloatArray, normals: FloatArray, leaf_size: int = 12) -> PointTree:
    """Median-split k-d tree over ``points`` (n, 3), splitting the widest axis; no graph."""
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
    ordered = np.ascontiguousarray(points[order])
    return PointTree(
        np.array(lo),
        np.array(hi),
        np.array(left, dtype=np.int64),
        np.array(right, dtype=np.int64),
        np.array(start, dtype=np.int64),
        np.array(stop, dtype=np.int64),
        order,
        ordered,
        np.ascontiguousarray(normals[order]),
        _NO_LINKS[0],
        _NO_LINKS[1],
        np.zeros((0, 3)),
    )


def with_links(tree: PointTree) -> PointTree:
    """``tree`` with its points' Delaunay graph, for the walk: the same answers, faster.

    About a second for 20,000 points (SciPy's Qhull). Points that Qhull cannot
    triangulate (all on a plane, or two at one place) keep the tree search alone.
    """
    start, link = _delaunay_links(tree.points)
    return PointTree(
        tree.lo,
        tree.hi,
        tree.left,
        tree.right,
        tree.start,
        tree.stop,
        tree.order,
        tree.points,
        tree.normals,
        start,
        link,
        np.ascontiguousarray(tree.points[link]),
    )


# A neighbour this close to the walk's end (relative, squared distances) hands the query to
# the tree: a tie, or a near one where rounding decides the graph's edges.
_NEAR_TIE = 1.0 + 1e-9

_NO_LINKS = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))


def _delaunay_links(points: FloatArray) -> tuple[IntArray, IntArray]:
    """The Delaunay graph of ``points`` (n, 3) as (start, neighbours), or none."""
    from scipy.spatial import Delaunay, QhullError

    if len(points) < 5:
        return _NO_LINKS
    try:
        # QJ: Qhull joggles the points by about 1e-13 of their extent rather than merge the
        # facets it judges too flat. Merging takes a minute on a flat-faced part (a second
        # joggled), and a graph of the joggled points misses an edge only where points lie
        # on a common sphere to that precision: the near-tie rule below catches those.
        triangulation = Delaunay(points, qhull_options="QJ Qbb Q12")
    except QhullError:
        return _NO_LINKS
    # A point Qhull left out (it coincides with another) has no neighbours, and a walk
    # that reached it would stop there: such a sample keeps the tree search alone.
    if len(triangulation.coplanar):
        return _NO_LINKS
    start, neighbours = triangulation.vertex_neighbor_vertices
    return start.astype(np.int64), neighbours.astype(np.int64)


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
def _tree_search(
    q0: float, q1: float, q2: float, tree: PointTree, g: int, stack: IntArray, bounds: FloatArray
) -> tuple[int, float]:
    """Exact nearest tree point of one query by the tree alone, seeded with ``g`` (or -1)."""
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
def nearest_one(
    q0: float, q1: float, q2: float, tree: PointTree, g: int, stack: IntArray, bounds: FloatArray
) -> tuple[int, float]:
    """Exact nearest tree point of one query, seeded with the guess ``g`` (or -1).

    ``stack`` (int) and ``bounds`` (float) are scratch space of at least the tree's
    depth: the nodes left to search and their boxes' squared distances. With the
    tree's Delaunay graph the search walks it from the guess, or without one from
    the best point of the leaf a descent toward the query reaches.
    """
    if tree.link_start.shape[0] == 0:
        return _tree_search(q0, q1, q2, tree, g, stack, bounds)
    pts, start, link, link_pts = tree.points, tree.link_start, tree.links, tree.link_points
    if g < 0:
        lo, hi, left, right = tree.lo, tree.hi, tree.left, tree.right
        node = 0
        while left[node] >= 0:
            dl = _box_dist2(q0, q1, q2, lo, hi, left[node])
            dr = _box_dist2(q0, q1, q2, lo, hi, right[node])
            node = left[node] if dl <= dr else right[node]
        g = tree.start[node]
    best = (pts[g, 0] - q0) ** 2 + (pts[g, 1] - q1) ** 2 + (pts[g, 2] - q2) ** 2
    while True:
        step = g
        tie = False
        for k in range(start[g], start[g + 1]):
            d = (link_pts[k, 0] - q0) ** 2 + (link_pts[k, 1] - q1) ** 2 + (link_pts[k, 2] - q2) ** 2
            if d < best:
                best = d
                step = link[k]
                tie = False
            elif d <= best * _NEAR_TIE:
                tie = True
        if step == g:
            break
        g = step
    if tie:
        # Equidistant points need not be linked to each other, and where the sample lies on
        # a common sphere to rounding Qhull's graph may lack an edge: the tree decides.
        return _tree_search(q0, q1, q2, tree, g, stack, bounds)
    return g, best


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
