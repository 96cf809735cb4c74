"""Information about the pose carried by contacts: the one home of the measurement row.

A contact at ``p`` on a surface with unit normal ``n`` measures the surface's
offset along ``n``; moving the pose by ``delta = (phi, du)`` (centroid coordinates,
:mod:`activetouch.estimation.likelihood`) moves that offset by ``g . delta`` with

    g = [(p - u) x n ; n],

``u`` the world position of the model's area centroid. Along an executed ray that
meets the surface at an angle with cosine ``cos = n . d`` the hit distance moves
by ``g . delta / cos``. The Fisher information of a contact with noise s.d.
``sigma`` is ``g g^T / sigma^2`` (point-to-plane) or ``g g^T / (sigma cos)^2``
(along the ray). The estimator's compiled kernel, the planner, the floor and the
benchmarks all use this row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .evidence import Touches
from .likelihood import Likelihood
from .prior import Prior

__all__ = ["ContactNormals", "contact_information", "information_rows"]


@dataclass(frozen=True)
class ContactNormals:
    """The measured normals of a session's contacts, for the planner's information.

    Attributes
    ----------
    normals : ndarray, shape (n, 3)
        Outward unit normals, world frame; NaN rows for contacts without one.
    noise : ndarray, shape (n,)
        Their standard deviations, radians (NaN where none).
    """

    normals: FloatArray
    noise: FloatArray


FloatArray = NDArray[np.float64]


def information_rows(points: FloatArray, normals: FloatArray, centre: FloatArray) -> FloatArray:
    """Measurement rows ``g = [(p - u) x n ; n]``, shape (n, 6).

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Contacts on the surface, world frame, metres.
    normals : ndarray, shape (n, 3)
        Unit surface normals there, world frame.
    centre : ndarray, shape (3,)
        World position ``u`` of the model's area centroid at the pose, metres.
    """
    r = points - centre
    rows = np.empty((len(r), 6))
    # The cross product spelled out, with np.cross's products and differences (its bits
    # exactly), without its axis handling, a third of a decision's look-ahead.
    rows[:, 0] = r[:, 1] * normals[:, 2] - r[:, 2] * normals[:, 1]
    rows[:, 1] = r[:, 2] * normals[:, 0] - r[:, 0] * normals[:, 2]
    rows[:, 2] = r[:, 0] * normals[:, 1] - r[:, 1] * normals[:, 0]
    rows[:, 3:] = normals
    return rows


def contact_information(
    model: ObjectModel,
    pose: Pose,
    contacts: FloatArray,
    noise: float,
    prior: Prior,
    options: object,
    normals: ContactNormals | None = None,
    probe_radius: float = 0.0,
) -> FloatArray:
    """Information (6, 6) at ``pose``: the prior's plus the point-to-plane information of ``contacts``.

    The same information the ``hypotheses`` estimator's Gauss-Newton system holds
    at that pose for contacts without rays (nearest surface-sample point, its
    tangent plane), whitened by ``noise`` (m); contacts whose cost exceeds the
    options' ``cost_cap`` carry none, as in the estimator.

    Parameters
    ----------
    model : ObjectModel
    pose : Pose
    contacts : ndarray, shape (n, 3)
        World frame, metres.
    noise : float
        Contact noise standard deviation, metres.
    prior : Prior
    options : HypothesesOptions
        ``cost_cap`` (and the other likelihood options) are read.
    normals : ContactNormals, optional
        The contacts' measured normals: their information, ``κ (I - n nᵀ)`` in the
        rotation block with the nearest sample's normal, is added as the estimator adds it.
    probe_radius : float
        The fingertip's radius, metres: the contacts are a ball's centres.
    """
    n = len(contacts)
    nan = np.full((n, 3), np.nan)
    touches = Touches(
        contacts,
        nan,
        nan,
        np.full(n, noise),
        normals=None if normals is None else normals.normals,
        normal_noise=None if normals is None else normals.noise,
    )
    like = Likelihood(model, prior, touches, options, probe_radius)
    rot = pose.rotation[None]
    u = (pose.translation + pose.rotation @ model.centroid)[None]
    info = like.system(rot, u, use_rays=False).a[0]
    return np.asarray(symmetrize(info), dtype=np.float64)
