"""A mesh made small enough to draw in a browser: vertex clustering, in the object frame."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .model import ObjectModel

__all__ = ["DISPLAY_FACES", "display_mesh"]

#: Faces a display mesh keeps at most: a page draws a few of them (truth, modes) per frame.
DISPLAY_FACES = 2500


def display_mesh(
    model: ObjectModel, max_faces: int = DISPLAY_FACES
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The model's surface with at most ``max_faces`` faces, for pictures only.

    Vertex clustering: the vertices are snapped to a cubic grid, each cell's vertices
    merge into their mean, and faces that collapse (two corners in one cell) or
    repeat are dropped. The grid is made coarser until the faces fit. A mesh already
    small enough is returned as it is.

    Returns
    -------
    vertices : ndarray, shape (V, 3)
        Object frame, metres.
    faces : ndarray, shape (F, 3)
        Indices into ``vertices``, the model's winding kept.
    """
    vertices, faces = model.vertices, model.faces
    if len(faces) <= max_faces:
        return vertices.copy(), faces.copy()
    low = vertices.min(axis=0)
    extent = float(np.max(np.ptp(vertices, axis=0)))
    # A closed surface of n cells per side has about 4 n² faces: start there, coarsen if needed.
    cells = max(4, int(np.sqrt(max_faces / 4.0)))
    while True:
        cell = extent / cells
        keys = np.floor((vertices - low) / cell).astype(np.int64)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        merged = np.zeros((len(first), 3))
        np.add.at(merged, inverse, vertices)
        merged /= np.bincount(inverse, minlength=len(first))[:, None]
        snapped = inverse[faces]
        alive = (
            (snapped[:, 0] != snapped[:, 1])
            & (snapped[:, 1] != snapped[:, 2])
            & (snapped[:, 0] != snapped[:, 2])
        )
        snapped = snapped[alive]
        # One face per set of corners (the first one's winding).
        _, keep = np.unique(np.sort(snapped, axis=1), axis=0, return_index=True)
        snapped = snapped[np.sort(keep)]
        if len(snapped) <= max_faces or cells <= 4:
            break
        cells = max(4, int(cells * 0.8))
    used = np.unique(snapped)
    renumber = np.full(len(merged), -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    return merged[used], renumber[snapped]
