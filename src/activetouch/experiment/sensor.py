"""A simulated tactile sensor: the executed ray against the mesh at the true pose."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, check_probe_radius
from ..errors import InputError
from ..estimation.log import EvidenceLog
from ..estimation.prior import PosePrior
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from ..planning.candidates import CandidateSampler

__all__ = ["SimulatedSensor", "random_touch"]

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

    Attributes
    ----------
    misses : int
        Rays that missed the object so far; a miss adds no contact.
    """

    def __init__(
        self,
        model: ObjectModel,
        true_pose: Pose,
        noise: float,
        rng: np.random.Generator,
        *,
        probe_radius: float = 0.0,
    ) -> None:
        if not (np.isfinite(noise) and noise >= 0):
            raise InputError(f"noise must be a non-negative number of metres; received {noise!r}")
        self.probe_radius = check_probe_radius(probe_radius)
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
        if not hits.hit[0]:
            self.misses += 1
            return None
        return hits.locations[0] + self.rng.normal(scale=self.noise, size=3)


def random_touch(
    sensor: SimulatedSensor,
    sampler: CandidateSampler,
    target: Pose | PosePrior,
    rng: np.random.Generator,
    log: EvidenceLog,
) -> FloatArray | None:
    """One simulated random touch: a ray drawn for ``target``, executed, recorded in ``log``.

    The one touch loop of the simulations (episodes, benchmarks, tests): the ray
    is drawn from ``rng``, the contact noise comes from the sensor's own stream, and
    the log gets the contact with its ray, or the missed ray. A :class:`Pose`
    target draws a candidate that hits the mesh at that pose; a
    :class:`PosePrior` aims where the prior lets the object be
    (:meth:`CandidateSampler.aim`), as a robot with no estimate yet must.

    Returns
    -------
    ndarray, shape (3,), or None
        The noisy contact, or ``None`` for a miss.
    """
    ray = sampler.aim(target, rng) if isinstance(target, PosePrior) else sampler.draw(target, rng, count=1)
    origin, direction = ray.origins[0], ray.directions[0]
    contact = sensor.touch(origin, direction)
    if contact is None:
        log.add_miss(origin, direction)
    else:
        log.add_contact(contact, None, origin, direction)
    return contact
