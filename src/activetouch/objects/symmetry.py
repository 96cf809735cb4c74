"""Rotational symmetries of a mesh: the rotations about its centroid that map its surface onto itself.

An object with a true symmetry has several right answers: a cuboid posed upside
down is the same cuboid. The error of an estimate is then its error to the
nearest symmetric equivalent of the truth (:func:`nearest_equivalent`).

Detection tries the rotations by ``2 pi / k`` (``k`` in :data:`ORDERS`) about each
principal axis of the surface's second moment, keeps those under which the
surface samples stay on the surface, and closes the set under composition. It
finds the symmetries of boxes, prisms and bodies of revolution (whose continuous
symmetry it reports as the largest order it tries) whose principal axes are
distinct; a symmetry about an axis that is not principal is not found.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..geometry import so3
from ..geometry.pose import Pose
from ..geometry.quaternion import quaternion_from_matrix
from .model import ObjectModel

__all__ = ["ORDERS", "nearest_equivalent", "symmetries"]

FloatArray = NDArray[np.float64]

#: Orders of the rotations tried about each principal axis.
ORDERS = (2, 3, 4, 5, 6, 8)
#: A rotation is a symmetry when 99 % of the surface samples land within this share of
#: the mesh's longest side of the surface (0.5 %: 0.75 mm at 0.15 m, below a touch's noise).
RELATIVE_TOLERANCE = 0.005
#: Surface samples checked per rotation.
CHECK_POINTS = 4000
#: Samples searched at a time: most rotations that are no symmetry fail within the first chunk.
CHUNK = 500
#: The share of the checked samples that must lie within the tolerance.
QUANTILE = 0.99


def symmetries(model: ObjectModel, tolerance: float | None = None) -> FloatArray:
    """The rotations ``S`` (object frame, about the centroid) that map the surface onto itself, (S, 3, 3).

    ``S[0]`` is the identity; a mesh with no symmetry gives only it. A point ``p``
    of the surface maps to ``c + S (p - c)``, with ``c`` the area centroid.

    Parameters
    ----------
    model : ObjectModel
    tolerance : float, optional
        Largest distance (m) of the mapped samples (99th percentile) to the
        surface; default 0.5 % of the longest side.
    """
    tol = RELATIVE_TOLERANCE * float(np.max(model.extents)) if tolerance is None else float(tolerance)
    axes = np.linalg.eigh(_surface_moment(model))[1].T
    # A fixed subset of the samples is plenty to refute a rotation that is no symmetry.
    count = len(model.surface_points)
    pick = np.random.default_rng(0).choice(count, min(count, CHECK_POINTS), replace=False)
    points = model.surface_points[pick]
    found = [np.eye(3)]
    for axis in axes:
        for order in ORDERS:
            rot = so3.exp((2.0 * math.pi / order) * axis)
            if not _contains(found, rot) and _maps_onto_itself(model, points, rot, tol):
                found.append(rot)
    return _closure(found)


def _surface_moment(model: ObjectModel) -> FloatArray:
    """The surface's second moment about the centroid, exact per triangle, (3, 3).

    For a triangle of area ``A`` and corners ``a, b, c``:
    ``integral x x^T dA = A / 12 (a a^T + b b^T + c c^T + s s^T)``, ``s = a + b + c``;
    exact, where random samples would tilt the axes by their noise.
    """
    tri = model.vertices[model.faces] - model.centroid
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = tri.sum(axis=1)
    outer = np.einsum("fki,fkj->fij", tri, tri) + np.einsum("fi,fj->fij", total, total)
    return np.asarray(np.einsum("f,fij->ij", area / 12.0, outer), dtype=np.float64)


def _maps_onto_itself(model: ObjectModel, points: FloatArray, rot: FloatArray, tolerance: float) -> bool:
    """Whether the 99th percentile of the moved samples' distances to the surface is below ``tolerance``.

    The distance is to the nearest sample's tangent plane: free of the samples'
    spacing. The samples are searched a chunk at a time: once ``n - j`` of them lie
    beyond the tolerance, with ``j = floor(0.99 (n - 1))``, the two order statistics
    that the percentile interpolates between lie beyond it too, so the rotation fails
    without searching the rest (most rotations tried are no symmetry).
    """
    c = model.centroid
    moved = (points - c) @ rot.T + c
    n = len(moved)
    beyond_allowed = n - math.floor(QUANTILE * (n - 1))
    distances = np.empty(n)
    beyond = 0
    for begin in range(0, n, CHUNK):
        part = np.abs(model.plane_offsets(moved[begin : begin + CHUNK]))
        distances[begin : begin + CHUNK] = part
        beyond += int(np.count_nonzero(part >= tolerance))
        if beyond >= beyond_allowed:
            return False
    return bool(np.quantile(distances, QUANTILE) < tolerance)


def _contains(group: list[FloatArray], rot: FloatArray) -> bool:
    return any(np.allclose(g, rot, atol=1e-6) for g in group)


def _closure(generators: list[FloatArray]) -> FloatArray:
    """The set of all products of ``generators`` (a finite group of rotations), identity first."""
    group = np.eye(3)[None]
    frontier = list(generators)
    while frontier:
        rot = frontier.pop()
        if np.any(np.all(np.abs(group - rot) < 1e-6, axis=(1, 2))):
            continue
        group = np.concatenate([group, rot[None]])
        frontier.extend(rot @ g for g in generators)
    return group


def nearest_equivalent(estimate: Pose, truth: Pose, symmetric: FloatArray, centroid: FloatArray) -> Pose:
    """The symmetric equivalent of ``truth`` nearest to ``estimate`` in rotation.

    Parameters
    ----------
    estimate, truth : Pose
    symmetric : ndarray, shape (S, 3, 3)
        The mesh's symmetries (:func:`symmetries`).
    centroid : ndarray, shape (3,)
        The model's area centroid (object frame), which every equivalent keeps in place.

    Returns
    -------
    Pose
        ``(R S, t + R c - R S c)`` for the ``S`` whose rotation is nearest to the
        estimate's; ``truth`` itself when the mesh has no symmetry.
    """
    if len(symmetric) <= 1:
        return truth
    rot = truth.rotation @ symmetric
    angles = so3.angle(estimate.rotation.T[None] @ rot)
    best = int(np.argmin(angles))
    if best == 0:
        return truth
    r = rot[best]
    return Pose(quaternion_from_matrix(r), truth.translation + truth.rotation @ centroid - r @ centroid)
