"""Near-symmetries of a mesh: rigid motions that map most of its surface onto itself.

A **near-symmetry** is weaker than a symmetry (:mod:`.symmetry`): a rigid motion under
which most of the surface lands within a touch's noise of itself, while the rest (a
notch, a flat, a hole) moves. Such a part is *not* symmetric, so a turned estimate is
wrong, but few touches cannot tell the two apart: the estimator keeps every
near-symmetric *twin* of its modes in its bank until the evidence decides.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry import so3
from . import kdtree
from .model import ObjectModel
from .symmetry import ORDERS, SymmetryGroup, surface_moment

__all__ = ["NearSymmetries", "near_symmetries", "principal_turns", "surface_deviation"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NearSymmetries:
    """The rigid motions that map a surface nearly onto itself, best aligned (smallest 90th percentile) first.

    A surface point ``p`` (object frame) maps to ``rotations[k] (p - c) + c + offsets[k]``
    with ``c`` the area centroid.

    Attributes
    ----------
    rotations : ndarray, shape (K, 3, 3)
    offsets : ndarray, shape (K, 3)
        Metres.
    median, p90 : ndarray, shape (K,)
        The median and 90th percentile of the mapped samples' distances to the
        surface, metres (:func:`surface_deviation`).
    """

    rotations: FloatArray
    offsets: FloatArray
    median: FloatArray
    p90: FloatArray

    def __len__(self) -> int:
        return len(self.median)

    @classmethod
    def none(cls) -> NearSymmetries:
        """No near-symmetry."""
        return cls(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

    def within(self, tolerance: float, limit: int) -> NearSymmetries:
        """The first ``limit`` (the best aligned) whose median deviation is below ``tolerance`` (m)."""
        keep = np.flatnonzero(self.median < tolerance)[:limit]
        return NearSymmetries(self.rotations[keep], self.offsets[keep], self.median[keep], self.p90[keep])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: each motion's rotation angle (degrees), axis, offset and deviations (mm)."""
        out = []
        for rot, off, med, p90 in zip(self.rotations, self.offsets, self.median, self.p90, strict=True):
            vec = so3.log(rot[None])[0]
            angle = float(np.linalg.norm(vec))
            out.append(
                {
                    "angle_deg": math.degrees(angle),
                    "axis": (vec / angle).tolist() if angle > 0 else [0.0, 0.0, 1.0],
                    "offset_mm": (1000.0 * off).tolist(),
                    "median_mm": 1000.0 * float(med),
                    "p90_mm": 1000.0 * float(p90),
                }
            )
        return {"near_symmetries": out}


#: Largest median deviation (share of the longest side) of a near-symmetry worth keeping:
#: 5 %, 7.5 mm at 0.15 m, above any sensor's half noise a session would use it at.
NEAR_RELATIVE_TOLERANCE = 0.05
#: Point-to-plane steps that align a near-symmetry's motion to the surface.
ALIGN_STEPS = 8
#: Samples the alignment steps use (the first of the checked ones).
ALIGN_POINTS = 600
#: The alignment uses the samples within this many times the median distance (or 0.1 mm).
TRIM = 2.5
#: Surface samples checked per candidate near-symmetry.
NEAR_CHECK_POINTS = 2000
#: Turns closer than this are one twin, and a turn closer than this to the identity is
#: none: within it the bank's own draws around a mode already reach (radians, 30 degrees).
TWIN_SEPARATION = math.radians(30.0)


@functools.lru_cache(maxsize=16)
def near_symmetries(model: ObjectModel) -> NearSymmetries:
    """The model's near-symmetries that are not exact symmetries, found once per model.

    Candidates are the turns by ``2 pi j / k`` (``k`` in :data:`ORDERS`) about each
    principal axis of the surface, as :func:`~.symmetry.detect_symmetry` tries. Each is aligned by a
    few trimmed point-to-plane steps (its rotation and an offset: the feature that
    breaks the symmetry also moves the centroid, so a turn about it does not land
    the rest of the surface on itself), and kept when its median deviation is below
    :data:`NEAR_RELATIVE_TOLERANCE` of the longest side. Turns within
    :data:`TWIN_SEPARATION` of each other (up to an exact symmetry) are one twin,
    the best aligned; a turn that close to the identity or to an exact symmetry (the
    model's group, :attr:`~.model.ObjectModel.symmetry`, declared or detected) is none.

    Returns
    -------
    NearSymmetries
        Best aligned first; empty for a part with none.
    """
    cap = NEAR_RELATIVE_TOLERANCE * float(np.max(model.extents))
    exact = model.symmetry
    axes = np.linalg.eigh(surface_moment(model))[1].T
    count = len(model.surface_points)
    pick = np.random.default_rng(1).choice(count, min(count, NEAR_CHECK_POINTS), replace=False)
    points = model.surface_points[pick]
    c = model.centroid
    found: list[tuple[FloatArray, FloatArray, float, float]] = []
    for axis in axes:
        for order in ORDERS:
            for j in range(1, order):
                rot = so3.exp((2.0 * math.pi * j / order) * axis)
                if _near_any(exact, rot, [np.eye(3)], TWIN_SEPARATION):
                    continue
                # A turn that leaves most of the surface far away is no near-symmetry, aligned
                # or not: only the centroid's shift needs the alignment.
                moved = (points - c) @ rot.T + c
                if np.median(surface_deviation(model, moved)) > 2.0 * cap:
                    continue
                rot_a, offset = _align(model, points[:ALIGN_POINTS], rot, cap)
                dev = surface_deviation(model, (points - c) @ rot_a.T + c + offset)
                med = float(np.median(dev))
                if med < cap and not _near_any(exact, rot_a, [np.eye(3)], TWIN_SEPARATION):
                    found.append((rot_a, offset, med, float(np.quantile(dev, 0.9))))
    # Best aligned first: the 90th percentile tells a turn that moves one feature (a half
    # turn of a plate) from one that moves whole sides (a quarter turn of it), where the
    # median of both is about 0.
    found.sort(key=lambda f: (f[3], f[2]))
    kept: list[tuple[FloatArray, FloatArray, float, float]] = []
    for motion in found:
        # One twin per place the part can be turned to: turns closer than TWIN_SEPARATION
        # (or than that to E S, E an exact symmetry) are one twin, the best aligned.
        if not _near_any(exact, motion[0], [k[0] for k in kept], TWIN_SEPARATION):
            kept.append(motion)
    if not kept:
        return NearSymmetries.none()
    return NearSymmetries(
        np.array([k[0] for k in kept]),
        np.array([k[1] for k in kept]),
        np.array([k[2] for k in kept]),
        np.array([k[3] for k in kept]),
    )


