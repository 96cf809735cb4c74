"""Built-in procedural objects, offline. Each returns ``(vertices (v, 3) metres, faces (f, 3))``.

``potato`` and ``crystal`` have no symmetry, so their pose is identifiable from
few touches. The three *near-twins* are the hard case of real parts: a symmetric
body with one small feature that breaks the symmetry (a box with one notch, a
cylinder with one flat, a plate with one hole). Turned by 180 degrees their
surfaces move only at the feature, so only a touch there tells the turned part
from the true one (:func:`activetouch.objects.near_symmetry.near_symmetries`).

The *symmetric* shapes are everyday parts whose pose is known only up to their
symmetry group (:mod:`activetouch.objects.symmetry`): a can (``cylinder``: any turn
about its axis and a half turn across it), a ``bottle`` and a ``cone`` (any turn
about the axis), a ``box`` (three half turns) and a hexagonal ``hex-prism`` (twelve
rotations). Their sizes span 3 to 20 cm.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

__all__ = [
    "BUILTIN",
    "SYMMETRIC",
    "bottle",
    "box",
    "clipped",
    "cone",
    "crystal",
    "cylinder",
    "flatted_cylinder",
    "hex_prism",
    "holed_plate",
    "notched_box",
    "potato",
]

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


def notched_box(size: float = 0.15) -> Mesh:
    """A 20 x 12 x 8 block with one slot across its top, 2 x 2 cells, off-centre; longest side ``size``.

    Each of its three half turns moves only the slot and the place it turns to:
    about 12 % of the surface.
    """
    cells = np.ones((20, 12, 8), dtype=bool)
    cells[4:6, :, 6:] = False
    return _cells_surface(cells, size / 20)


def holed_plate(size: float = 0.15) -> Mesh:
    """A 30 x 20 x 3 plate with one square through hole, 4 x 4 cells, off-centre; longest side ``size``."""
    cells = np.ones((30, 20, 3), dtype=bool)
    cells[5:9, 4:8, :] = False
    return _cells_surface(cells, size / 30)


def flatted_cylinder(size: float = 0.15) -> Mesh:
    """A cylinder (length ``size`` along x, diameter 0.6 ``size``) with one flat along its side.

    The flat cuts the circle 0.8 of its radius from the axis (its width is 1.2
    radii). A half turn about the flat's normal is an exact symmetry; every turn
    about the axis, and the half turn about the third axis, moves only the flat
    and where it lands.
    """
    import trimesh

    radius = 0.3 * size
    angle = np.linspace(0.0, 2.0 * np.pi, 96, endpoint=False)
    ring = np.stack([np.cos(angle), np.sin(angle)], axis=1) * radius
    # The flat: the circle's points beyond the chord at y = 0.8 r moved onto it.
    ring[:, 1] = np.minimum(ring[:, 1], 0.8 * radius)
    x = np.array([-0.5, 0.5]) * size
    points = np.concatenate([np.column_stack([np.full(len(ring), xi), ring]) for xi in x])
    hull = trimesh.convex.convex_hull(points)
    return np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64)


def cylinder(size: float = 0.12) -> Mesh:
    """A can: a cylinder of height ``size`` along z and diameter 0.55 ``size``, 64 sides."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=0.275 * size, height=size, sections=64)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def bottle(size: float = 0.2) -> Mesh:
    """A bottle: a body of revolution about z, height ``size``, a shoulder and a neck, 64 sides.

    Its profile (radius against height, shares of ``size``): a body of radius 0.16 to
    0.6 of the height, a shoulder narrowing to a neck of radius 0.06, and a flat
    mouth; flat at the bottom. No half turn across its axis maps it onto itself.
    """
    import trimesh

    profile = np.array(
        [
            [0.0, 0.0],
            [0.16, 0.0],
            [0.16, 0.6],
            [0.13, 0.7],
            [0.08, 0.77],
            [0.06, 0.82],
            [0.06, 1.0],
            [0.0, 1.0],
        ]
    )
    mesh = trimesh.creation.revolve(profile * size, sections=64)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    v[:, 2] -= 0.5 * size
    return v, np.asarray(mesh.faces, dtype=np.int64)


