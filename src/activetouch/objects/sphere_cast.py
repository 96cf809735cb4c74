"""A ball swept along a ray: where a spherical fingertip of radius ``r`` first touches the mesh.

The centre ``c(λ) = o + λ d`` of a ball of radius ``r`` moving along a unit ray first
touches the mesh at the smallest ``λ ≥ 0`` at which its distance to the mesh is ``r``:
the ray against the mesh offset by ``r``. The offset of a triangle is exactly its two
faces moved by ``±r`` along the normal, a cylinder of radius ``r`` about each edge
and a sphere of radius ``r`` about each vertex; the first hit over those features of
every triangle is the contact. No sampling, no grid: each feature's hit is a closed
form (a plane, a quadratic).

This module is the exact model and its compiled kernel, tested against an
independent NumPy computation and against the mesh's distance field; it is the
foundation of the ball fingertip, not yet the likelihood's. A tree of the triangles'
boxes, each grown by the radius, keeps the search to the triangles a ball can reach.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit

__all__ = ["SphereHits", "TriangleTree", "sphere_cast", "triangle_tree"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Which part of a triangle the ball touched.
FACE, EDGE, VERTEX = 0, 1, 2


class SphereHits(NamedTuple):
    """Where swept balls first touch the mesh, one row per ray.

    Attributes
    ----------
    distance : ndarray, shape (n,)
        ``λ`` (m) of the ball's centre along the ray at first contact; ``inf`` for a
        ray whose ball touches nothing; 0 for a ball already touching at the origin.
    triangle : ndarray, shape (n,)
        The triangle touched (-1: none).
    feature : ndarray, shape (n,)
        ``0`` its face, ``1`` an edge, ``2`` a vertex (-1: none).
    contact : ndarray, shape (n, 3)
        The point of the mesh the ball touches (NaN: none).
    normal : ndarray, shape (n, 3)
        The unit vector from that point to the ball's centre (NaN: none); with
        ``r = 0``, the touched face's normal turned towards the ray's origin.
    """

    distance: FloatArray
    triangle: IntArray
    feature: IntArray
    contact: FloatArray
    normal: FloatArray

    @property
    def hit(self) -> NDArray[np.bool_]:
        """Whether each ray's ball touches the mesh."""
        return np.asarray(self.triangle >= 0)


class TriangleTree(NamedTuple):
    """A bounding-box tree over a mesh's triangles (median splits of their centroids).

    ``lo``, ``hi`` (nodes, 3) bound each node's triangles; ``left``, ``right`` are its
    children (-1 at a leaf); a leaf holds ``order[start:stop]``. A ball's search grows
    each box by its radius. ``centres`` (f, 3) and ``reach`` (f,) are a sphere about
    each triangle (its vertices' mean and the distance to the farthest vertex): a ray
    that passes farther than ``reach + r`` from it cannot bring the ball to the
    triangle, a test much cheaper than the triangle's seven features.
    """

    triangles: FloatArray
    centres: FloatArray
    reach: FloatArray
    lo: FloatArray
    hi: FloatArray
    left: IntArray
    right: IntArray
    start: IntArray
    stop: IntArray
    order: IntArray


def triangle_tree(vertices: FloatArray, faces: IntArray, leaf_size: int = 8) -> TriangleTree:
    """The tree of ``faces``' boxes, split at the median centroid along the widest axis."""
    tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)])
    tri_lo, tri_hi, centre = tri.min(axis=1), tri.max(axis=1), tri.mean(axis=1)
    order = np.arange(len(tri), dtype=np.int64)
    lo: list[FloatArray] = []
    hi: list[FloatArray] = []
    left: list[int] = []
    right: list[int] = []
    start: list[int] = []
    stop: list[int] = []
    stack = [(0, len(tri), -1, 0)]
    while stack:
        begin, end, parent, side = stack.pop()
        node = len(lo)
        members = order[begin:end]
        lo.append(tri_lo[members].min(axis=0))
        hi.append(tri_hi[members].max(axis=0))
        left.append(-1)
        right.append(-1)
        start.append(begin)
        stop.append(end)
        if parent >= 0:
            (left if side == 0 else right)[parent] = node
        if end - begin > leaf_size:
            axis = int(np.argmax(centre[members].max(axis=0) - centre[members].min(axis=0)))
            mid = (end - begin) // 2
            order[begin:end] = members[np.argpartition(centre[members, axis], mid)]
            stack.append((begin + mid, end, node, 1))
            stack.append((begin, begin + mid, node, 0))
    reach = np.sqrt(((tri - centre[:, None]) ** 2).sum(axis=2)).max(axis=1)
    return TriangleTree(
        tri,
        np.ascontiguousarray(centre),
        reach,
        np.array(lo),
        np.array(hi),
        np.array(left, dtype=np.int64),
        np.array(right, dtype=np.int64),
        np.array(start, dtype=np.int64),
        np.array(stop, dtype=np.int64),
        order,
    )


