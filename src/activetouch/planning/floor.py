"""The floor: the Cramér-Rao bound of the touches actually taken.

For touches along executed rays with a sensor that returns the first hit plus
isotropic Gaussian noise of standard deviation ``σ``, the Fisher information about
the pose perturbation ``δ = (φ, δu)`` (centroid coordinates, see
:mod:`activetouch.estimation.likelihood`) at the true pose is

    J = prior information + Σ_i g_i g_iᵀ / σ²,   g_i = [(p_i - u) × n_i ; n_i] / cos_i,

with the hit ``p_i``, the unit normal ``n_i`` there and ``cos_i = n_i · d_i``. For a
ball fingertip of radius ``r``, ``p_i`` is the ball's centre at first contact and
``n_i`` the normal of the mesh offset by ``r`` there (the same rows as the likelihood's). The
ray model is not smooth at silhouettes, where ``cos`` tends to 0 and the formula
would promise unbounded information; ``|cos|`` is capped below at 0.3, so the bound
is an approximation there. (The estimator does not cap: below the same threshold
its likelihood scores a contact point-to-plane, a row without ``1/cos``.) ``J⁻¹`` bounds the
covariance of any unbiased estimator: an error far above it means the estimator
lost information, an error at it means the touches allowed no better.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..estimation.information import information_rows
from ..estimation.modes import up_to_symmetry
from ..estimation.prior import Prior
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..geometry.so3 import skew
from ..objects.model import ObjectModel
from ..objects.symmetry import SymmetryGroup

__all__ = ["cramer_rao", "floor_rms"]

FloatArray = NDArray[np.float64]


def cramer_rao(
    model: ObjectModel,
    pose: Pose,
    origins: FloatArray,
    directions: FloatArray,
    noise: float,
    prior: Prior | None = None,
    *,
    min_cos: float = 0.3,
    probe_radius: float = 0.0,
    normal_noise: float | None = None,
    group: SymmetryGroup | None = None,
) -> FloatArray:
    """Cramér-Rao bound (6, 6) at ``pose`` for touches along the given rays.

    Parameters
    ----------
    model : ObjectModel
    pose : Pose
        The true pose (world frame).
    origins, directions : ndarray, shape (n, 3)
        The executed rays that touched the object (unit directions).
    noise : float
        Contact noise standard deviation σ, metres.
    prior : Prior, optional
        Adds the prior's information (evaluated at ``pose``).
    min_cos : float
        Lower cap on ``|cos|``.
    probe_radius : float
        The fingertip's radius, metres: above 0 the rows are a swept ball's (its
        centre at first contact and the offset surface's normal there).
    normal_noise : float, optional
        Each touch also measured its normal with this s.d. (radians): it adds
        ``κ (I - n nᵀ)`` to the rotation block, ``n`` the touched face's normal (the
        estimator's model of a normal), ``κ = 1 / s.d.²``.
    group : SymmetryGroup, optional
        The part's symmetry: with an axis of revolution, whose spin no touch measures,
        the bound is on the other five directions (zero along the spin; the Schur
        complement, :func:`~activetouch.estimation.modes.up_to_symmetry`).

    Returns
    -------
    ndarray, shape (6, 6)
        ``J⁻¹`` in centroid coordinates ``(φ, δu)``.

    Raises
    ------
    InputError
        A ray does not hit the object at ``pose``, or the information is singular
        (too few touches and no prior).
    """
    if not noise > 0:
        raise InputError(f"noise must be positive metres; received {noise!r}")
    info = np.zeros((6, 6))
    if len(origins):
        hits = model.intersect(origins, directions, pose, radius=probe_radius)
        if not np.all(hits.hit):
            raise InputError(f"{int(np.count_nonzero(~hits.hit))} ray(s) do not hit the object at this pose")
        normals = model.hit_normals(hits, pose)
        cos = np.einsum("ij,ij->i", normals, directions)
        cos = np.where(cos < 0, -1.0, 1.0) * np.maximum(np.abs(cos), min_cos)
        u = pose.translation + pose.rotation @ model.centroid
        g = information_rows(hits.locations, normals, u) / cos[:, None]
        info += g.T @ g / noise**2
        if normal_noise is not None:
            face = model.face_normals[hits.triangles] @ pose.rotation.T
            info[:3, :3] += (len(face) * np.eye(3) - face.T @ face) / normal_noise**2
    if prior is not None:
        _, jac = prior.residual(pose.rotation[None], pose.translation[None], model.centroid)
        info += jac[0].T @ jac[0]
    if group is not None and group.continuous:
        return np.asarray(
            up_to_symmetry(info[None], pose.rotation[None], group, False)[0][0], dtype=np.float64
        )
    try:
        cov = np.linalg.inv(symmetrize(info))
    except np.linalg.LinAlgError:
        raise InputError(
            "the touches (and prior) do not determine the pose: the information is singular"
        ) from None
    return np.asarray(symmetrize(cov), dtype=np.float64)


def floor_rms(cov: FloatArray, pose: Pose, centroid: FloatArray) -> tuple[float, float]:
    """Root-mean-square floors of the rotation (degrees) and of the frame-origin position (m).

    The rotation floor is ``sqrt(tr Σ[φ, φ])``. The position error is measured at the
    frame origin, ``t = u - R c``, which moves by ``δu + [R c]_x φ``; its floor is the
    root trace of that linear map applied to ``Σ``.
    """
    rotation = math.degrees(math.sqrt(max(float(np.trace(cov[:3, :3])), 0.0)))
    lin = np.concatenate([skew(pose.rotation @ centroid), np.eye(3)], axis=1)
    position = math.sqrt(max(float(np.trace(lin @ cov @ lin.T)), 0.0))
    return rotation, position
