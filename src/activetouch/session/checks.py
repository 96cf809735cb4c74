"""A session's input checked at the boundary: contacts, their rays and normals, misses, the table.

Every value a user hands a session is checked here once, and a refusal names the
value and what is wrong with it (:class:`~activetouch.errors.InputError`); what
passes goes into the evidence log as it is.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _notices as notices
from .._validation import (
    MAX_COORDINATE,
    MAX_NOISE,
    as_float_array,
    as_noise,
    as_positive,
    check_finite,
    check_magnitude,
)
from ..errors import InputError, TableContactWarning
from ..estimation.bank_options import HypothesesOptions
from ..estimation.estimators import estimator_info
from ..estimation.evidence import DEFAULT_NORMAL_NOISE, check_contact_on_ray, check_ray, valid_rays
from ..estimation.prior import PosePrior, Prior
from ..frames import check_contact_units, check_contacts_in_box
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from ..spec import SessionSpec

__all__ = [
    "Contact",
    "check_units",
    "checked_batch",
    "checked_contact",
    "checked_misses",
    "checked_normal",
    "checked_retraction",
    "on_table",
    "session_prior",
    "with_tolerance",
]

FloatArray = NDArray[np.float64]
#: A checked contact as the log takes it: point, s.d. (or None), origin, direction, normal, its s.d.
Contact = tuple[Any, ...]


def checked_contact(
    point: Any, noise: Any, origin: Any, direction: Any, *, default_noise: float
) -> tuple[FloatArray, float | None, FloatArray | None, FloatArray | None]:
    """One contact validated at the boundary: the point, its s.d. and its ray (or ``None``)."""
    p = as_float_array(point, "contact")
    if p.shape != (3,):
        raise InputError(f"a contact must have shape (3,); received shape {p.shape}")
    check_finite(p, "contact")
    check_magnitude(p, "the contact")
    sigma = None if noise is None else as_noise(noise, "noise")
    if origin is None and direction is None:
        return p, sigma, None, None
    if origin is None or direction is None:
        raise InputError("give both origin and direction of the contact's ray, or neither")
    o, d = check_ray(origin, direction, "the contact's ray")
    check_contact_on_ray(p, o, d, sigma if sigma is not None else default_noise)
    return p, sigma, o, d


def checked_normal(
    normal: Any, normal_noise: Any, direction: FloatArray | None, estimator: str
) -> tuple[FloatArray | None, float | None]:
    """A measured normal checked at the boundary (unit, outward) and its s.d.; ``(None, None)``: none."""
    if normal is None:
        if normal_noise is not None:
            raise InputError("normal_noise was given without a normal")
        return None, None
    sd = DEFAULT_NORMAL_NOISE if normal_noise is None else as_positive(normal_noise, "normal_noise")
    if sd > math.pi:
        raise InputError(f"normal_noise must be at most pi radians; received {normal_noise!r} (degrees?)")
    n = as_float_array(normal, "normal")
    if n.shape != (3,):
        raise InputError(f"a normal must have shape (3,); received shape {n.shape}")
    check_finite(n, "normal")
    length = float(np.linalg.norm(n))
    if abs(length - 1.0) > 1e-3:
        raise InputError(f"the normal must be a unit vector; received norm {length:.6g} (normalise it)")
    n = n / length
    if direction is not None and float(n @ direction) > 0.0:
        raise InputError(
            "the normal points along the contact's ray: a normal points out of the object, towards the "
            "probe (flip its sign)"
        )
    if not estimator_info(estimator).modes:
        raise InputError(f"normals need the hypotheses estimator; this session's is {estimator!r}")
    return n, sd


def checked_batch(
    points: Any,
    noise: Any,
    origins: Any,
    directions: Any,
    normals: Any,
    normal_noise: Any,
    *,
    default_noise: float,
    estimator: str,
) -> list[Contact]:
    """Many contacts checked as :func:`checked_contact` and :func:`checked_normal` would one by one
    (``TouchSession.add_contacts`` documents the arguments); the first bad one is named."""
    try:
        given = list(points)
    except TypeError:
        raise InputError(
            f"contacts must be a sequence of (3,) points; received {type(points).__name__}"
        ) from None
    n = len(given)
    if noise is None:
        sd: list[Any] = [None] * n
    elif isinstance(noise, (list, tuple)) and any(v is None for v in noise):
        if len(noise) != n:
            raise InputError(f"noise must give one value per contact ({n}); received {len(noise)}")
        sd = list(noise)  # None where a contact came without its own
    else:
        sd = np.broadcast_to(as_float_array(noise, "noise"), (n,)).tolist()
    if (origins is None) != (directions is None):
        raise InputError("give both origins and directions of the contacts' rays, or neither")
    rays = np.full((n, 6), np.nan)
    if origins is not None:
        o, d = as_float_array(origins, "origins"), as_float_array(directions, "directions")
        if o.shape != (n, 3) or d.shape != (n, 3):
            raise InputError(
                f"origins and directions must have shape ({n}, 3); received {o.shape} and {d.shape}"
            )
        rays = np.hstack([o, d])
    measured = np.full((n, 3), np.nan)
    if normals is not None:
        measured = as_float_array(normals, "normals")
        if measured.shape != (n, 3):
            raise InputError(f"normals must have shape ({n}, 3); received {measured.shape}")
    normal_sd = (
        [None] * n
        if normal_noise is None
        else np.broadcast_to(as_float_array(normal_noise, "normal_noise"), (n,)).tolist()
    )
    rows: list[tuple[Any, ...]] = []
    bulk = _bulk_checked(given, sd, rays, measured, normal_sd, default_noise)
    if bulk is not None:
        rows, n_checked = bulk, n
    else:
        n_checked = 0
    for k in range(n_checked, n):
        known = not np.all(np.isnan(rays[k]))
        ray = (rays[k, :3], rays[k, 3:]) if known else (None, None)
        try:
            checked = checked_contact(given[k], sd[k], *ray, default_noise=default_noise)
            has_normal = not np.all(np.isnan(measured[k]))
            given_sd = normal_sd[k]
            if given_sd is not None and (not has_normal or math.isnan(given_sd)):
                given_sd = None  # no normal on this row, or its s.d. left to the default
            normal = checked_normal(measured[k] if has_normal else None, given_sd, checked[3], estimator)
            rows.append((*checked, *normal))
        except InputError as exc:
            raise InputError(f"contact {k + 1} of {n}: {exc}") from None
    return rows


def _bulk_checked(
    given: list[Any],
    sd: list[Any],
    rays: FloatArray,
    measured: FloatArray,
    normal_sd: list[Any],
    default_noise: float,
) -> list[Contact] | None:
    """A batch's rows checked all at once, as the one-by-one checks would pass them; ``None``
    if any might fail (the rows are then checked one by one, and the first bad one named)."""
    if not bool(np.isnan(measured).all()) or any(v is not None for v in normal_sd):
        return None  # normals: checked row by row
    try:
        points = as_float_array(given, "contacts")  # a string, a null or a boolean: row by row
        sigma = np.array([default_noise if v is None else float(v) for v in sd])
    except (TypeError, ValueError):
        return None
    if points.shape != (len(given), 3) or not np.all(np.isfinite(points)) or np.any(sigma <= 0):
        return None
    if np.any(sigma > MAX_NOISE):
        return None
    if points.size and float(np.max(np.abs(points))) > MAX_COORDINATE:
        return None
    if not np.all(np.isfinite(sigma)) or not valid_rays(points, rays[:, :3], rays[:, 3:], sigma):
        return None
    rows: list[tuple[Any, ...]] = []
    for k in range(len(points)):
        noise = None if sd[k] is None else float(sd[k])
        if np.isnan(rays[k]).all():
            rows.append((points[k], noise, None, None, None, None))
        else:
            d = rays[k, 3:] / np.linalg.norm(rays[k, 3:])
            rows.append((points[k], noise, rays[k, :3].copy(), d, None, None))
    return rows


def checked_misses(origins: Any, directions: Any) -> list[tuple[FloatArray, FloatArray]]:
    """Missed rays (n, 3) checked one by one; the first bad one is named."""
    o, d = as_float_array(origins, "miss origins"), as_float_array(directions, "miss directions")
    if o.ndim != 2 or o.shape[1:] != (3,) or o.shape != d.shape:
        raise InputError(
            f"miss origins and directions must have one shape (n, 3); received {o.shape} and {d.shape}"
        )
    rays = []
    for k in range(len(o)):
        try:
            rays.append(check_ray(o[k], d[k], "the missed ray"))
        except InputError as exc:
            raise InputError(f"miss {k + 1} of {len(o)}: {exc}") from None
    return rays


def on_table(
    rows: list[Contact], prior: Prior, default_noise: float, probe_radius: float, *, single: bool
) -> NDArray[np.bool_]:
    """Which checked contacts lie on the support plane (a resting prior's), not on the object.

    They are logged as misses along their rays, with a warning; one given without its
    ray is refused (``single``: the message of a lone contact, not of a batch's).
    """
    plane = prior.support_plane
    if plane is None:
        return np.zeros(len(rows), dtype=bool)
    points = np.array([row[0] for row in rows]).reshape(-1, 3)
    noise = np.array([default_noise if row[1] is None else row[1] for row in rows], dtype=np.float64)
    table = plane.touches(points, probe_radius, noise)
    if np.any(table):
        if any(rows[k][2] is None for k in np.flatnonzero(table)):
            first = int(np.flatnonzero(table)[0]) + 1
            where = "the contact is" if single else f"contact {first} of {len(rows)} is"
            raise InputError(
                f"{where} on the table the object rests on, not on the object; give its ray "
                f"to record it as a miss{' of the object' if single else ''}, or leave it out"
            )
        _warn_table(int(np.count_nonzero(table)))
    return table


def _warn_table(count: int) -> None:
    """Say that ``count`` contacts were the table's, recorded as misses."""
    many = count > 1
    notices.warn(
        f"{count} contact{'s' if many else ''} on the table, not the object: recorded as "
        f"{'misses' if many else 'a miss'} of the object along {'their rays' if many else 'its ray'}",
        TableContactWarning,
        stacklevel=5,
    )


def check_units(model: ObjectModel, prior: Prior, initial_pose: Pose, points: FloatArray, what: str) -> None:
    """Refuse contacts far from the mesh: from the prior's box, or from the mesh at the initial pose."""
    if not prior.orientation_known:
        check_contacts_in_box(model, prior, points, what=what)
    else:
        check_contact_units(model, initial_pose, points, what=what)


def with_tolerance(options: HypothesesOptions, tolerance: Any) -> HypothesesOptions:
    """The options with the confidence's tolerance ``(radians, metres)`` if one is given."""
    if tolerance is None:
        return options
    try:
        rotation, translation = tolerance
    except (TypeError, ValueError):
        raise InputError("tolerance must be (radians, metres)") from None
    return HypothesesOptions.build(
        options,
        tolerance_rotation=as_positive(rotation, "tolerance rotation (radians)"),
        tolerance_translation=as_positive(translation, "tolerance translation (metres)"),
    )


def session_prior(spec: SessionSpec, model: ObjectModel) -> tuple[Pose, Prior]:
    """The initial pose and the prior a session starts from.

    The default prior is the paper's uniform ±30° / ±50 mm about the initial pose; a
    prior with an orientation must be stated about that pose; an unknown orientation's
    pose is only a placeholder; a resting prior is bound to the model's stable poses.
    """
    initial_pose, prior = spec.initial_pose, spec.prior
    if prior is not None and not prior.orientation_known:
        initial_pose = prior.pose  # a placeholder: make_estimator refuses one that needs a real pose
    assert initial_pose is not None  # the spec refuses a missing pose with a known orientation
    if prior is None:
        prior = PosePrior.uniform(initial_pose, np.radians(30.0), 0.05)
    elif prior.orientation_known and not (
        np.allclose(prior.pose.quaternion, initial_pose.quaternion)
        and np.allclose(prior.pose.translation, initial_pose.translation)
    ):
        raise InputError("the prior's pose must be the session's initial_pose")
    prior = prior.bound(model)  # a resting prior's stable poses are the model's
    return initial_pose, prior


def checked_retraction(index: Any, kind: Any, contacts: int, misses: int) -> int:
    """The index of a contact (``kind="contact"``) or a miss to take back, checked against how many
    the session holds; :class:`InputError` naming the range otherwise."""
    if kind not in ("contact", "miss"):
        raise InputError(f"kind must be 'contact' or 'miss'; received {kind!r}")
    count = contacts if kind == "contact" else misses
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < count:
        held = f"{count} {'contacts' if kind == 'contact' else 'misses'}"
        raise InputError(
            f"no {kind} {index!r} to retract: the session holds {held}"
            + (f", numbered 0 to {count - 1}" if count else "")
        )
    return int(index)
