"""The touch sensor's interface, and the one simulated touch loop: a ray executed and logged."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..estimation.log import EvidenceLog
from ..estimation.prior import Prior
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..planning.candidates import CandidateSampler

__all__ = ["TouchSensor", "execute", "random_touch"]

FloatArray = NDArray[np.float64]


class TouchSensor(Protocol):
    """What executes touches: :class:`SimulatedSensor`, the Bullet fingertip, or a robot's log.

    ``touch(origin, direction)`` returns the contact (3,) or ``None`` for a miss;
    ``rng`` is the noise stream (an episode swaps it between phases) and ``misses``
    counts the rays that touched nothing.
    """

    rng: np.random.Generator

    @property
    def misses(self) -> int:
        """Rays that touched nothing so far."""

    @property
    def last_normal(self) -> FloatArray | None:
        """The normal measured at the last touch (unit, outward, world frame), or ``None``."""

    @property
    def normal_noise(self) -> float | None:
        """The s.d. (radians) of the normals it measures; ``None``: it measures none."""

    def touch(self, origin: Any, direction: Any) -> FloatArray | None:
        """The contact of one executed ray, or ``None`` for a miss."""


def random_touch(
    sensor: TouchSensor,
    sampler: CandidateSampler,
    target: Pose | Prior,
    rng: np.random.Generator,
    log: EvidenceLog,
    *,
    backoff: float = 0.0,
    table: tuple[SupportPlane, float, float] | None = None,
) -> FloatArray | None:
    """One simulated random touch: a ray drawn for ``target``, executed, recorded in ``log``.

    The one touch loop of the simulations (episodes, benchmarks, tests): the ray
    is drawn from ``rng``, the contact noise comes from the sensor's own stream, and
    the log gets the contact with its ray, or the missed ray. A :class:`Pose`
    target draws a candidate that hits the mesh at that pose; a
    :class:`PosePrior` aims where the prior lets the object be
    (:meth:`CandidateSampler.aim`), as a robot with no estimate yet must.
    ``backoff`` (m): see :func:`execute`. ``table``: ``(plane, probe radius, noise
    s.d.)``, a contact on the table (:meth:`SupportPlane.touches`) is logged as a miss
    of the object.

    Returns
    -------
    ndarray, shape (3,), or None
        The noisy contact, or ``None`` for a miss.
    """
    ray = sampler.aim(target, rng) if isinstance(target, Prior) else sampler.draw(target, rng, count=1)
    direction = ray.directions[0]
    origin, contact = execute(sensor, ray.origins[0], direction, backoff)
    if contact is not None and table is not None and table[0].touches(contact[None], table[1], table[2])[0]:
        contact = None  # the table, not the object: the ray went past it
    if contact is None:
        log.add_miss(origin, direction)
    else:
        log.add_contact(contact, None, origin, direction, sensor.last_normal, sensor.normal_noise)
    return contact


def execute(
    sensor: TouchSensor, origin: FloatArray, direction: FloatArray, backoff: float = 0.0
) -> tuple[FloatArray, FloatArray | None]:
    """Execute a ray, its origin first moved ``backoff`` metres back along it: (that origin, the contact).

    A ball starts its approach behind a ray planned for a point, clear of the
    object; the ray is the same line, so a point probe's contact on it is the same,
    and the origin returned is the one to log with the contact.
    """
    if backoff:
        origin = origin - backoff * direction
    return origin, sensor.touch(origin, direction)