@functools.lru_cache(maxsize=16)
def principal_turns(model: ObjectModel) -> FloatArray:
    """The half turns and quarter turns about the surface's principal axes, ``(9, 3, 3)``.

    Where a part is nearly symmetric, a wrong estimate is most often one of these turns
    of the right one (a flipped box, a plate turned over): the renewed search of the
    ``hypotheses`` estimator tries them from its best mode.
    """
    axes = np.linalg.eigh(surface_moment(model))[1].T
    angles = (math.pi, 0.5 * math.pi, -0.5 * math.pi)
    return np.array([so3.exp(angle * axis) for angle in angles for axis in axes])


def surface_deviation(model: ObjectModel, points: FloatArray) -> FloatArray:
    """Distance (m) of object-frame points ``(n, 3)`` to the surface, from the dense sample.

    The larger of the distance to the nearest sample's tangent plane and the
    distance to the nearest sample less the samples' spacing ``sqrt(area / n)``:
    the plane alone calls a point in a face's plane but beyond its edge (over a
    slot) on the surface; the sample alone adds its spacing to every distance.
    """
    tree = model.point_tree
    index, dist2 = kdtree.nearest(points, tree, np.full(len(points), -1, dtype=np.int64))
    plane = np.abs(np.einsum("ij,ij->i", points - tree.points[index], tree.normals[index]))
    spacing = math.sqrt(model.area / len(model.surface_points))
    return np.asarray(np.maximum(plane, np.sqrt(dist2) - spacing), dtype=np.float64)


def _near_any(exact: SymmetryGroup, rot: FloatArray, others: list[FloatArray], angle: float) -> bool:
    """Whether ``rot`` is within ``angle`` (radians) of ``S E``, ``S`` one of ``others``, ``E`` exact."""
    if not others:
        return False
    return bool(np.any(exact.angle(np.asarray(others), rot) < angle))


def _align(
    model: ObjectModel, points: FloatArray, rot: FloatArray, cap: float
) -> tuple[FloatArray, FloatArray]:
    """The motion ``p -> R (p - c) + c + o`` from ``R = rot, o = 0``, refined: trimmed point-to-plane.

    Only the samples that land within ``cap`` of the surface pull (the feature's
    do not: they have nothing to land on). The step ``(phi, dt)`` moves a point
    ``m = R (p - c) + c + o`` to ``m + phi x R (p - c) + dt``.
    """
    c = model.centroid
    tree = model.point_tree
    offset = np.zeros(3)
    for _ in range(ALIGN_STEPS):
        arm = (points - c) @ rot.T
        moved = arm + c + offset
        index, _ = kdtree.nearest(moved, tree, np.full(len(moved), -1, dtype=np.int64))
        normal = tree.normals[index]
        r = np.einsum("ij,ij->i", moved - tree.points[index], normal)
        # Trimmed: the feature's samples, with nothing to land on, would pull the rest off.
        use = np.abs(r) < min(cap, max(TRIM * float(np.median(np.abs(r))), 1e-4))
        if np.count_nonzero(use) < 6:
            break
        jac = np.concatenate([np.cross(arm[use], normal[use]), normal[use]], axis=1)
        step = np.linalg.lstsq(jac, -r[use], rcond=None)[0]
        rot = so3.exp(step[:3]) @ rot
        offset = offset + step[3:]
        if np.linalg.norm(step[:3]) + 100.0 * np.linalg.norm(step[3:]) < 1e-7:
            break
    return rot, offset