def cone(size: float = 0.08) -> Mesh:
    """A cone: height ``size`` along z, base diameter 0.75 ``size``, 64 sides."""
    import trimesh

    mesh = trimesh.creation.cone(radius=0.375 * size, height=size, sections=64)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    v[:, 2] -= 0.5 * size
    return v, np.asarray(mesh.faces, dtype=np.int64)


def box(size: float = 0.16) -> Mesh:
    """A cereal box: ``size`` x 0.65 ``size`` x 0.25 ``size`` (three distinct sides)."""
    import trimesh

    mesh = trimesh.creation.box(extents=(size, 0.65 * size, 0.25 * size))
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def hex_prism(size: float = 0.05) -> Mesh:
    """A hexagonal prism (a nut without its hole): 0.6 ``size`` high along z, corners ``size`` apart."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=0.5 * size, height=0.6 * size, sections=6)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def clipped(vertices: NDArray[np.float64], faces: NDArray[np.int64], depth: float, axis: int = 2) -> Mesh:
    """A near-twin of a mesh that differs in one feature: its top cut flat.

    Every vertex more than ``depth`` (m) below the mesh's highest point along
    ``axis`` keeps its place; those above move down onto the cutting plane (the
    same faces, so a closed mesh stays closed). At 0.15 m and ``depth=0.01`` the
    bunny loses the tips of its ears, spot its horns, the teapot its lid's knob.
    """
    if not depth > 0:
        raise InputError(f"depth must be a positive number of metres; received {depth!r}")
    v = np.array(vertices, dtype=np.float64)
    top = float(v[:, axis].max()) - depth
    v[:, axis] = np.minimum(v[:, axis], top)
    return v, np.asarray(faces, dtype=np.int64)


def _cells_surface(cells: NDArray[np.bool_], side: float) -> Mesh:
    """The closed surface of a set of cubic cells (``cells[i, j, k]`` filled), side ``side`` metres.

    Every face between a filled and an empty cell (or the outside) becomes two
    triangles wound outward; vertices are shared, so the mesh is watertight. The
    result is centred on its bounding box.
    """
    filled = np.pad(cells, 1)
    corners: list[NDArray[np.int64]] = []
    for axis in range(3):
        # A face between cell c and c + e_axis where exactly one is filled.
        ahead = np.roll(filled, -1, axis=axis)
        for outward, where in ((1, filled & ~ahead), (-1, ~filled & ahead)):
            idx = np.argwhere(where)
            base = idx.copy()
            base[:, axis] += 1  # the face's plane: the far side of cell idx
            u, v = [(axis + 1) % 3, (axis + 2) % 3]
            du, dv = np.eye(3, dtype=np.int64)[u], np.eye(3, dtype=np.int64)[v]
            quad = np.stack([base, base + du, base + du + dv, base + dv], axis=1)
            if outward < 0:
                quad = quad[:, ::-1]
            corners.append(quad)
    quads = np.concatenate(corners)
    unique, inverse = np.unique(quads.reshape(-1, 3), axis=0, return_inverse=True)
    quad_index = inverse.reshape(-1, 4)
    faces = np.concatenate([quad_index[:, [0, 1, 2]], quad_index[:, [0, 2, 3]]])
    vertices = unique.astype(np.float64) * side
    vertices -= 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return vertices, faces.astype(np.int64)


BUILTIN: dict[str, Callable[[], Mesh]] = {
    "potato": potato,
    "crystal": crystal,
    "notched-box": notched_box,
    "flatted-cylinder": flatted_cylinder,
    "holed-plate": holed_plate,
    "cylinder": cylinder,
    "bottle": bottle,
    "cone": cone,
    "box": box,
    "hex-prism": hex_prism,
}
#: The built-in shapes that are exactly symmetric (the others are not, or only nearly).
SYMMETRIC = ("cylinder", "bottle", "cone", "box", "hex-prism")
