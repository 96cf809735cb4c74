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
foundation of the ball fingertip, not yet the likelihood's (the search is over every
triangle a ray's inflated box can reach, without a hierarchy).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import jit

__all__ = ["SphereHits", "sphere_cast"]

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


def sphere_cast(
    vertices: FloatArray, faces: IntArray, origins: FloatArray, directions: FloatArray, radius: float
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
    """
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)])
    lam, index, feature, contact = _cast(tri, o, d, float(radius))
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
def _cylinder(o: FloatArray, d: FloatArray, a: FloatArray, e: FloatArray, r: float) -> tuple[float, float]:
    """First ``λ >= 0`` at which the centre is within ``r`` of segment ``a + t e``, ``t`` in [0, 1],
    touching its side (not its end caps, which are the vertex spheres); and that ``t``."""
    ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    if ee <= 0.0:
        return math.inf, 0.0
    w0, w1, w2 = o[0] - a[0], o[1] - a[1], o[2] - a[2]
    we = (w0 * e[0] + w1 * e[1] + w2 * e[2]) / ee
    de = (d[0] * e[0] + d[1] * e[1] + d[2] * e[2]) / ee
    # The parts of w and d across the edge.
    p0, p1, p2 = w0 - we * e[0], w1 - we * e[1], w2 - we * e[2]
    q0, q1, q2 = d[0] - de * e[0], d[1] - de * e[1], d[2] - de * e[2]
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
def _face(o: FloatArray, d: FloatArray, t: FloatArray, r: float) -> tuple[float, FloatArray]:
    """First ``λ >= 0`` at which the centre is within ``r`` of the triangle's interior, along its
    normal (the face moved by ``r`` towards the centre); the touched point."""
    e1 = t[1] - t[0]
    e2 = t[2] - t[0]
    n = np.cross(e1, e2)
    norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    point = np.empty(3)
    if norm <= 0.0:
        return math.inf, point
    n = n / norm
    h = (o[0] - t[0, 0]) * n[0] + (o[1] - t[0, 1]) * n[1] + (o[2] - t[0, 2]) * n[2]
    side = 1.0 if h >= 0.0 else -1.0
    dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2]
    if abs(h) <= r:
        lam = 0.0
    else:
        if dn * side >= 0.0:  # moving away from (or along) the face
            return math.inf, point
        lam = (side * r - h) / dn
    q = o + lam * d - (h + lam * dn) * n  # the centre's foot on the plane
    # Barycentric test of the foot.
    v0 = q - t[0]
    d00 = e1 @ e1
    d01 = e1 @ e2
    d11 = e2 @ e2
    d20 = v0 @ e1
    d21 = v0 @ e2
    den = d00 * d11 - d01 * d01
    beta = (d11 * d20 - d01 * d21) / den
    gamma = (d00 * d21 - d01 * d20) / den
    if beta < 0.0 or gamma < 0.0 or beta + gamma > 1.0:
        return math.inf, point
    point[:] = q
    return lam, point


@jit
def _cast(
    tri: FloatArray, origins: FloatArray, directions: FloatArray, r: float
) -> tuple[FloatArray, IntArray, IntArray, FloatArray]:
    n, f = origins.shape[0], tri.shape[0]
    lam_out = np.full(n, math.inf)
    index = np.full(n, -1, dtype=np.int64)
    feature = np.full(n, -1, dtype=np.int64)
    contact = np.full((n, 3), np.nan)
    lo = np.empty((f, 3))
    hi = np.empty((f, 3))
    for k in range(f):
        for axis in range(3):
            lo[k, axis] = min(tri[k, 0, axis], tri[k, 1, axis], tri[k, 2, axis]) - r
            hi[k, axis] = max(tri[k, 0, axis], tri[k, 1, axis], tri[k, 2, axis]) + r
    for i in range(n):
        o = origins[i]
        d = directions[i]
        best = math.inf
        for k in range(f):
            # The ray's overlap with the triangle's box grown by r, before the best so far.
            enter, leave = 0.0, best
            for axis in range(3):
                if abs(d[axis]) < 1e-300:
                    if o[axis] < lo[k, axis] or o[axis] > hi[k, axis]:
                        enter, leave = 1.0, 0.0
                else:
                    t0 = (lo[k, axis] - o[axis]) / d[axis]
                    t1 = (hi[k, axis] - o[axis]) / d[axis]
                    enter = max(enter, min(t0, t1))
                    leave = min(leave, max(t0, t1))
            if enter > leave:
                continue
            t = tri[k]
            lam, point = _face(o, d, t, r)
            if lam < best:
                best, index[i], feature[i] = lam, k, FACE
                contact[i] = point
            if r > 0.0:
                for j in range(3):
                    a = t[j]
                    b = t[(j + 1) % 3]
                    lam, s = _cylinder(o, d, a, b - a, r)
                    if lam < best:
                        best, index[i], feature[i] = lam, k, EDGE
                        contact[i] = a + s * (b - a)
                    lam = _sphere(o, d, a, r)
                    if lam < best:
                        best, index[i], feature[i] = lam, k, VERTEX
                        contact[i] = a
        lam_out[i] = best
    return lam_out, index, feature, contact
