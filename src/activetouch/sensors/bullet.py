"""Touches from a physics engine: a ball fingertip driven along each ray in Bullet (pybullet).

The project's own sensor (:class:`~.sensor.SimulatedSensor`) answers with the
project's own geometry. This one asks an engine nobody here wrote: the object is
a static concave triangle mesh (``GEOM_FORCE_CONCAVE_TRIMESH``) at the true pose,
the fingertip a sphere of the probe's radius, and Bullet's narrow phase
(``getClosestPoints``, the distance between the two shapes) decides where the
ball first touches. The ball is advanced along the ray by the distance Bullet
reports (sphere tracing: it cannot touch anything nearer than that), until that
distance is below ``tolerance`` (first contact found to 0.01 mm by default) or
the ball has passed the object. Noise is added afterwards, from the sensor's
stream, exactly as the simulated sensor adds it, so that paired runs see the
same noise draws.

Needs the optional extra ``physics`` (``pip install "activetouch[physics]"``).
pybullet's own example meshes are never used.
"""

from __future__ import annotations

import contextlib
import math
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, check_probe_radius
from ..errors import BackendError, InputError
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .noise import noisy_normal

__all__ = ["BulletSensor", "bullet_available"]

FloatArray = NDArray[np.float64]

#: Rays whose ball has not touched after this many steps count as misses (a ray that
#: grazes the object for its whole length; none did in 10,000 rays on the bunny).
MAX_STEPS = 5000


def bullet_available() -> bool:
    """Whether pybullet is installed."""
    import importlib.util

    return importlib.util.find_spec("pybullet") is not None


def _import_pybullet() -> Any:
    """pybullet, imported with its build banner (written to the process's stderr) silenced.

    The banner would land among a command's messages, once per worker process.
    """
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


