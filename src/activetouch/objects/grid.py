"""A uniform grid over a point set, for exact nearest-point distances of queries near it.

ADI measures, for thousands of model points moved by a pose error, the distance to
the nearest mesh vertex. Most of them land within a few millimetres of a vertex,
where a k-d tree still walks a dozen levels per query. The grid looks in the
rings of cells around the query's cell instead: every point beyond ``r`` rings is
farther than ``r`` cell sides, so a nearer point within them is the nearest of
all. Queries for which that does not hold within three rings (or outside the grid)
go to the k-d tree. The distances are the tree's, bit for bit (``tests/test_model.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from .kdtree import PointTree, nearest_one

__all__ = ["PointGrid", "build_grid", "nearest_distance2"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Grid cells per point, about: a few points per occupied cell on a surface.
CELLS_PER_POINT = 4
#: Rings of cells searched around a query's cell before the k-d tree takes over.
RINGS = 3
#: A query's best distance must be below the rings' reach by this relative margin, far
#: above the rounding of its cell index, for the rings to vouch for it.
MARGIN = 1e-9


class PointGrid(NamedTuple):
    """Points sorted by grid cell: cell ``c`` holds ``points[start[c]:start[c + 1]]``.

    Attributes
    ----------
    origin : ndarray, shape (3,)
        Lowest corner (metres).
    side : float
        Cell side (metres).
    shape : ndarray of int, shape (3,)
        Cells along x, y, z; cell ``(i, j, k)`` is ``(i * shape[1] + j) * shape[2] + k``.
    start : ndarray of int, shape (cells + 1,)
    points : ndarray, shape (n, 3)
        The points, in cell order.
    """

    origin: FloatArray
    side: float
    shape: IntArray
    start: IntArray
    points: FloatArray


def build_grid(points: FloatArray) -> PointGrid:
    """A grid of about ``CELLS_PER_POINT`` cells per point over ``points`` (n, 3)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = np.maximum(hi - lo, 1e-12)
    side = float((np.prod(extent) / (CELLS_PER_POINT * len(points))) ** (1.0 / 3.0))
    # Thin objects: no axis with fewer cells than one, none finer than a thousandth of the longest.
    side = max(side, float(extent.max()) / 1000.0)
    shape = np.floor(extent / side).astype(np.int64) + 1
    cell = np.floor((points - lo) / side).astype(np.int64)
    flat = (cell[:, 0] * shape[1] + cell[:, 1]) * shape[2] + cell[:, 2]
    order = np.argsort(flat, kind="stable")
    start = np.searchsorted(flat[order], np.arange(int(np.prod(shape)) + 1)).astype(np.int64)
    return PointGrid(lo.astype(np.float64), side, shape, start, np.ascontiguousarray(points[order]))


@jit
def _scan(
    q0: float, q1: float, q2: float, best: float, pts: FloatArray, start: IntArray, first: int, stop: int
) -> float:
    """The smallest squared distance from the query to ``pts[start[first]:start[stop]]``, or ``best``."""
    for k in range(start[first], start[stop]):
        d = (pts[k, 0] - q0) ** 2 + (pts[k, 1] - q1) ** 2 + (pts[k, 2] - q2) ** 2
        if d < best:
            best = d
    return best


@jit
def nearest_distance2(queries: FloatArray, grid: PointGrid, tree: PointTree) -> FloatArray:
    """Exact squared distance from each query ``(n, 3)`` to the nearest point, shape (n,).

    ``grid`` and ``tree`` hold the same points. A query inside the grid is searched
    ring by ring around its cell, up to ``RINGS``: once the nearest point found is
    closer than the rings' inner reach (``r`` cell sides after ``r`` rings), every
    point beyond is farther. Any other query is searched in ``tree``.
    """
    n = queries.shape[0]
    out = np.empty(n)
    stack = np.empty(128, dtype=np.int64)
    bounds = np.empty(128)
    side, origin, shape, start, pts = grid.side, grid.origin, grid.shape, grid.start, grid.points
    s0, s1, s2 = shape[0], shape[1], shape[2]
    for a in range(n):
        q0, q1, q2 = queries[a, 0], queries[a, 1], queries[a, 2]
        f0, f1, f2 = (q0 - origin[0]) / side, (q1 - origin[1]) / side, (q2 - origin[2]) / side
        best = np.inf
        found = False
        if 0.0 <= f0 < s0 and 0.0 <= f1 < s1 and 0.0 <= f2 < s2:
            i0, i1, i2 = int(f0), int(f1), int(f2)
            best = _scan(q0, q1, q2, best, pts, start, (i0 * s1 + i1) * s2 + i2, (i0 * s1 + i1) * s2 + i2 + 1)
            for r in range(1, RINGS + 1):
                lo2, hi2 = max(i2 - r, 0), min(i2 + r, s2 - 1)
                for c0 in range(max(i0 - r, 0), min(i0 + r, s0 - 1) + 1):
                    for c1 in range(max(i1 - r, 0), min(i1 + r, s1 - 1) + 1):
                        row = (c0 * s1 + c1) * s2
                        if abs(c0 - i0) == r or abs(c1 - i1) == r:
                            best = _scan(q0, q1, q2, best, pts, start, row + lo2, row + hi2 + 1)
                        else:
                            if i2 - r >= 0:
                                best = _scan(q0, q1, q2, best, pts, start, row + i2 - r, row + i2 - r + 1)
                            if i2 + r < s2:
                                best = _scan(q0, q1, q2, best, pts, start, row + i2 + r, row + i2 + r + 1)
                if best < (r * side * (1.0 - MARGIN)) ** 2:
                    found = True
                    break
                if best > (RINGS * side) ** 2:
                    break  # nothing within reach: the rings cannot vouch for it
        out[a] = best if found else nearest_one(q0, q1, q2, tree, -1, stack, bounds)[1]
    return out
