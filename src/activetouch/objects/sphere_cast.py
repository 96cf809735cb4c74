"""A ball swept along a ray: where a spherical fingertip of radius ``r`` first touches the mesh.

The centre ``c(λ) = o + λ d`` of a ball of radius ``r`` moving along a unit ray first
touches the mesh at the smallest ``λ ≥ 0`` at which its distance to the mesh is ``r``:
the ray against the mesh offset by ``r``. The offset of a triangle is exactly its two
faces moved by ``±r`` along the normal, a cylinder of radius ``r`` about each edge
and a sphere of radius ``r`` about each vertex; the first hit over those features is
the contact. No sampling, no grid: each feature's hit is a closed form (a plane, a
quadratic).

The search is exact and as short as this allows:

- Each edge and each vertex is tested once, with one of the triangles that hold it
  (:func:`~.ball_features.ball_features`, once per mesh); a tree of the triangles' boxes keeps the
  search to those a ball can reach.
- A triangle whose plane the ball does not come within ``r`` of before the best
  contact so far is passed over whole: all its features lie in that plane.
- On a closed, consistently wound mesh, a ball coming from the side the normals face
  (the outside) never touches a concave or flat edge first, nor a vertex whose edges
  are all concave or flat: the nearest point of the mesh to a centre outside never
  lies there (moving from such an edge into one of its faces, or from such a vertex
  along one of its edges, comes nearer). Those rays leave them out. The point ray
  tells the side: it misses, or its first hit faces it.

The answers are those of a search of every feature of every triangle
(``tests/reference.py``), to rounding; a ball already touching at its origin
(``λ = 0``) names one of the features it touches.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit, jit_inline
from .ball_features import BARY, CENTRE, NORMAL, REACH, BallFeatures, ball_features

__all__ = ["SphereHits", "sphere_cast"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Which part of the mesh the ball touched.
FACE, EDGE, VERTEX = 0, 1, 2
#: Barycentric slack of a face's foot: a foot on the shared edge of two coplanar faces,
#: which no edge test covers on the outside, is not lost to rounding.
SLACK = 1e-12


class SphereHits(NamedTuple):
    """Where swept balls first touch the mesh, one row per ray.

    Attributes
    ----------
    distance : ndarray, shape (n,)
        ``λ`` (m) of the ball's centre along the ray at first contact; ``inf`` for a
        ray whose ball touches nothing; 0 for a ball already touching at the origin.
    triangle : ndarray, shape (n,)
        The triangle touched (-1: none). At an edge or a vertex, the one of its
        triangles whose normal is nearest ``normal``.
    feature : ndarray, shape (n,)
        ``0`` a face, ``1`` an edge, ``2`` a vertex (-1: none).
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