class BulletSensor:
    """A ball fingertip moved along rays in Bullet until it touches the posed mesh.

    The same interface as :class:`~.sensor.SimulatedSensor`: :meth:`touch` returns
    the ball's centre at first contact plus Gaussian noise, or ``None`` for a miss;
    ``rng`` and ``misses`` are the same attributes.

    Parameters
    ----------
    model : ObjectModel
        The object, given to Bullet as a static concave triangle mesh.
    true_pose : Pose
        Where the object really is.
    noise : float
        Standard deviation of the contact noise per axis, metres.
    rng : numpy.random.Generator
        Source of the noise.
    probe_radius : float
        The sphere's radius, metres (> 0).
    tolerance : float
        The ball stops once Bullet reports it within this distance of the object
        (metres; default 1e-5, 0.01 mm), then advances by that last distance.
    normal_noise : float, optional
        Measure the normal too: Bullet's contact normal, perturbed with this s.d.
        (radians) by :func:`~.sensor.noisy_normal` from ``normal_rng``.
    normal_rng : numpy.random.Generator, optional
        Source of the normals' noise.
    support_plane : SupportPlane, optional
        A table, given to Bullet as a static plane: the ball stops on whichever it
        touches first, the object or the table (:attr:`last_table`).

    Attributes
    ----------
    misses : int
        Rays that missed the object so far.
    last_normal : ndarray, shape (3,), or None
        The normal measured at the last touch (with ``normal_noise``), ``None`` after a
        miss or without ``normal_noise``.
    bullet_normal : ndarray, shape (3,), or None
        Bullet's own contact normal at the last touch (unit, from the object towards
        the ball's centre, world frame), ``None`` after a miss.
    """

    def __init__(
        self,
        model: ObjectModel,
        true_pose: Pose,
        noise: float,
        rng: np.random.Generator,
        *,
        probe_radius: float,
        tolerance: float = 1e-5,
        normal_noise: float | None = None,
        normal_rng: np.random.Generator | None = None,
        support_plane: SupportPlane | None = None,
    ) -> None:
        if not bullet_available():
            raise BackendError(
                "the Bullet sensor needs pybullet: pip install 'activetouch[physics]' "
                "(or pip install pybullet)"
            )
        if not (np.isfinite(noise) and noise >= 0):
            raise InputError(f"noise must be a non-negative number of metres; received {noise!r}")
        radius = check_probe_radius(probe_radius)
        if radius <= 0:
            raise InputError("the Bullet sensor moves a ball: probe_radius must be above 0 metres")
        if not (np.isfinite(tolerance) and 0 < tolerance < radius):
            raise InputError(
                f"tolerance must be a positive number of metres below the radius; received {tolerance!r}"
            )
        pybullet = _import_pybullet()
        self._bullet: Any = pybullet
        self.model = model
        self.true_pose = true_pose
        self.noise = float(noise)
        self.rng = rng
        self.probe_radius = radius
        self.tolerance = float(tolerance)
        self.misses = 0
        self.normal_noise = normal_noise
        self.normal_rng = normal_rng if normal_rng is not None else np.random.default_rng(0)
        self.last_normal: FloatArray | None = None
        self.bullet_normal: FloatArray | None = None
        self._client = pybullet.connect(pybullet.DIRECT)
        shape = pybullet.createCollisionShape(
            pybullet.GEOM_MESH,
            vertices=model.vertices.tolist(),
            indices=model.faces.ravel().astype(int).tolist(),
            flags=pybullet.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=self._client,
        )
        w, x, y, z = true_pose.quaternion
        self._object = pybullet.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=shape,
            basePosition=true_pose.translation.tolist(),
            baseOrientation=[float(x), float(y), float(z), float(w)],
            physicsClientId=self._client,
        )
        sphere = pybullet.createCollisionShape(
            pybullet.GEOM_SPHERE, radius=radius, physicsClientId=self._client
        )
        self._ball = pybullet.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=sphere, physicsClientId=self._client
        )
        self.support_plane = support_plane
        self.last_table = False
        self._table: int | None = None
        if support_plane is not None:
            plane = pybullet.createCollisionShape(
                pybullet.GEOM_PLANE, planeNormal=support_plane.normal.tolist(), physicsClientId=self._client
            )
            self._table = pybullet.createMultiBody(
                baseMass=0,
                baseCollisionShapeIndex=plane,
                basePosition=(support_plane.offset * support_plane.normal).tolist(),
                physicsClientId=self._client,
            )
        # The object's bounding sphere (world frame) grown by the radius: where the travel matters.
        local = model.vertices
        middle = 0.5 * (local.min(axis=0) + local.max(axis=0))
        self._centre = true_pose.apply(middle[None])[0]
        self._reach = float(np.max(np.linalg.norm(local - middle, axis=1))) + radius

    def close(self) -> None:
        """Disconnect from Bullet (also done when the sensor is garbage-collected)."""
        if self._client is not None:
            self._bullet.disconnect(physicsClientId=self._client)
            self._client = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown: pybullet may already be gone
            self.close()

    def first_contact(self, origin: FloatArray, direction: FloatArray) -> tuple[float, FloatArray | None]:
        """The travel of the ball to first contact with the object along a unit ray (inf: a miss),
        and Bullet's normal."""
        w = self._centre - origin
        along = float(w @ direction)
        across2 = float(w @ w) - along * along
        if across2 > self._reach**2 or along + self._reach < 0:
            return math.inf, None
        lam = max(0.0, along - math.sqrt(self._reach**2 - across2))
        return self._trace(self._object, origin, direction, lam, along + self._reach)

    def _trace(
        self, body: int, origin: FloatArray, direction: FloatArray, lam: float, end: float
    ) -> tuple[float, FloatArray | None]:
        """Sphere-trace the ball from travel ``lam`` to ``end`` towards ``body``: its first contact."""
        bullet, client = self._bullet, self._client
        step = 2.0 * self.probe_radius
        for _ in range(MAX_STEPS):
            position = origin + lam * direction
            bullet.resetBasePositionAndOrientation(
                self._ball, position.tolist(), [0.0, 0.0, 0.0, 1.0], physicsClientId=client
            )
            points = bullet.getClosestPoints(self._ball, body, step, physicsClientId=client)
            if not points:
                lam += step  # nothing within ``step``: the ball moves that far untouched
            else:
                nearest = min(points, key=lambda p: p[8])
                gap = float(nearest[8])
                if gap <= self.tolerance:
                    # The normal on the body (B), pointing to the ball (A).
                    normal = np.asarray(nearest[7], dtype=np.float64)
                    return lam + max(gap, 0.0), normal / np.linalg.norm(normal)
                lam += gap
            if lam > end:
                return math.inf, None
        return math.inf, None

    def _table_contact(
        self, origin: FloatArray, direction: FloatArray, before: float
    ) -> tuple[float, FloatArray | None]:
        """The ball's first contact with the table within ``before`` of travel (inf: none)."""
        if self._table is None or self.support_plane is None:
            return math.inf, None
        # Where the ball would come down to the plane bounds the trace; Bullet finds the contact.
        reach = float(self.support_plane.ray_distance(origin[None], direction[None], self.probe_radius)[0])
        if not math.isfinite(reach) or reach >= before:
            return math.inf, None
        return self._trace(self._table, origin, direction, max(0.0, reach - 2.0 * self.probe_radius), before)

    def touch(self, origin: Any, direction: Any) -> FloatArray | None:
        """Execute one ray; the noisy centre of the ball at first contact (3,), or ``None`` for a miss."""
        o = as_float_array(origin, "origin").reshape(3)
        d = as_float_array(direction, "direction").reshape(3)
        d = d / np.linalg.norm(d)
        lam, normal = self.first_contact(o, d)
        table, table_normal = self._table_contact(o, d, lam)
        self.last_table = math.isfinite(table)
        if self.last_table:
            lam, normal = table, table_normal
        self.bullet_normal = normal
        self.last_normal = None
        if not math.isfinite(lam) or normal is None:
            self.misses += 1
            return None
        contact = o + lam * d + self.rng.normal(scale=self.noise, size=3)
        if self.normal_noise is not None:
            self.last_normal = noisy_normal(normal, d, self.normal_noise, self.normal_rng)
        return contact
