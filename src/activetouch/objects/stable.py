"""The stable poses of a model resting on a plane: which face is down, and how likely each is.

An object at rest on a table lies on a face of its convex hull whose centre-of-mass
projection falls inside that face (Wallack and Canny, ICRA 1995: a resting object is
a finite set of planar problems). trimesh's ``compute_stable_poses`` finds them with
their quasi-static probabilities: the share of orientations that, dropped onto the
plane, topple into each. They are found once per model and process.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .model import ObjectModel

__all__ = ["StablePoses", "stable_poses"]

FloatArray = NDArray[np.float64]

#: Stable poses less likely than this are left out (and the others renormalised): they
#: are slivers of the hull that a real object balances on only by chance.
MIN_PROBABILITY = 0.005


@dataclass(frozen=True, eq=False)
class StablePoses:
    """The ways a model rests on a plane ``z = 0`` with the normal ``+z``.

    Attributes
    ----------
    rotations : ndarray, shape (K, 3, 3)
        Object-frame to rest-frame rotations: with ``R_k`` the object lies on its
        ``k``-th resting face, down being ``-z``.
    probabilities : ndarray, shape (K,)
        Quasi-static probabilities, summing to 1, most likely first.
    heights : ndarray, shape (K,)
        Height (m) of the model's area centroid above the plane in each.
    """

    rotations: FloatArray
    probabilities: FloatArray
    heights: FloatArray

    def __len__(self) -> int:
        return int(self.probabilities.shape[0])

    @property
    def down(self) -> FloatArray:
        """Each pose's downward direction in the object frame, ``R_k^T (0, 0, -1)``, shape (K, 3)."""
        return np.asarray(-self.rotations[:, 2, :], dtype=np.float64)


@functools.lru_cache(maxsize=16)
def stable_poses(model: ObjectModel) -> StablePoses:
    """The stable poses of ``model`` (cached per model and process).

    Raises
    ------
    InputError
        trimesh finds none (a degenerate, flat mesh).
    """
    import trimesh

    transforms, probabilities = trimesh.poses.compute_stable_poses(model.mesh)
    transforms = np.asarray(transforms, dtype=np.float64)
    probabilities = np.asarray(probabilities, dtype=np.float64)
    keep = probabilities >= MIN_PROBABILITY
    if not np.any(keep):
        raise InputError(f"{model.name!r} has no stable pose on a plane: is the mesh flat or degenerate?")
    order = np.argsort(-probabilities[keep], kind="stable")
    rotations = transforms[keep][order, :3, :3]
    prob = probabilities[keep][order]
    # The lowest vertex touches the plane; the centroid's height above it follows.
    lowest = np.min(np.einsum("kij,vj->kvi", rotations, model.vertices)[..., 2], axis=1)
    heights = np.einsum("kj,j->k", rotations[:, 2, :], model.centroid) - lowest
    return StablePoses(rotations, prob / prob.sum(), heights)
