"""Evidence: contacts with their executed rays, and missed rays, validated at the boundary."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import (
    MAX_COORDINATE,
    as_float_array,
    check_finite,
    check_magnitude,
)
from ..errors import InputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "DEFAULT_NORMAL_NOISE",
    "Touches",
    "check_contact_on_ray",
    "check_ray",
    "make_touches",
    "valid_rays",
]

#: The s.d. (radians) assumed for a measured normal given without one: 10 degrees.
DEFAULT_NORMAL_NOISE = math.radians(10.0)


@dataclass(frozen=True)
class Touches:
    """Validated evidence: contacts with their rays, and missed rays (world frame, metres).

    Attributes
    ----------
    contacts : ndarray, shape (n, 3)
    origins, directions : ndarray, shape (n, 3)
        The executed ray of each contact (unit directions); NaN rows where unknown.
    noise : ndarray, shape (n,)
        Contact noise standard deviations, metres.
    miss_origins, miss_directions : ndarray, shape (m, 3)
        Rays that touched nothing.
    normals : ndarray, shape (n, 3), optional
        Measured outward unit normals at the contacts (pointing out of the object,
        towards the probe); NaN rows for contacts without one; ``None``: no contact has one.
    normal_noise : ndarray, shape (n,), optional
        Their standard deviations, radians (NaN where no normal).
    """

    contacts: FloatArray
    origins: FloatArray
    directions: FloatArray
    noise: FloatArray
    miss_origins: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    miss_directions: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    normals: FloatArray | None = None
    normal_noise: FloatArray | None = None

    @property
    def has_ray(self) -> BoolArray:
        """Which contacts came with their ray, shape (n,)."""
        return np.all(np.isfinite(self.directions), axis=1)

    @property
    def has_normal(self) -> BoolArray:
        """Which contacts came with a measured normal, shape (n,)."""
        if self.normals is None:
            return np.zeros(len(self), dtype=bool)
        return np.all(np.isfinite(self.normals), axis=1)

    def subset(self, index: NDArray[np.int64]) -> Touches:
        """The contacts ``index`` (with their rays, noise and normals), and every missed ray."""
        normals, normal_sd = self.normals, self.normal_noise
        return Touches(
            self.contacts[index],
            self.origins[index],
            self.directions[index],
            self.noise[index],
            self.miss_origins,
            self.miss_directions,
            None if normals is None else normals[index],
            None if normal_sd is None else normal_sd[index],
        )

    def normal_terms(self) -> tuple[FloatArray, FloatArray]:
        """The normals (n, 3), zero rows where none, and their concentrations ``κ = 1 / s.d.²`` (n,).

        ``κ`` is 0 for a contact without a normal.

        The von Mises-Fisher density ``∝ exp(κ n·m)`` of a measured normal ``m``
        about the predicted ``n`` has, for small angles, the s.d. ``1 / sqrt(κ)``
        radians per tangent axis.
        """
        n = len(self)
        if self.normals is None or self.normal_noise is None:
            return np.zeros((n, 3)), np.zeros(n)
        known = self.has_normal
        normals = np.where(known[:, None], self.normals, 0.0)
        kappa = np.where(known, 1.0 / np.where(known, self.normal_noise, 1.0) ** 2, 0.0)
        return np.ascontiguousarray(normals), kappa

    def __len__(self) -> int:
        return int(self.contacts.shape[0])


def check_ray(origin: Any, direction: Any, name: str = "ray") -> tuple[FloatArray, FloatArray]:
    """Validate one ray: finite origin (3,), finite unit direction (3,)."""
    o = as_float_array(origin, f"{name} origin")
    d = as_float_array(direction, f"{name} direction")
    if o.shape != (3,) or d.shape != (3,):
        raise InputError(
            f"{name} origin and direction must have shape (3,); received {o.shape} and {d.shape}"
        )
    check_finite(o, f"{name} origin")
    check_finite(d, f"{name} direction")
    check_magnitude(o, f"{name} origin")
    norm = float(np.linalg.norm(d))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(f"{name} direction must be a unit vector; received norm {norm:.6g} (normalise it)")
    return o, d / norm


def check_contact_on_ray(
    contact: FloatArray, origin: FloatArray, direction: FloatArray, noise: float
) -> None:
    """Refuse a contact that does not lie on its ray (within six noise s.d. and 1 mm)."""
    rel = contact - origin
    along = float(rel @ direction)
    off = float(np.linalg.norm(rel - along * direction))
    slack = max(6.0 * noise, 1e-3)
    if off > slack:
        raise InputError(
            f"the contact {np.round(contact, 6).tolist()} lies {off:.4g} m from its ray, "
            f"more than {slack:.3g} m (six noise s.d.): is the ray the one executed, "
            "in the same frame and units?"
        )
    if along < -slack:
        raise InputError(
            f"the contact lies {-along:.4g} m behind its ray's origin; rays point towards contacts"
        )


def valid_rays(points: FloatArray, origins: FloatArray, directions: FloatArray, noise: FloatArray) -> bool:
    """Whether every row passes :func:`check_ray` and :func:`check_contact_on_ray` (or has no ray)."""
    finite_o, finite_d = np.isfinite(origins), np.isfinite(directions)
    known = finite_o.all(axis=1) & finite_d.all(axis=1)
    if np.any((finite_o.any(axis=1) | finite_d.any(axis=1)) & ~known):
        return False
    if not np.any(known):
        return True
    o, d, p = origins[known], directions[known], points[known]
    if float(np.max(np.abs(o))) > MAX_COORDINATE:
        return False
    norm = np.linalg.norm(d, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-6):
        return False
    d = d / norm[:, None]
    rel = p - o
    along = np.einsum("ij,ij->i", rel, d)
    off = np.linalg.norm(rel - along[:, None] * d, axis=1)
    slack = np.maximum(6.0 * noise[known], 1e-3)
    return bool(np.all(off <= slack) and np.all(along >= -slack))


def make_touches(
    contacts: Any,
    origins: Any = None,
    directions: Any = None,
    *,
    noise: Any = 0.005,
    miss_origins: Any = None,
    miss_directions: Any = None,
    normals: Any = None,
    normal_noise: Any = None,
) -> Touches:
    """Validate contacts, their rays and missed rays into :class:`Touches`.

    Parameters
    ----------
    contacts : array-like, shape (n, 3)
        Contact points, world frame, metres.
    origins, directions : array-like, shape (n, 3), optional
        The executed ray of each contact; rows of NaN (or ``None`` for all) where
        unknown: those contacts are scored point-to-plane.
    noise : float or array-like, shape (n,)
        Contact noise standard deviation(s), metres.
    miss_origins, miss_directions : array-like, shape (m, 3), optional
        Rays that touched nothing.
    normals : array-like, shape (n, 3), optional
        Measured outward unit normals (out of the object, towards the probe); NaN
        rows (or ``None`` for all) where none was measured.
    normal_noise : float or array-like, shape (n,), optional
        Their standard deviations, radians (needed with ``normals``).

    Raises
    ------
    InputError
        Non-finite values, non-unit directions, a contact that is not on its ray,
        non-positive noise, or a normal that is not unit or points along its ray.
    """
    pts = as_float_array(contacts, "contacts")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"contacts must have shape (n, 3); received shape {pts.shape}")
    check_finite(pts, "contacts")
    check_magnitude(pts, "contacts")
    n = len(pts)
    sd = np.broadcast_to(as_float_array(noise, "noise"), (n,)).astype(np.float64)
    if not np.all(np.isfinite(sd)) or np.any(sd <= 0):
        raise InputError(f"noise must be positive finite standard deviations in metres; received {noise!r}")
    o = np.full((n, 3), np.nan) if origins is None else as_float_array(origins, "origins").reshape(-1, 3)
    d = (
        np.full((n, 3), np.nan)
        if directions is None
        else as_float_array(directions, "directions").reshape(-1, 3)
    )
    if o.shape != (n, 3) or d.shape != (n, 3):
        raise InputError(
            f"origins and directions need one row per contact ({n}); received {o.shape}, {d.shape}"
        )
    out_d = d.copy()
    if valid_rays(pts, o, d, sd):
        # Every ray is whole, finite, unit and carries its contact: one pass over the arrays
        # instead of one per contact (a dense batch of thousands); otherwise the rows are
        # checked one by one, and the first bad one is named.
        # Each direction divided by its own norm as check_ray divides it, to the bit.
        for row in np.flatnonzero(np.isfinite(d).all(axis=1)).tolist():
            out_d[row] = d[row] / float(np.linalg.norm(d[row]))
        n_checked = n
    else:
        n_checked = 0
    for i in range(n_checked, n):
        known = np.isfinite(o[i]).all() and np.isfinite(d[i]).all()
        if not known:
            if np.isfinite(o[i]).any() or np.isfinite(d[i]).any():
                raise InputError(f"contact {i}: its ray is partly NaN; give all six numbers or none")
            continue
        oi, di = check_ray(o[i], d[i], f"contact {i}'s ray")
        check_contact_on_ray(pts[i], oi, di, float(sd[i]))
        out_d[i] = di
    mo = (
        np.zeros((0, 3))
        if miss_origins is None
        else as_float_array(miss_origins, "miss origins").reshape(-1, 3)
    )
    md = (
        np.zeros((0, 3))
        if miss_directions is None
        else as_float_array(miss_directions, "miss directions").reshape(-1, 3)
    )
    if mo.shape != md.shape:
        raise InputError(f"miss origins and directions must match; received {mo.shape} and {md.shape}")
    for i in range(len(mo)):
        mo[i], md[i] = check_ray(mo[i], md[i], f"missed ray {i}")
    if normals is None:
        return Touches(pts, o, out_d, sd, mo, md)
    nrm, nsd = _check_normals(normals, normal_noise, out_d, n)
    return Touches(pts, o, out_d, sd, mo, md, nrm, nsd)


def _check_normals(
    normals: Any, normal_noise: Any, directions: FloatArray, n: int
) -> tuple[FloatArray, FloatArray]:
    """Validated normals (n, 3) and their s.d. (n,): unit, outward (against their ray), NaN where none."""
    nrm = as_float_array(normals, "normals").reshape(-1, 3)
    if nrm.shape != (n, 3):
        raise InputError(f"normals need one row per contact ({n}); received {nrm.shape}")
    known: BoolArray = np.asarray(np.isfinite(nrm).all(axis=1))
    if np.any(np.isfinite(nrm[~known])):
        raise InputError("a normal is partly NaN; give all three numbers or none")
    if normal_noise is None:
        raise InputError("normals need normal_noise: their standard deviation in radians")
    nsd = np.broadcast_to(as_float_array(normal_noise, "normal_noise"), (n,)).astype(np.float64)
    if np.any(~np.isfinite(nsd[known])) or np.any(nsd[known] <= 0) or np.any(nsd[known] > math.pi):
        raise InputError(
            "normal_noise must be positive standard deviations in radians (at most pi); "
            f"received {normal_noise!r}"
        )
    length = np.linalg.norm(np.where(known[:, None], nrm, 1.0), axis=1)
    bad = np.flatnonzero(known & (np.abs(length - 1.0) > 1e-3))
    if len(bad):
        raise InputError(
            f"contact {int(bad[0])}'s normal must be a unit vector; received norm {length[bad[0]]:.6g} "
            "(normalise it)"
        )
    nrm = np.where(known[:, None], nrm / length[:, None], np.nan)
    along = np.einsum("ij,ij->i", np.where(known[:, None], nrm, 0.0), np.nan_to_num(directions))
    wrong = np.flatnonzero(known & (along > 0.0))
    if len(wrong):
        raise InputError(
            f"contact {int(wrong[0])}'s normal points along its ray: a normal points out of the object, "
            "towards the probe (flip its sign)"
        )
    return nrm, np.where(known, nsd, np.nan)
