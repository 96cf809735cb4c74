"""A simulated tactile sensor: the executed ray against the mesh at the true pose."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, check_probe_radius
from ..errors import InputError
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .noise import noisy_normal

__all__ = ["SimulatedSensor"]

FloatArray = NDArray[np.float64]


class SimulatedSensor:
    """Touches a posed mesh along rays and reports noisy contacts.

    Parameters
    ----------
    model : ObjectModel
        The object.
    true_pose : Pose
        Where the object really is.
    noise : float
        Standard deviation of the Gaussian contact noise per axis, metres (the
        paper's ``N(0, 5e-3)`` read as a standard deviation, docs/method.md §4).
    rng : numpy.random.Generator
        Source of the noise.
    probe_radius : float
        The fingertip's radius, metres. 0 (the paper's): the contact is the ray's
        first hit. Above 0 it is the centre of a ball of this radius at first contact
        along the ray (the exact swept ball, :meth:`ObjectModel.cast`), as a robot's
        forward kinematics gives it.
    normal_noise : float, optional
        Measure the contact normal too, with this s.d. (radians): the touched face's
        outward normal (the ball's offset-surface normal for a ball), perturbed by
        :func:`noisy_normal` from ``normal_rng``; :attr:`last_normal`.
    normal_rng : numpy.random.Generator, optional
        Source of the normals' noise (its own, so that the contacts' noise is the
        same with and without normals).
    support_plane : SupportPlane, optional
        A table: a ray that comes down to it before touching the object stops there,
        and its contact is the table's (the ball's centre its radius above it).

    Attributes
    ----------
    misses : int
        Rays that missed the object so far; a miss adds no contact.
    last_table : bool
        Whether the last touch stopped on the table.
    """

    def __init__(
        self,
        model: ObjectModel,
        true_pose: Pose,
        noise: float,
        rng: np.random.Generator,
        *,
        probe_radius: float = 0.0,
        normal_noise: float | None = None,
        normal_rng: np.random.Generator | None = None,
        support_plane: SupportPlane | None = None,
    ) -> None:
        if not (np.isfinite(noise) and noise >= 0):
            raise InputError(f"noise must be a non-negative number of metres; received {noise!r}")
        self.probe_radius = check_probe_radius(probe_radius)
        self.support_plane = support_plane
        self.last_table = False
        self.normal_noise = normal_noise
        self.normal_rng = normal_rng if normal_rng is not None else np.random.default_rng(0)
        self.last_normal: FloatArray | None = None
        self.model = model
        self.true_pose = true_pose
        self.noise = float(noise)
        self.rng = rng
        self.misses = 0

    def touch(self, origin: Any, direction: Any) -> FloatArray | None:
        """Execute one ray; the noisy first hit (3,), or ``None`` for a miss."""
        o = as_float_array(origin, "origin").reshape(1, 3)
        d = as_float_array(direction, "direction").reshape(1, 3)
        hits = self.model.intersect(o, d, pose=self.true_pose, radius=self.probe_radius)
        self.last_normal = None
        unit = d[0] / np.linalg.norm(d[0])
        table = (
            math.inf
            if self.support_plane is None
            else float(self.support_plane.ray_distance(o, unit[None], self.probe_radius)[0])
        )
        self.last_table = table < (hits.distances[0] if hits.hit[0] else math.inf)
        if self.last_table:
            assert self.support_plane is not None  # a finite distance to the table needs one
            contact = o[0] + table * unit + self.rng.normal(scale=self.noise, size=3)
            if self.normal_noise is not None:
                self.last_normal = noisy_normal(
                    self.support_plane.normal, unit, self.normal_noise, self.normal_rng
                )
            return contact
        if not hits.hit[0]:
            self.misses += 1
            return None
        contact = hits.locations[0] + self.rng.normal(scale=self.noise, size=3)
        if self.normal_noise is not None:
            normal = self.model.hit_normals(hits, self.true_pose)[0]
            self.last_normal = noisy_normal(normal, unit, self.normal_noise, self.normal_rng)
        return contact
