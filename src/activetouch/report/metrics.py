"""Pose-error metrics (docs/method.md §5).

ADD: Hinterstoisser et al., "Model based training, detection and pose estimation
of texture-less 3D objects in heavily cluttered scenes", ACCV 2012,
doi:10.1007/978-3-642-37331-2_42; ADI is its variant for ambiguous objects.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..geometry.pose import Pose
from ..geometry.quaternion import geodesic_angle

__all__ = [
    "SUCCESS_POSITION_M",
    "SUCCESS_ROTATION_DEG",
    "add",
    "adi",
    "position_error",
    "rotation_error_deg",
    "success",
]

FloatArray = NDArray[np.float64]

#: Success: rotation error below this (degrees) and position error below the next (metres).
SUCCESS_ROTATION_DEG = 5.0
SUCCESS_POSITION_M = 0.005


def position_error(estimate: Pose, truth: Pose) -> float:
    """``‖t̂ - t‖`` in metres."""
    return float(np.linalg.norm(estimate.translation - truth.translation))


def rotation_error_deg(estimate: Pose, truth: Pose) -> float:
    """Geodesic angle between the rotations, ``arccos((tr(R̂ R^T) - 1)/2)``, degrees."""
    return float(np.degrees(geodesic_angle(estimate.quaternion, truth.quaternion)))


def add(points: FloatArray, estimate: Pose, truth: Pose) -> float:
    """Average distance of model points ``(n, 3)`` between the two poses, metres."""
    return float(np.mean(np.linalg.norm(estimate.apply(points) - truth.apply(points), axis=1)))


def adi(
    points: FloatArray,
    estimate: Pose,
    truth: Pose,
    nearest: Callable[[FloatArray], FloatArray] | None = None,
) -> float:
    """ADD-S: mean distance of each true-posed point to the nearest estimate-posed point, metres.

    Computed in the object frame: ``min_j ‖T̂ o_j - T o_i‖ = min_j ‖o_j - T̂⁻¹ T o_i‖``.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Model points whose true-posed copies are averaged over.
    estimate, truth : Pose
    nearest : callable, optional
        Distance from object-frame points to the nearest model point, for example
        :meth:`ObjectModel.nearest_vertex_distance` (whose vertices may be more
        than ``points``); default: a k-d tree over ``points``.
    """
    search = nearest if nearest is not None else (lambda q: cKDTree(points).query(q)[0])
    moved = estimate.inverse_apply(truth.apply(points))
    return float(np.mean(search(moved)))


def success(rotation_error_deg: Any, position_error_m: Any) -> NDArray[np.bool_]:
    """Whether each estimate succeeded: rotation < 5 deg and position at the frame origin < 5 mm."""
    rot = np.asarray(rotation_error_deg, dtype=np.float64)
    pos = np.asarray(position_error_m, dtype=np.float64)
    return np.asarray((rot < SUCCESS_ROTATION_DEG) & (pos < SUCCESS_POSITION_M))
