"""A simulated tactile sensor: the executed ray against the mesh at the true pose."""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, check_probe_radius
from ..errors import InputError
from ..estimation.log import EvidenceLog
from ..estimation.prior import PosePrior
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from ..planning.candidates import CandidateSampler

__all__ = [
    "FalseContacts",
    "FrontOfBall",
    "SimulatedSensor",
    "TouchSensor",
    "execute",
    "make_sensor",
    "noisy_normal",
    "random_touch",
]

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


def noisy_normal(
    normal: FloatArray, direction: FloatArray, sd: float, rng: np.random.Generator
) -> FloatArray:
    """A measured normal: ``normal`` turned outward (against the unit ray ``direction``), plus
    Gaussian noise of ``sd`` per axis, renormalised (for small ``sd``, about ``sd`` radians per
    tangent axis, as the von Mises-Fisher with ``κ = 1 / sd²``); kept outward."""
    n = -normal if float(normal @ direction) > 0 else normal
    noisy = n + rng.normal(scale=sd, size=3)
    noisy /= np.linalg.norm(noisy)
    along = float(noisy @ direction)
    if along > 0:  # noise past the tangent plane: a sensor reports an outward normal
        noisy = noisy - (along + 1e-9) * direction
        noisy /= np.linalg.norm(noisy)
    return np.asarray(noisy, dtype=np.float64)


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
    (:class:`~activetouch.experiment.bullet.BulletSensor`), both with the same interface
    (and the same table, given ``support_plane``)."""
    if kind == "simulated":
        return SimulatedSensor(
            model,
            true_pose,
            noise,
            rng,
            probe_radius=probe_radius,
            normal_noise=normal_noise,
            normal_rng=normal_rng,
            support_plane=support_plane,
        )
    if kind == "bullet":
        from .bullet import BulletSensor

        return BulletSensor(
            model,
            true_pose,
            noise,
            rng,
            probe_radius=probe_radius,
            normal_noise=normal_noise,
            normal_rng=normal_rng,
            support_plane=support_plane,
        )
    raise InputError(f"sensor must be 'simulated' or 'bullet'; received {kind!r}")


def random_touch(
    sensor: TouchSensor,
    sampler: CandidateSampler,
    target: Pose | PosePrior,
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
    ray = sampler.aim(target, rng) if isinstance(target, PosePrior) else sampler.draw(target, rng, count=1)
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