def sphere_cast(
    vertices: FloatArray,
    faces: IntArray,
    origins: FloatArray,
    directions: FloatArray,
    radius: float,
    features: BallFeatures | None = None,
    upper: FloatArray | None = None,
    outside: NDArray[np.bool_] | None = None,
    any_hit: bool = False,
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
    features : BallFeatures, optional
        :func:`ball_features` of the mesh, when it is cast against more than once.
    upper : ndarray, shape (n,), optional
        A bound (m) that each first contact is known to come before (``inf``: none),
        to prune the search from the start: the point ray's own first hit is one,
        since the ball touches by the time its centre reaches the surface. A ray
        whose ball touches nothing before its bound is searched again without it,
        so a wrong bound costs time, never the answer.
    outside : ndarray of bool, shape (n,), optional
        The rays known to start on the side the normals face, of a closed mesh
        (:attr:`BallFeatures.closed`): their search leaves out the features only a
        ball from the other side can touch first. None: every feature for every ray.
    any_hit : bool
        Stop each ray's search at the first contact found, not the first along the ray:
        whether it touches is exact, where it touches is not (the planner and the missed
        rays ask only whether).
    """
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    feats = ball_features(vertices, faces) if features is None else features
    bound = np.full(len(o), math.inf) if upper is None else np.ascontiguousarray(upper, dtype=np.float64)
    side = np.zeros(len(o), dtype=np.bool_)
    if outside is not None and feats.closed:
        side = np.ascontiguousarray(outside, dtype=np.bool_)
    lam, index, feature, contact, normal = _cast(*feats[:-1], o, d, float(radius), bound, side, any_hit)
    return SphereHits(lam, index, feature, contact, normal)


@jit_inline
def _sphere(o: FloatArray, d: FloatArray, rec: FloatArray, k: int, j: int, r: float) -> float:
    """First ``λ >= 0`` at which ``|o + λ d - v| <= r`` for corner ``j`` of triangle ``k`` (inf: never).

    Indices rather than a view of the corner, here and below: a view costs a reference
    count in compiled code, many times the arithmetic."""
    w0, w1, w2 = o[0] - rec[k, 3 * j], o[1] - rec[k, 3 * j + 1], o[2] - rec[k, 3 * j + 2]
    c = w0 * w0 + w1 * w1 + w2 * w2 - r * r
    if c <= 0.0:
        return 0.0
    b = w0 * d[0] + w1 * d[1] + w2 * d[2]
    disc = b * b - c
    if b >= 0.0 or disc < 0.0:
        return math.inf
    return -b - math.sqrt(disc)


@jit_inline
def _cylinder(o: FloatArray, d: FloatArray, rec: FloatArray, k: int, j: int, r: float) -> tuple[float, float]:
    """First ``λ >= 0`` at which the centre is within ``r`` of triangle ``k``'s edge ``a + t (b - a)``
    from corner ``j`` to the next, ``t`` in [0, 1], touching its side (not its ends, which are the
    vertex spheres); and that ``t``."""
    m = 3 * ((j + 1) % 3)
    a0, a1, a2 = rec[k, 3 * j], rec[k, 3 * j + 1], rec[k, 3 * j + 2]
    e0, e1, e2 = rec[k, m] - a0, rec[k, m + 1] - a1, rec[k, m + 2] - a2
    ee = e0 * e0 + e1 * e1 + e2 * e2
    if ee <= 0.0:
        return math.inf, 0.0
    w0, w1, w2 = o[0] - a0, o[1] - a1, o[2] - a2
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


@jit_inline
def _triangle(
    o: FloatArray, d: FloatArray, rec: FloatArray, k: int, mask: int, r: float, best: float
) -> tuple[float, int, int, float]:
    """The ball's first contact before ``best`` with slot ``k``'s face and the edges and corners in
    ``mask``: (λ, feature, which edge or corner, where along the edge); feature -1: none."""
    n0, n1, n2 = rec[k, NORMAL], rec[k, NORMAL + 1], rec[k, NORMAL + 2]
    if n0 != 0.0 or n1 != 0.0 or n2 != 0.0:
        # Every feature lies in the plane: none is touched before the ball comes within r of it.
        t0, t1, t2 = rec[k, 0], rec[k, 1], rec[k, 2]
        h = (o[0] - t0) * n0 + (o[1] - t1) * n1 + (o[2] - t2) * n2
        dn = d[0] * n0 + d[1] * n1 + d[2] * n2
        if abs(h) <= r:
            lam = 0.0
        else:
            side = 1.0 if h >= 0.0 else -1.0
            if dn * side >= 0.0:  # moving away from (or along) the plane
                return best, -1, 0, 0.0
            lam = (side * r - h) / dn
            if lam >= best:
                return best, -1, 0, 0.0
        # The centre's foot on the plane, and its barycentric coordinates.
        height = h + lam * dn
        v0 = o[0] + lam * d[0] - height * n0 - t0
        v1 = o[1] + lam * d[1] - height * n1 - t1
        v2 = o[2] + lam * d[2] - height * n2 - t2
        beta = rec[k, BARY] * v0 + rec[k, BARY + 1] * v1 + rec[k, BARY + 2] * v2
        gamma = rec[k, BARY + 3] * v0 + rec[k, BARY + 4] * v1 + rec[k, BARY + 5] * v2
        if beta >= -SLACK and gamma >= -SLACK and beta + gamma <= 1.0 + SLACK:
            # Nothing of this triangle comes before the plane.
            return lam, FACE, 0, 0.0
    found, which, along = -1, 0, 0.0
    if r > 0.0 and mask != 0:
        for j in range(3):
            if mask & (1 << j):
                lam, s = _cylinder(o, d, rec, k, j, r)
                if lam < best:
                    best, found, which, along = lam, EDGE, j, s
            if mask & (8 << j):
                lam = _sphere(o, d, rec, k, j, r)
                if lam < best:
                    best, found, which = lam, VERTEX, j
    return best, found, which, along


@jit_inline
def _box_entry(o: FloatArray, inv: FloatArray, boxes: FloatArray, node: int, r: float, best: float) -> float:
    """Where the ray (its direction's reciprocal ``inv``) enters box ``node`` grown by ``r`` before
    ``best`` (inf: it does not)."""
    enter, leave = 0.0, best
    for axis in range(3):
        a, b = boxes[node, axis] - r, boxes[node, 3 + axis] + r
        if math.isinf(inv[axis]):
            if o[axis] < a or o[axis] > b:
                return math.inf
        else:
            t0 = (a - o[axis]) * inv[axis]
            t1 = (b - o[axis]) * inv[axis]
            if t0 > t1:
                t0, t1 = t1, t0
            if t0 > enter:
                enter = t0
            if t1 < leave:
                leave = t1
    return enter if enter <= leave else math.inf


@jit_inline
def _may_touch(o: FloatArray, d: FloatArray, rec: FloatArray, k: int, r: float, best: float) -> bool:
    """Whether the ray comes within ``r`` of slot ``k``'s sphere before ``best``."""
    w0, w1, w2 = rec[k, CENTRE] - o[0], rec[k, CENTRE + 1] - o[1], rec[k, CENTRE + 2] - o[2]
    reach = rec[k, REACH] + r
    along = w0 * d[0] + w1 * d[1] + w2 * d[2]
    across = w0 * w0 + w1 * w1 + w2 * w2 - along * along
    if across > reach * reach:
        return False
    if along + reach < 0.0:  # wholly behind the origin
        return False
    return along - math.sqrt(max(reach * reach - across, 0.0)) < best


@jit_inline
def _alignment(rec: FloatArray, k: int, normal: FloatArray) -> float:
    """``|n . normal|`` of slot ``k``'s normal ``n``."""
    return abs(rec[k, NORMAL] * normal[0] + rec[k, NORMAL + 1] * normal[1] + rec[k, NORMAL + 2] * normal[2])


@jit
def _cast(
    records: FloatArray,
    faces: IntArray,
    corners: IntArray,
    neighbours: IntArray,
    every: IntArray,
    outside_mask: IntArray,
    vertex_slots: IntArray,
    vertex_start: IntArray,
    boxes: FloatArray,
    links: IntArray,
    origins: FloatArray,
    directions: FloatArray,
    r: float,
    upper: FloatArray,
    outside: NDArray[np.bool_],
    any_hit: bool,
) -> tuple[FloatArray, IntArray, IntArray, FloatArray, FloatArray]:
    """Every ray through the tree, nearer box first, pruned by the best contact (at first by
    ``upper``; a ray that finds nothing before it is searched again without it)."""
    n = origins.shape[0]
    lam_out = np.full(n, math.inf)
    index = np.full(n, -1, dtype=np.int64)
    kind = np.full(n, -1, dtype=np.int64)
    contact = np.full((n, 3), np.nan)
    normal = np.full((n, 3), np.nan)
    stack = np.empty(128, dtype=np.int64)
    entries = np.empty(128)
    inv = np.empty(3)
    found = np.empty(3, dtype=np.int64)
    along = np.empty(1)
    for i in range(n):
        o, d = origins[i], directions[i]
        for axis in range(3):
            inv[axis] = 1.0 / d[axis] if abs(d[axis]) >= 1e-300 else math.inf
        masks = outside_mask if outside[i] else every
        bound = upper[i]
        while True:
            best = _search(
                records, masks, boxes, links, o, d, inv, r, bound, stack, entries, found, along, any_hit
            )
            if found[0] >= 0 or bound == math.inf:
                break
            bound = math.inf  # nothing before the bound: search the whole ray
        k = found[0]
        if k < 0:
            continue
        feature, which = found[1], found[2]
        lam_out[i], kind[i] = best, feature
        c0, c1, c2 = o[0] + best * d[0], o[1] + best * d[1], o[2] + best * d[2]
        if feature == FACE:
            n0, n1, n2 = records[k, NORMAL], records[k, NORMAL + 1], records[k, NORMAL + 2]
            h = (c0 - records[k, 0]) * n0 + (c1 - records[k, 1]) * n1 + (c2 - records[k, 2]) * n2
            contact[i, 0], contact[i, 1], contact[i, 2] = c0 - h * n0, c1 - h * n1, c2 - h * n2
        elif feature == EDGE:
            m = (which + 1) % 3
            for axis in range(3):
                a = records[k, 3 * which + axis]
                contact[i, axis] = a + along[0] * (records[k, 3 * m + axis] - a)
        else:
            for axis in range(3):
                contact[i, axis] = records[k, 3 * which + axis]
        if r > 0.0:
            normal[i, 0] = (c0 - contact[i, 0]) / r
            normal[i, 1] = (c1 - contact[i, 1]) / r
            normal[i, 2] = (c2 - contact[i, 2]) / r
        else:
            s = (
                -1.0
                if records[k, NORMAL] * d[0] + records[k, NORMAL + 1] * d[1] + records[k, NORMAL + 2] * d[2]
                > 0.0
                else 1.0
            )
            for axis in range(3):
                normal[i, axis] = s * records[k, NORMAL + axis]
        slot = k
        if feature != FACE:
            # The edge's or the corner's face whose normal is nearest the ball's.
            top = _alignment(records, k, normal[i])
            if feature == EDGE:
                g = neighbours[k, which]
                if g >= 0 and _alignment(records, g, normal[i]) > top:
                    slot = g
            else:
                v = corners[k, which]
                for at in range(vertex_start[v], vertex_start[v + 1]):
                    g = vertex_slots[at]
                    dot = _alignment(records, g, normal[i])
                    if dot > top:
                        top, slot = dot, g
        index[i] = faces[slot]
    return lam_out, index, kind, contact, normal


@jit
def _search(
    records: FloatArray,
    masks: IntArray,
    boxes: FloatArray,
    links: IntArray,
    o: FloatArray,
    d: FloatArray,
    inv: FloatArray,
    r: float,
    best: float,
    stack: IntArray,
    entries: FloatArray,
    found: IntArray,
    along: FloatArray,
    any_hit: bool,
) -> float:
    """One ray's first contact before ``best``: its λ, with ``found`` = (slot, feature, which edge or
    corner) and ``along`` where along the edge; ``found[0]`` is -1 when there is none. ``entries``
    holds where the ray enters each stacked node's box, so that a node the best has since passed
    is dropped without testing its box again."""
    found[0] = -1
    top = 0
    entry = _box_entry(o, inv, boxes, 0, r, best)
    if entry < math.inf:
        stack[0], entries[0] = 0, entry
        top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if entries[top] >= best:
            continue  # the best so far came nearer since this node was pushed
        right = links[node, 0]
        if right < 0:
            for k in range(links[node, 1], links[node, 2]):
                if not _may_touch(o, d, records, k, r, best):
                    continue
                lam, feature, which, s = _triangle(o, d, records, k, masks[k], r, best)
                if feature >= 0:
                    best = lam
                    found[0], found[1], found[2] = k, feature, which
                    along[0] = s
                    if any_hit:
                        return best
            continue
        a, b = node + 1, right
        ea = _box_entry(o, inv, boxes, a, r, best)
        eb = _box_entry(o, inv, boxes, b, r, best)
        # Push the farther child first, so that the nearer one is searched first.
        if ea > eb:
            a, b, ea, eb = b, a, eb, ea
        if eb < math.inf:
            stack[top], entries[top] = b, eb
            top += 1
        if ea < math.inf:
            stack[top], entries[top] = a, ea
            top += 1
    return best
