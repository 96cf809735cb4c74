"""Ray casting against a triangle mesh, with two interchangeable backends.

``"embree"`` calls Intel Embree through ``embreex`` (x86_64 wheels) directly
(:class:`EmbreeCaster`); ``"triangle"`` uses trimesh's pure NumPy intersector with
an R-tree. Both only choose the first triangle a ray hits; the hit location and
distance are then computed here in float64 from that triangle's plane, so the two
backends return the same numbers wherever they pick the same triangle.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..errors import BackendError, InputError

__all__ = ["BACKENDS", "EmbreeCaster", "RayHits", "available_backends", "rays_in_frames", "resolve_backend"]

FloatArray = NDArray[np.float64]
BACKENDS = ("embree", "triangle")


@dataclass(frozen=True)
class RayHits:
    """First hits of a batch of rays, in ray order.

    Attributes
    ----------
    hit : ndarray of bool, shape (n,)
        Whether each ray hits the mesh.
    locations : ndarray, shape (n, 3)
        First hit points (metres); NaN rows for misses.
    triangles : ndarray of int, shape (n,)
        Index of the triangle hit; -1 for misses.
    distances : ndarray, shape (n,)
        Distance from the ray origin to the hit along the unit direction; inf for misses.
    normals : ndarray, shape (n, 3), optional
        A swept ball's hits only (:meth:`ObjectModel.cast` with ``radius > 0``): the
        unit normal of the offset surface at the ball's centre, from the touched
        point to the centre (NaN rows for misses). ``None`` for a point probe, whose
        normal is its triangle's.
    """

    hit: NDArray[np.bool_]
    locations: FloatArray
    triangles: NDArray[np.int64]
    distances: FloatArray
    normals: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.hit.shape[0])


def available_backends() -> tuple[str, ...]:
    """Backends that can run on this machine."""
    found = ["triangle"] if importlib.util.find_spec("rtree") is not None else []
    if importlib.util.find_spec("embreex") is not None:
        found.insert(0, "embree")
    return tuple(found)


def resolve_backend(requested: str) -> str:
    """Turn ``"auto"`` into a concrete backend, or check a requested one is installed.

    ``"auto"`` prefers Embree where ``embreex`` is installed; the choice is exposed
    as :attr:`ObjectModel.ray_backend`, so it is never made silently.
    """
    if requested not in ("auto", *BACKENDS):
        raise InputError(f"ray_backend must be 'auto', 'embree' or 'triangle'; received {requested!r}")
    available = available_backends()
    if requested == "auto":
        if not available:
            raise BackendError(
                "no ray-casting backend is installed: "
                "run 'pip install embreex' (x86_64) or 'pip install rtree'"
            )
        return available[0]
    if requested not in available:
        package = "embreex" if requested == "embree" else "rtree"
        raise BackendError(
            f"ray_backend={requested!r} needs the package {package!r}: run 'pip install {package}'"
        )
    return requested


class EmbreeCaster:
    """Embree's first-hit query on one mesh, called without a wrapper in between.

    The mesh is moved to start at the origin and scaled to a box of about 100
    units before Embree rounds it to float32 (``scale`` is ``100 /`` the length
    of the mesh's bounding-box diagonal), so that its single precision resolves
    small and large meshes alike; ray origins are moved and scaled the same way.
    Directions are rounded to float32 and renormalised there, so Embree always
    receives unit vectors. These are the numbers trimesh's Embree intersector
    gives Embree, so both pick the same triangles (``tests/test_model.py``); a
    call costs the conversions and Embree, without trimesh's per-call cache checks.

    Parameters
    ----------
    vertices : ndarray, shape (v, 3)
        Object frame, metres.
    faces : ndarray of int, shape (f, 3)
    scale : float
        Factor applied after moving the lowest corner to the origin.
    """

    def __init__(self, vertices: FloatArray, faces: NDArray[np.int64], scale: float) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self._origin = np.asarray(vertices, dtype=np.float64).min(axis=0)
        self._scale = float(scale)
        scaled = (np.asarray(vertices, dtype=np.float64) - self._origin) * self._scale
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self._scene, vertices=scaled.astype(np.float32), indices=np.asarray(faces).astype(np.int32)
        )

    def intersects_first(self, origins: FloatArray, directions: FloatArray) -> NDArray[np.int32]:
        """Index of the first triangle each ray hits, -1 for none, shape (n,).

        ``origins`` and ``directions`` (n, 3) are in the mesh's frame; directions
        need not be unit.
        """
        o, d = _embree_rays(
            np.ascontiguousarray(origins, dtype=np.float64),
            np.ascontiguousarray(directions, dtype=np.float64),
            self._origin,
            self._scale,
        )
        return np.asarray(self._scene.run(o, d))


#: Directions shorter than this are passed on unscaled (and then miss).
_ZERO_LENGTH = 1e-12


@jit
def _embree_rays(
    origins: FloatArray, directions: FloatArray, shift: FloatArray, scale: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The rays as Embree receives them, float32: origins moved and scaled, directions unit.

    trimesh's conversions in one pass, operation for operation (``tests/reference.py``
    has them in NumPy and the tests compare the bits): origins rounded to float32,
    moved by ``shift`` and scaled in float64; directions rounded to float32, their
    float32 squares summed in float64, and divided by that length unless it is
    below ``_ZERO_LENGTH``.
    """
    n = origins.shape[0]
    o = np.empty((n, 3), dtype=np.float32)
    d = np.empty((n, 3), dtype=np.float32)
    for i in range(n):
        for k in range(3):
            o[i, k] = np.float32((np.float64(np.float32(origins[i, k])) - shift[k]) * scale)
        x = np.float32(directions[i, 0])
        y = np.float32(directions[i, 1])
        z = np.float32(directions[i, 2])
        length = np.sqrt((np.float64(x * x) + np.float64(y * y)) + np.float64(z * z))
        inverse = 1.0 / length if length > _ZERO_LENGTH else 0.0
        d[i, 0] = np.float32(np.float64(x) * inverse)
        d[i, 1] = np.float32(np.float64(y) * inverse)
        d[i, 2] = np.float32(np.float64(z) * inverse)
    return o, d


@jit
def rays_in_frames(
    rot: FloatArray, u: FloatArray, centroid: FloatArray, origins: FloatArray, directions: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """World rays ``(k, 3)`` in the object frame of each of ``H`` poses, ``(H * k, 3)`` each, pose by pose.

    Pose ``h`` is the rotation ``rot[h]`` with the model's ``centroid`` at ``u[h]``
    (centroid coordinates, metres), so its frame origin is ``t = u - R c`` and a ray
    ``(o, d)`` becomes ``(R^T (o - t), R^T d)``. For rays that only ask which
    triangle they hit: one pass instead of NumPy's broadcast products. It does not
    round as those products do, bit for bit, but the triangles are the same: Embree
    rounds the rays to float32, and the NumPy backend could differ only for a ray
    that passes through an edge to within rounding (``tests/test_model.py``).
    """
    count, k = u.shape[0], origins.shape[0]
    local_o = np.empty((count * k, 3))
    local_d = np.empty((count * k, 3))
    for h in range(count):
        r = rot[h]
        t0 = u[h, 0] - (r[0, 0] * centroid[0] + r[0, 1] * centroid[1] + r[0, 2] * centroid[2])
        t1 = u[h, 1] - (r[1, 0] * centroid[0] + r[1, 1] * centroid[1] + r[1, 2] * centroid[2])
        t2 = u[h, 2] - (r[2, 0] * centroid[0] + r[2, 1] * centroid[1] + r[2, 2] * centroid[2])
        for i in range(k):
            w0, w1, w2 = origins[i, 0] - t0, origins[i, 1] - t1, origins[i, 2] - t2
            d0, d1, d2 = directions[i, 0], directions[i, 1], directions[i, 2]
            row = h * k + i
            for y in range(3):
                local_o[row, y] = w0 * r[0, y] + w1 * r[1, y] + w2 * r[2, y]
                local_d[row, y] = d0 * r[0, y] + d1 * r[1, y] + d2 * r[2, y]
    return local_o, local_d


def make_intersector(mesh: Any, backend: str) -> Any:
    """A ray intersector of the given backend for the trimesh ``mesh``.

    Both answer ``intersects_first(origins, directions)``.
    """
    if backend == "embree":
        return EmbreeCaster(mesh.vertices, mesh.faces, 100.0 / float(mesh.scale))
    from trimesh.ray.ray_triangle import RayMeshIntersector as TriangleIntersector

    return TriangleIntersector(mesh)


def first_hits(
    intersector: Any,
    face_origins: FloatArray,
    normals: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
) -> RayHits:
    """First hits of unit-direction rays, locations recomputed in float64.

    Parameters
    ----------
    intersector : ray intersector
        Answers ``intersects_first(origins, directions)`` (see :func:`make_intersector`).
    face_origins : ndarray, shape (m, 3)
        First vertex of every triangle of the mesh, contiguous.
    normals : ndarray, shape (m, 3)
        Unit face normals.
    origins, directions : ndarray, shape (n, 3)
        Ray origins and unit directions, in the mesh's frame.
    """
    n = origins.shape[0]
    if n == 0:
        return RayHits(np.zeros(0, bool), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0))
    tri = np.asarray(intersector.intersects_first(origins, directions), dtype=np.int64)
    distances, locations = _plane_hits(tri, face_origins, normals, origins, directions)
    return RayHits(tri >= 0, locations, tri, distances)


@jit
def _plane_hits(
    tri: NDArray[np.int64],
    face_origins: FloatArray,
    normals: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Distance and point where each ray meets the plane of its triangle (inf and NaN where none)."""
    n = tri.shape[0]
    distances = np.full(n, np.inf)
    locations = np.full((n, 3), np.nan)
    for i in range(n):
        f = tri[i]
        if f < 0:
            continue
        nx, ny, nz = normals[f, 0], normals[f, 1], normals[f, 2]
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        # Summed as (x + z) + y, the order of NumPy's einsum over three products, so
        # that the hits are those of the NumPy computation bit for bit (tests).
        along = (nx * dx + nz * dz) + ny * dy
        wx, wy, wz = face_origins[f, 0] - ox, face_origins[f, 1] - oy, face_origins[f, 2] - oz
        dist = ((nx * wx + nz * wz) + ny * wy) / along
        distances[i] = dist
        locations[i, 0] = ox + dist * dx
        locations[i, 1] = oy + dist * dy
        locations[i, 2] = oz + dist * dz
    return distances, locations
