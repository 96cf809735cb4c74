"""Built-in procedural objects: small, asymmetric (so their pose is identifiable),
offline. Each returns ``(vertices (v, 3) metres, faces (f, 3))``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["BUILTIN", "crystal", "potato"]

Mesh = tuple[NDArray[np.float64], NDArray[np.int64]]


def potato(size: float = 0.12) -> Mesh:
    """A smooth, lumpy, closed body with no symmetry, longest side ``size`` metres."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4)
    v = np.asarray(sphere.vertices, dtype=np.float64)
    bumps = np.array([[0.6, 0.5, 0.62], [-0.7, 0.1, -0.7], [0.1, -0.9, 0.4]])
    bumps /= np.linalg.norm(bumps, axis=1, keepdims=True)
    heights = np.array([0.6, -0.3, 0.45])
    radius = 1.0 + np.sum(heights * np.exp(-np.sum((v[:, None] - bumps) ** 2, axis=2) / 0.25), axis=1)
    v = v * radius[:, None] * np.array([1.0, 0.72, 0.55])
    v *= size / np.max(v.max(axis=0) - v.min(axis=0))
    return v, np.asarray(sphere.faces, dtype=np.int64)


def crystal(size: float = 0.1) -> Mesh:
    """An irregular convex polyhedron (hull of 14 fixed points), longest side ``size``."""
    import trimesh

    rng = np.random.default_rng(20220511)
    points = rng.normal(size=(14, 3)) * np.array([1.0, 0.7, 0.45])
    hull = trimesh.convex.convex_hull(points)
    v = np.asarray(hull.vertices, dtype=np.float64)
    v = (v - v.mean(axis=0)) * (size / np.max(v.max(axis=0) - v.min(axis=0)))
    return v, np.asarray(hull.faces, dtype=np.int64)


BUILTIN: dict[str, Callable[[], Mesh]] = {"potato": potato, "crystal": crystal}
