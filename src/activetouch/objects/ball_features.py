"""A mesh gathered for the swept ball (:mod:`.sphere_cast`): its triangles' records, which
triangle tests each edge and vertex, which of them a ball from outside can touch first,
and a tree of the triangles' boxes. Built once per mesh."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["BARY", "CENTRE", "NORMAL", "REACH", "RECORD", "BallFeatures", "ball_features"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Triangles per leaf of the tree.
LEAF_SIZE = 16
#: An edge is convex when the far vertex of its second face lies behind the first face's
#: plane by more than this fraction of its distance; flatter edges are left to the faces.
FLAT = 1e-9


class BallFeatures(NamedTuple):
    """A mesh's faces, edges and vertices, gathered for the swept ball, and a tree of its triangles.

    The triangles are stored in the tree's order (slot ``k`` is face ``faces[k]``), one
    record of ``RECORD`` numbers each, so that a leaf's triangles lie side by side in
    memory. Each edge and each vertex is tested with one of the triangles that hold
    it, its owner: bit ``j`` of a triangle's mask is its edge from corner ``j`` to
    corner ``j + 1``, bit ``3 + j`` its corner ``j``.

    Attributes
    ----------
    records : ndarray, shape (f, RECORD)
        Per slot: the three corners (9), the unit normal by the winding (3; zero for a
        degenerate face), the rows that give a point's barycentric coordinates ``β, γ``
        from its offset to the first corner (6), and a sphere about the triangle (its
        corners' mean, 3, and the farthest corner's distance, 1): a ray that passes
        farther than that plus ``r`` from its centre cannot bring the ball to it.
    faces : ndarray of int, shape (f,)
        The face in each slot.
    corners : ndarray of int, shape (f, 3)
        Each slot's vertex indices.
    neighbours : ndarray of int, shape (f, 3)
        The slot across each edge (-1: none).
    every : ndarray of int, shape (f,)
        The edges and corners each slot owns.
    outside : ndarray of int, shape (f,)
        Those of them a ball from the outside can touch first: convex edges and
        corners on a convex edge (``every`` where the mesh is not closed).
    vertex_slots, vertex_start : ndarray of int
        The slots around vertex ``i``: ``vertex_slots[vertex_start[i]:vertex_start[i + 1]]``.
    boxes : ndarray, shape (nodes, 6)
        Each node's box, low corner then high corner; a ball's search grows it by ``r``.
    links : ndarray of int, shape (nodes, 3)
        Each node's right child (-1 at a leaf; its left child is the next node) and the
        slots ``start:stop`` a leaf holds.
    closed : bool
        Whether the mesh is closed and consistently wound (each edge in two faces,
        once each way), so that a ray's side is known from the point ray.
    """

    records: FloatArray
    faces: IntArray
    corners: IntArray
    neighbours: IntArray
    every: IntArray
    outside: IntArray
    vertex_slots: IntArray
    vertex_start: IntArray
    boxes: FloatArray
    links: IntArray
    closed: bool


#: Numbers per triangle record: corners 0-8, normal 9-11, barycentric rows 12-17, sphere 18-21.
RECORD = 22
NORMAL, BARY, CENTRE, REACH = 9, 12, 18, 21


def ball_features(vertices: FloatArray, faces: IntArray) -> BallFeatures:
    """Gather ``faces``' triangles, edges and corners and the tree of the triangles, once per mesh."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    f = len(faces)
    tri = np.ascontiguousarray(vertices[faces])
    a, b = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cross = np.cross(a, b)
    norm = np.linalg.norm(cross, axis=1)
    good = norm > 0
    normals = np.zeros_like(cross)
    normals[good] = cross[good] / norm[good, None]
    d00, d01, d11 = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
    den = np.where(good, d00 * d11 - d01 * d01, 1.0)
    bary = np.stack([d11[:, None] * a - d01[:, None] * b, d00[:, None] * b - d01[:, None] * a], axis=1)
    bary = bary / den[:, None, None]

    # Every face's edge j (corner j to j + 1), grouped by its two vertices.
    start_vertex = faces.T.ravel()
    end_vertex = np.roll(faces, -1, axis=1).T.ravel()
    owner = np.tile(np.arange(f, dtype=np.int64), 3)
    local = np.repeat(np.arange(3, dtype=np.int64), f)
    key = np.sort(np.stack([start_vertex, end_vertex], axis=1), axis=1)
    rank = np.lexsort((owner, key[:, 1], key[:, 0]))
    key = key[rank]
    first = np.ones(len(key), dtype=bool)
    first[1:] = np.any(key[1:] != key[:-1], axis=1)
    group = np.cumsum(first) - 1
    count = np.bincount(group)[group]
    lead = np.flatnonzero(first)[group]  # each row's first row in its group
    # Each edge's second face is the neighbour of its first, and the other way round.
    pair = (count == 2) & ~first
    twin = np.full(3 * f, -1, dtype=np.int64)
    twin[rank[pair]] = rank[lead[pair]]
    twin[rank[lead[pair]]] = rank[pair]
    # Closed and consistently wound: every edge in two faces, once each way. A degenerate face
    # has no side to tell its edges' convexity by: leave such a mesh to the whole search.
    closed = (
        bool(np.all(count == 2))
        and bool(np.all(start_vertex[rank[pair]] == end_vertex[rank[lead[pair]]]))
        and bool(np.all(good))
    )
    neighbours = np.where(twin >= 0, owner[np.maximum(twin, 0)], -1).reshape(3, f).T
    # An edge belongs to the first of its faces, a vertex to the first face around it.
    every = np.zeros(f, dtype=np.int64)
    np.bitwise_or.at(every, owner[rank[first]], 1 << local[rank[first]])
    vertex_order = np.argsort(faces.ravel(), kind="stable")
    vertex_start = np.searchsorted(faces.ravel()[vertex_order], np.arange(len(vertices) + 1)).astype(np.int64)
    has_faces = vertex_start[1:] > vertex_start[:-1]
    corner_owner = vertex_order[vertex_start[:-1][has_faces]]
    every_corner = np.zeros(f, dtype=np.int64)
    np.bitwise_or.at(every_corner, corner_owner // 3, 1 << (3 + corner_owner % 3))
    every |= every_corner
    if closed:
        # An edge is convex when the far corner of the face across it lies behind its face's plane.
        far_vertex = faces[owner[twin], (local[twin] + 2) % 3]
        offset = vertices[far_vertex] - vertices[start_vertex]
        height = np.einsum("ij,ij->i", normals[owner], offset)
        convex = height < -FLAT * np.linalg.norm(offset, axis=1)
        on_convex = np.zeros(len(vertices), dtype=bool)
        on_convex[start_vertex[convex]] = True
        on_convex[end_vertex[convex]] = True
        outside = np.zeros(f, dtype=np.int64)
        chosen = rank[first][convex[rank[first]]]  # each convex edge at its owner
        np.bitwise_or.at(outside, owner[chosen], 1 << local[chosen])
        corners = corner_owner[on_convex[np.flatnonzero(has_faces)]]
        np.bitwise_or.at(outside, corners // 3, 1 << (3 + corners % 3))
    else:
        outside = every

    centre = tri.mean(axis=1)
    reach = np.sqrt(((tri - centre[:, None]) ** 2).sum(axis=2)).max(axis=1)
    boxes, links, order = _tree(tri.min(axis=1), tri.max(axis=1), centre)
    slot_of = np.empty(f, dtype=np.int64)
    slot_of[order] = np.arange(f)
    records = np.concatenate(
        [tri.reshape(f, 9), normals, bary.reshape(f, 6), centre, reach[:, None]], axis=1
    )[order]
    return BallFeatures(
        np.ascontiguousarray(records),
        order,
        np.ascontiguousarray(faces[order]),
        np.ascontiguousarray(np.where(neighbours >= 0, slot_of[np.maximum(neighbours, 0)], -1)[order]),
        every[order],
        outside[order],
        slot_of[vertex_order // 3],
        vertex_start,
        boxes,
        links,
        closed,
    )


def _tree(lo: FloatArray, hi: FloatArray, centre: FloatArray) -> tuple[FloatArray, IntArray, IntArray]:
    """The tree of boxes ``lo``, ``hi`` (m, 3), split at the median ``centre`` along the widest axis,
    in depth-first order (each left child right after its parent): the nodes' boxes and links,
    and the boxes in the order of the leaves."""
    order = np.arange(len(lo), dtype=np.int64)
    boxes: list[FloatArray] = []
    links: list[list[int]] = []
    stack = [(0, len(lo), -1)]
    while stack:
        begin, end, parent = stack.pop()
        node = len(boxes)
        members = order[begin:end]
        boxes.append(np.concatenate([lo[members].min(axis=0), hi[members].max(axis=0)]))
        links.append([-1, begin, end])
        if parent >= 0:
            links[parent][0] = node  # a right child; a left one is created right after its parent
        if end - begin > LEAF_SIZE:
            axis = int(np.argmax(centre[members].max(axis=0) - centre[members].min(axis=0)))
            mid = (end - begin) // 2
            order[begin:end] = members[np.argpartition(centre[members, axis], mid)]
            stack.append((begin + mid, end, node))
            stack.append((begin, begin + mid, -1))
    return np.array(boxes), np.array(links, dtype=np.int64), order
