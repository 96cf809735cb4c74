"""Do contacts and mesh share units and a frame? The checks a session runs on contacts at its boundary.

Millimetres against a mesh in metres, or a pose in another frame, put contacts far
from the surface; these checks say which it looks like, in one line, before any
estimate is made from them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._validation import check_magnitude
from .errors import InputError
from .estimation.prior import Prior
from .geometry.pose import Pose
from .objects.model import ObjectModel

__all__ = ["check_contact_units", "check_contacts_in_box"]

FloatArray = NDArray[np.float64]


def check_contact_units(model: ObjectModel, pose: Pose, contacts: FloatArray, what: str = "contacts") -> None:
    """Raise :class:`InputError` when contacts are far from the mesh at ``pose``.

    Far means a median distance to the surface above the object's size (and above
    5 cm): the usual cause is millimetres against a mesh in metres, or a pose in
    another frame. The other way round, four or more contacts spanning less than a
    fiftieth of the mesh suggest a mesh in millimetres against contacts in metres.
    Coordinates beyond any workspace are refused in any case. The message says
    which it looks like.
    """
    if len(contacts) == 0:
        return
    check_magnitude(np.asarray(contacts, dtype=np.float64), what)
    distance = float(np.median(model.distance_to_surface(contacts, pose)))
    size = float(np.max(model.extents))
    spread = float(np.max(np.ptp(contacts, axis=0))) if len(contacts) > 1 else 0.0
    if len(contacts) >= 4 and 0 < spread < size / 50:
        raise InputError(
            f"{what} span {spread:.3g} m but the mesh {size:.3g} m, {size / spread:.0f} times more: "
            "a mesh in millimetres against contacts in metres? Load the mesh with scale_to=<longest side in "
            "metres> (--scale-to), or check the units of the contacts"
        )
    if distance <= max(size, 0.05):
        return
    hint = ""
    reach = float(np.linalg.norm(pose.translation))
    if reach > 100.0 * max(float(np.max(np.linalg.norm(contacts, axis=1))), size):
        hint = (
            f" (the initial pose is {reach:.3g} m from the origin, 100 times farther than the contacts: "
            "its translation in millimetres?)"
        )
    elif spread > 100 * size:
        hint = f" (their spread, {spread:.3g}, is {spread / size:.0f} times the mesh's: millimetres?)"
    elif np.max(np.abs(contacts)) > 100 * (size + np.linalg.norm(pose.translation)):
        whose = "its" if len(contacts) == 1 else "their"
        hint = f" ({whose} coordinates are 100 times larger than the scene: millimetres?)"
    lies = f"{what} lies" if len(contacts) == 1 else f"{what} lie"
    median = "" if len(contacts) == 1 else " on median"
    raise InputError(
        f"{lies} {distance:.3g} m from the mesh at the initial pose{median}, "
        "more than the object's size "
        f"({size:.3g} m){hint}; check the units (metres expected) and that contacts and pose share one frame"
    )


def check_contacts_in_box(
    model: ObjectModel, prior: Prior, contacts: FloatArray, what: str = "contacts"
) -> None:
    """Raise :class:`InputError` when contacts cannot lie on the object anywhere the prior lets it be.

    For a prior that holds the centroid in a box (:attr:`Prior.box`: an unknown
    orientation, a table): a contact on the object lies within the
    object's radius (the farthest vertex from the centroid) of the centroid's box;
    a median distance beyond twice that (and beyond 5 cm) means other units or
    another frame.
    """
    if len(contacts) == 0:
        return
    check_magnitude(np.asarray(contacts, dtype=np.float64), what)
    if prior.box is None:
        raise InputError("the contacts' box check needs a prior that holds the centroid in a box")
    centre, half_extent, wall = prior.box
    # A Gaussian position (no half extent) reaches three of its s.d. about the centre.
    reach = half_extent + 3.0 * (wall if not np.all(half_extent > 0) else 0.0)
    outside = np.maximum(np.abs(contacts - centre) - reach, 0.0)
    distance = float(np.median(np.linalg.norm(outside, axis=1)))
    radius = float(np.max(np.linalg.norm(model.vertices - model.centroid, axis=1)))
    if distance > max(2.0 * radius, 0.05):
        lies = f"{what} lies" if len(contacts) == 1 else f"{what} lie"
        median = "" if len(contacts) == 1 else " on median"
        raise InputError(
            f"{lies} {distance:.3g} m beyond the prior's box{median}, where the object reaches only "
            f"{radius:.3g} m from its centroid; check the units (metres expected) and that contacts and "
            "box share one frame"
        )
