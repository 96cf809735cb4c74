"""Sensors that change what another one reports: the ball's front, touches that stop early."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array
from ..errors import InputError
from .interface import TouchSensor

__all__ = ["FalseContacts", "FrontOfBall"]

FloatArray = NDArray[np.float64]


class _Wrapper:
    """A sensor that changes what another one reports: the noise stream, the misses and the
    normals' s.d. are the wrapped sensor's."""

    def __init__(self, sensor: TouchSensor) -> None:
        self.sensor = sensor

    @property
    def rng(self) -> np.random.Generator:
        return self.sensor.rng

    @rng.setter
    def rng(self, value: np.random.Generator) -> None:
        self.sensor.rng = value

    @property
    def misses(self) -> int:
        return self.sensor.misses

    @property
    def last_normal(self) -> FloatArray | None:
        return self.sensor.last_normal

    @property
    def normal_noise(self) -> float | None:
        return self.sensor.normal_noise


class FrontOfBall(_Wrapper):
    """A ball sensor whose contacts are reported at the ball's front: centre plus radius along the ray.

    What an integrator without a ball model does: the fingertip's leading point taken
    as a point probe's contact. Wraps any :class:`TouchSensor` that returns centres.
    """

    def __init__(self, sensor: TouchSensor, probe_radius: float) -> None:
        super().__init__(sensor)
        self.probe_radius = float(probe_radius)

    def touch(self, origin: Any, direction: Any) -> FloatArray | None:
        """The wrapped sensor's contact moved by the radius along the (unit) ray; ``None`` for a miss."""
        contact = self.sensor.touch(origin, direction)
        if contact is None:
            return None
        d = as_float_array(direction, "direction").reshape(3)
        return contact + self.probe_radius * d / np.linalg.norm(d)


class FalseContacts(_Wrapper):
    """A sensor some of whose touches stop early, on something that is not the object.

    Once :attr:`active`, each touch that reaches the object stops instead, with
    probability ``rate``, at a uniform depth between the ray's origin and the true
    contact: a finger stopped by clutter, a cable or the table's edge. Its normal
    (where the wrapped sensor measures normals) is uniform over the directions that
    face the probe. :attr:`last_false` says whether the last touch was one.

    Parameters
    ----------
    sensor : TouchSensor
    rate : float
        The share of touches that stop early, in [0, 1).
    rng : numpy.random.Generator
        The stream of which touches stop early, and where (apart from the noise's).
    """

    def __init__(self, sensor: TouchSensor, rate: float, rng: np.random.Generator) -> None:
        if not 0.0 <= rate < 1.0:
            raise InputError(f"the share of false contacts must be in [0, 1); received {rate!r}")
        super().__init__(sensor)
        self.rate = float(rate)
        self.false_rng = rng
        self.active = False
        self.last_false = False
        self._normal: FloatArray | None = None

    @property
    def last_normal(self) -> FloatArray | None:
        if self.last_false and self.sensor.normal_noise is not None:
            return self._normal
        return self.sensor.last_normal

    def touch(self, origin: Any, direction: Any) -> FloatArray | None:
        """The wrapped sensor's contact, or, for a false one, a point before it on the ray."""
        contact = self.sensor.touch(origin, direction)
        self.last_false = False
        if contact is None or not self.active or self.false_rng.random() >= self.rate:
            return contact
        o = as_float_array(origin, "origin").reshape(3)
        d = as_float_array(direction, "direction").reshape(3)
        d = d / np.linalg.norm(d)
        self.last_false = True
        normal = self.false_rng.standard_normal(3)
        normal /= np.linalg.norm(normal)
        self._normal = -normal if normal @ d > 0 else normal
        return np.asarray(o + self.false_rng.uniform() * (contact - o), dtype=np.float64)
