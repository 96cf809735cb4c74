"""A sensor by name: the project's own geometry or the Bullet physics engine."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .bullet import BulletSensor
from .interface import TouchSensor
from .simulated import SimulatedSensor

__all__ = ["SENSORS", "make_sensor"]

#: The sensors a sweep can simulate touches with.
SENSORS = ("simulated", "bullet")


def make_sensor(
    kind: str,
    model: ObjectModel,
    true_pose: Pose,
    noise: float,
    rng: np.random.Generator,
    *,
    probe_radius: float = 0.0,
    normal_noise: float | None = None,
    normal_rng: np.random.Generator | None = None,
    support_plane: SupportPlane | None = None,
) -> TouchSensor:
    """A sensor by name: ``"simulated"`` (:class:`SimulatedSensor`) or ``"bullet"``
    (:class:`~activetouch.sensors.bullet.BulletSensor`), both with the same interface
    (and the same table, given ``support_plane``)."""
    if kind not in SENSORS:
        raise InputError(f"sensor must be one of {', '.join(SENSORS)}; received {kind!r}")
    # Bullet's module imports pybullet (the optional physics extra) only when a sensor starts.
    sensor: type[SimulatedSensor] | type[BulletSensor] = BulletSensor if kind == "bullet" else SimulatedSensor
    return sensor(
        model,
        true_pose,
        noise,
        rng,
        probe_radius=probe_radius,
        normal_noise=normal_noise,
        normal_rng=normal_rng,
        support_plane=support_plane,
    )
