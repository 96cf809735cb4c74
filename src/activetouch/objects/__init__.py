"""Objects: triangle meshes in their own frame, ray casting, the k-d tree, built-in shapes, data."""

from __future__ import annotations

from .model import ObjectModel
from .raycast import RayHits

__all__ = ["ObjectModel", "RayHits"]
