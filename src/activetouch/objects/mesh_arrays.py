"""A mesh's arrays checked as they come in, and rescaled: what :class:`~.model.ObjectModel` is built from."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array
from ..errors import MeshError

__all__ = ["check_faces", "check_vertices", "rescale"]

FloatArray = NDArray[np.float64]


def check_vertices(vertices: Any) -> FloatArray:
    """Vertices (v, 3), finite, at least three; :class:`MeshError` naming what is wrong."""
    v = as_float_array(vertices, "vertices")
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"vertices must have shape (v, 3); received shape {v.shape}")
    if v.shape[0] < 3:
        raise MeshError(f"a mesh needs at least 3 vertices; received {v.shape[0]}")
    if not np.all(np.isfinite(v)):
        raise MeshError(f"vertices contain {int(np.sum(~np.isfinite(v)))} non-finite value(s) (NaN or inf)")
    return v


def check_faces(faces: Any, n_vertices: int) -> NDArray[np.int64]:
    """Triangles (f, 3) of integer indices into ``n_vertices`` vertices, as int64."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[0] == 0:
        raise MeshError(f"faces must have shape (f, 3) with f >= 1; received shape {f.shape}")
    if f.shape[1] != 3:
        raise MeshError(
            f"faces must be triangles, shape (f, 3); received polygons with {f.shape[1]} vertices "
            "(triangulate the mesh first)"
        )
    if not np.issubdtype(f.dtype, np.integer):
        raise MeshError(f"faces must hold integer vertex indices; received dtype {f.dtype}")
    if f.min() < 0 or f.max() >= n_vertices:
        raise MeshError(f"faces index vertices 0..{n_vertices - 1}; received indices {f.min()}..{f.max()}")
    return f.astype(np.int64)


def rescale(vertices: FloatArray, longest_side: float) -> FloatArray:
    """The vertices scaled about the origin so that the bounding box's longest side is ``longest_side``."""
    extent = float(np.max(vertices.max(axis=0) - vertices.min(axis=0)))
    if extent <= 0:
        raise MeshError("cannot rescale a mesh whose bounding box has zero size")
    return vertices * (longest_side / extent)
