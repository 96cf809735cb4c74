"""Sensors: what executes a touch and reports a contact.

The interface (:class:`TouchSensor`) and the simulated touch loop (:func:`random_touch`,
:func:`execute`); the project's own geometry (:class:`SimulatedSensor`), the Bullet
physics engine (:class:`~activetouch.sensors.bullet.BulletSensor`, the optional
``physics`` extra, imported on demand), wrappers that change what a sensor reports
(:class:`FrontOfBall`, :class:`FalseContacts`), the noise of a measured normal
(:func:`noisy_normal`), and :func:`make_sensor`, a sensor by name.
"""

from __future__ import annotations

from .factory import SENSORS, make_sensor
from .interface import TouchSensor, execute, random_touch
from .noise import noisy_normal
from .simulated import SimulatedSensor
from .wrappers import FalseContacts, FrontOfBall

__all__ = [
    "SENSORS",
    "FalseContacts",
    "FrontOfBall",
    "SimulatedSensor",
    "TouchSensor",
    "execute",
    "make_sensor",
    "noisy_normal",
    "random_touch",
]
