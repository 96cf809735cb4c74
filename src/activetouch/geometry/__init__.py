"""Geometry: unit quaternions (scalar first), rotation vectors on SO(3), rigid poses, the support plane.

SciPy's ``Rotation`` (scalar last) is converted in one place,
:func:`~activetouch.geometry.quaternion.rotation_from_quaternion` and
:func:`~activetouch.geometry.quaternion.quaternion_from_rotation`.
"""

from __future__ import annotations

from .plane import SupportPlane
from .pose import Pose

__all__ = ["Pose", "SupportPlane"]