def sphere_cast(
    vertices: FloatArray,
    faces: IntArray,
    origins: FloatArray,
    directions: FloatArray,
    radius: float,
    tree: TriangleTree | None = None,
    upper: FloatArray | None = None,
) -> SphereHits:
    """The first contact of a ball of ``radius`` (m) swept along each ray, in the mesh's frame.

    Parameters
    ----------
    vertices : ndarray, shape (v, 3)
    faces : ndarray, shape (f, 3)
        The mesh (metres).
    origins, directions : ndarray, shape (n, 3)
        The rays of the ball's centre; unit directions.
    radius : float
        The ball's radius, metres, ``>= 0``; 0 is a point probe (the ray cast).
    tree : TriangleTree, optional
        :func:`triangle_tree` of the mesh, when it is cast against more than once.
    upper : ndarray, shape (n,), optional
        A bound (m) that each first contact is known to come before (``inf``: none),
        to prune the search from the start: the point ray's own first hit is one,
        since the ball touches by the time its centre reaches the surface. A ray
        whose ball touches nothing before its bound is searched again without it,
        so a wrong bound costs time, never the answer.
    """
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    tree = triangle_tree(vertices, faces) if tree is None else tree
    bound = np.full(len(o), math.inf) if upper is None else np.ascontiguousarray(upper, dtype=np.float64)
    lam, index, feature, contact = _cast(*tree, o, d, float(radius), bound)
    tri = tree.triangles
    centre = o + np.where(np.isfinite(lam), lam, 0.0)[:, None] * d
    normal = np.full_like(contact, np.nan)
    hit = index >= 0
    if radius > 0:
        normal[hit] = (centre[hit] - contact[hit]) / radius
    else:
        n = np.cross(tri[index[hit], 1] - tri[index[hit], 0], tri[index[hit], 2] - tri[index[hit], 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        n *= -np.sign(np.einsum("ij,ij->i", n, d[hit]))[:, None]
        normal[hit] = n
    return SphereHits(lam, index, feature, contact, normal)


@jit
def _sphere(o: FloatArray, d: FloatArray, v: FloatArray, r: float) -> float:
    """First ``λ >= 0`` at which ``|o + λ d - v| <= r`` (inf: never)."""
    w0, w1, w2 = o[0] - v[0], o[1] - v[1], o[2] - v[2]
    c = w0 * w0 + w1 * w1 + w2 * w2 - r * r
    if c <= 0.0:
        return 0.0
    b = w0 * d[0] + w1 * d[1] + w2 * d[2]
    disc = b * b - c
    if b >= 0.0 or disc < 0.0:
        return math.inf
    return -b - math.sqrt(disc)


@jit
def _cylinder(o: FloatArray, d: FloatArray, a: FloatArray, b: FloatArray, r: float) -> tuple[float, float]:
    """First ``λ >= 0`` at which the centre is within ``r`` of segment ``a + t (b - a)``, ``t`` in
    [0, 1], touching its side (not its ends, which are the vertex spheres); and that ``t``."""
    e0, e1, e2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ee = e0 * e0 + e1 * e1 + e2 * e2
    if ee <= 0.0:
        return math.inf, 0.0
    w0, w1, w2 = o[0] - a[0], o[1] - a[1], o[2] - a[2]
    we = (w0 * e0 + w1 * e1 + w2 * e2) / ee
    de = (d[0] * e0 + d[1] * e1 + d[2] * e2) / ee
    # The parts of w and d across the edge.
    p0, p1, p2 = w0 - we * e0, w1 - we * e1, w2 - we * e2
    q0, q1, q2 = d[0] - de * e0, d[1] - de * e1, d[2] - de * e2
    aa = q0 * q0 + q1 * q1 + q2 * q2
    bb = p0 * q0 + p1 * q1 + p2 * q2
    cc = p0 * p0 + p1 * p1 + p2 * p2 - r * r
    if cc <= 0.0:
        lam = 0.0
    else:
        disc = bb * bb - aa * cc
        if aa <= 1e-300 or bb >= 0.0 or disc < 0.0:
            return math.inf, 0.0
        lam = (-bb - math.sqrt(disc)) / aa
    t = we + lam * de
    if t < 0.0 or t > 1.0:
        return math.inf, 0.0
    return lam, t


@jit
def _face(o: FloatArray, d: FloatArray, t: FloatArray, r: float, foot: FloatArray) -> float:
    """First ``λ >= 0`` at which the centre is within ``r`` of the triangle's interior along its
    normal (the face moved by ``r`` towards the centre); ``foot`` receives the touched point."""
    a0, a1, a2 = t[1, 0] - t[0, 0], t[1, 1] - t[0, 1], t[1, 2] - t[0, 2]
    b0, b1, b2 = t[2, 0] - t[0, 0], t[2, 1] - t[0, 1], t[2, 2] - t[0, 2]
    n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    norm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if norm <= 0.0:
        return math.inf
    n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
    h = (o[0] - t[0, 0]) * n0 + (o[1] - t[0, 1]) * n1 + (o[2] - t[0, 2]) * n2
    side = 1.0 if h >= 0.0 else -1.0
    dn = d[0] * n0 + d[1] * n1 + d[2] * n2
    if abs(h) <= r:
        lam = 0.0
    else:
        if dn * side >= 0.0:  # moving away from (or along) the face
            return math.inf
        lam = (side * r - h) / dn
    # The centre's foot on the plane, and its barycentric coordinates.
    height = h + lam * dn
    q0 = o[0] + lam * d[0] - height * n0
    q1 = o[1] + lam * d[1] - height * n1
    q2 = o[2] + lam * d[2] - height * n2
    v0, v1, v2 = q0 - t[0, 0], q1 - t[0, 1], q2 - t[0, 2]
    d00 = a0 * a0 + a1 * a1 + a2 * a2
    d01 = a0 * b0 + a1 * b1 + a2 * b2
    d11 = b0 * b0 + b1 * b1 + b2 * b2
    d20 = v0 * a0 + v1 * a1 + v2 * a2
    d21 = v0 * b0 + v1 * b1 + v2 * b2
    den = d00 * d11 - d01 * d01
    beta = (d11 * d20 - d01 * d21) / den
    gamma = (d00 * d21 - d01 * d20) / den
    if beta < 0.0 or gamma < 0.0 or beta + gamma > 1.0:
        return math.inf
    foot[0], foot[1], foot[2] = q0, q1, q2
    return lam


@jit
def _triangle(
    o: FloatArray, d: FloatArray, t: FloatArray, r: float, best: float, contact: FloatArray
) -> tuple[float, int]:
    """The ball's first contact with triangle ``t`` if before ``best``: (λ, feature), ``contact`` filled;
    (``best``, -1) otherwise."""
    found = -1
    lam = _face(o, d, t, r, contact)
    if lam < best:
        best, found = lam, FACE
    if r > 0.0:
        for j in range(3):
            a = t[j]
            b = t[(j + 1) % 3]
            lam, s = _cylinder(o, d, a, b, r)
            if lam < best:
                best, found = lam, EDGE
                for axis in range(3):
                    contact[axis] = a[axis] + s * (b[axis] - a[axis])
            lam = _sphere(o, d, a, r)
            if lam < best:
                best, found = lam, VERTEX
                for axis in range(3):
                    contact[axis] = a[axis]
    return best, found


@jit
def _box_entry(o: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray, r: float, best: float) -> float:
    """Where the ray enters the box grown by ``r`` before ``best`` (inf: it does not)."""
    enter, leave = 0.0, best
    for axis in range(3):
        a, b = lo[axis] - r, hi[axis] + r
        if abs(d[axis]) < 1e-300:
            if o[axis] < a or o[axis] > b:
                return math.inf
        else:
            t0 = (a - o[axis]) / d[axis]
            t1 = (b - o[axis]) / d[axis]
            enter = max(enter, min(t0, t1))
            leave = min(leave, max(t0, t1))
    return enter if enter <= leave else math.inf


@jit
def _may_touch(o: FloatArray, d: FloatArray, centre: FloatArray, reach: float, best: float) -> bool:
    """Whether the ray enters the sphere of radius ``reach`` about ``centre`` before ``best``."""
    w0, w1, w2 = centre[0] - o[0], centre[1] - o[1], centre[2] - o[2]
    along = w0 * d[0] + w1 * d[1] + w2 * d[2]
    across = w0 * w0 + w1 * w1 + w2 * w2 - along * along
    if across > reach * reach:
        return False
    if along + reach < 0.0:  # wholly behind the origin
        return False
    return along - math.sqrt(max(reach * reach - across, 0.0)) < best


@jit
def _cast(
    tri: FloatArray,
    centres: FloatArray,
    reach: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    left: IntArray,
    right: IntArray,
    start: IntArray,
    stop: IntArray,
    order: IntArray,
    origins: FloatArray,
    directions: FloatArray,
    r: float,
    upper: FloatArray,
) -> tuple[FloatArray, IntArray, IntArray, FloatArray]:
    """Every ray through the tree of triangle boxes, nearer child first, pruned by the best contact
    (at first by ``upper``; a ray that finds nothing before it is searched again without it)."""
    n = origins.shape[0]
    lam_out = np.full(n, math.inf)
    index = np.full(n, -1, dtype=np.int64)
    feature = np.full(n, -1, dtype=np.int64)
    contact = np.full((n, 3), np.nan)
    stack = np.empty(128, dtype=np.int64)
    point = np.empty(3)
    scratch = np.empty(3)
    found = np.empty(2, dtype=np.int64)
    for i in range(n):
        o, d = origins[i], directions[i]
        bound = upper[i]
        while True:
            found[0] = found[1] = -1
            best = _search(
                tri,
                centres,
                reach,
                lo,
                hi,
                left,
                right,
                start,
                stop,
                order,
                o,
                d,
                r,
                bound,
                stack,
                point,
                scratch,
                found,
            )
            if found[0] >= 0:
                lam_out[i], index[i], feature[i] = best, found[0], found[1]
                contact[i] = point
                break
            if bound == math.inf:
                break
            bound = math.inf  # nothing before the bound: search the whole ray
    return lam_out, index, feature, contact


@jit
def _search(
    tri: FloatArray,
    centres: FloatArray,
    reach: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    left: IntArray,
    right: IntArray,
    start: IntArray,
    stop: IntArray,
    order: IntArray,
    o: FloatArray,
    d: FloatArray,
    r: float,
    best: float,
    stack: IntArray,
    point: FloatArray,
    candidate: FloatArray,
    found: IntArray,
) -> float:
    """One ray's first contact before ``best``: its λ, with ``found`` = (triangle, feature) and
    ``point`` the touched point (``found`` left at -1 when there is none); ``candidate`` is scratch."""
    top = 0
    if _box_entry(o, d, lo[0], hi[0], r, best) < math.inf:
        stack[0] = 0
        top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if _box_entry(o, d, lo[node], hi[node], r, best) == math.inf:
            continue  # the best so far came nearer since this node was pushed
        if left[node] < 0:
            for slot in range(start[node], stop[node]):
                k = order[slot]
                if not _may_touch(o, d, centres[k], reach[k] + r, best):
                    continue
                lam, kind = _triangle(o, d, tri[k], r, best, candidate)
                if kind >= 0:
                    best, found[0], found[1] = lam, k, kind
                    point[:] = candidate
            continue
        a, b = left[node], right[node]
        ea = _box_entry(o, d, lo[a], hi[a], r, best)
        eb = _box_entry(o, d, lo[b], hi[b], r, best)
        # Push the farther child first, so that the nearer one is searched first.
        if ea <= eb:
            if eb < math.inf:
                stack[top] = b
                top += 1
            if ea < math.inf:
                stack[top] = a
                top += 1
        else:
            if ea < math.inf:
                stack[top] = a
                top += 1
            if eb < math.inf:
                stack[top] = b
                top += 1
    return best
