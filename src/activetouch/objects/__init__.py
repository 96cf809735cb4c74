"""Objects: meshes in their own frame, ray casting, the k-d tree, built-in shapes, data, stable poses."""

from __future__ import annotations

from .model import ObjectModel
from .raycast import RayHits
from .stable import StablePoses, stable_poses

__all__ = ["ObjectModel", "RayHits", "StablePoses", "stable_poses"]
