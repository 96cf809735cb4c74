"""A belief that knows when it is wrong: modes of the bank, and the confidence of an estimate.

After refinement the kept hypotheses are grouped into **modes**: a hypothesis within
a few standard deviations of a better one (Mahalanobis distance under that one's
Laplace covariance) belongs to it. Each mode ``k`` has its best pose ``x_k``, its
Laplace covariance ``Σ_k = A_k⁻¹`` (the Gauss-Newton information of the objective
at ``x_k``, centroid coordinates) and the Laplace evidence

    Z_k ≈ exp(-E_k) (2π)³ |Σ_k|^½,

with ``E_k`` its objective (capped ray cost, prior, missed rays); the weights are
``w_k = Z_k / Σ_j Z_j`` and the belief is the mixture ``Σ_k w_k N(x_k, Σ_k)``.

The **confidence** of the reported pose ``x̂`` is the mixture's mass inside a
tolerance around it, ``Σ_k w_k P_k``: ``P_k`` integrates mode ``k``'s Gaussian over
the poses whose rotation is within ``tolerance_rotation`` of ``x̂`` and whose frame
origin is within ``tolerance_translation`` of ``x̂``'s (the success test). The
integral uses a fixed set of scrambled-Sobol normal draws, so it is deterministic.

**Up to a symmetry group** ``G`` (:mod:`activetouch.objects.symmetry`), poses equal
up to ``G`` are one pose. A hypothesis joins a mode when its equivalent nearest the
mode's best is within the threshold; a mode is reported at its equivalent nearest a
reference rotation (the prior's; :func:`find_modes`); and its draws count as within
the tolerance when their nearest equivalent is. With an axis of revolution ``a`` the
information is singular along the spin ``v = (R a, 0)``: the covariance is that of
the other five directions (the Schur complement of the information, zero along
``v``), its evidence integrates the spin over its orbit, at most ``2π``
(:func:`up_to_symmetry`), and the rotation error is the angle between the axes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..geometry import so3
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..geometry.quaternion import quaternion_from_matrix
from ..geometry.so3 import exp_matrix
from ..objects.symmetry import SymmetryGroup

__all__ = [
    "Mode",
    "confidence",
    "find_modes",
    "free_directions",
    "gaussian_draws",
    "mass_within",
    "sobol_normal_draws",
    "up_to_symmetry",
]

FloatArray = NDArray[np.float64]

#: Quasi-random standard-normal draws per mode for the confidence integral (a power of
#: two, as Sobol points want): about 1e-3 absolute error on a smooth mass.
CONFIDENCE_DRAWS = 1024
#: The default draws of :func:`gaussian_draws`, next to this module.
_DRAWS_FILE = "confidence_draws.npy"


@dataclass(frozen=True)
class Mode:
    """One mode of the belief: a Gaussian on the pose in centroid coordinates.

    Attributes
    ----------
    quaternion : ndarray, shape (4,)
    translation : ndarray, shape (3,)
        The mode's best pose (``s = R o + t``, metres).
    covariance : ndarray, shape (6, 6)
        Laplace covariance of ``δ = (φ, δu)`` at that pose.
    score : float
        The objective there, nats.
    log_evidence : float
        ``-score + 3 log 2π + ½ log|covariance|``.
    weight : float
        ``exp(log_evidence)`` normalised over the modes.
    """

    quaternion: FloatArray
    translation: FloatArray
    covariance: FloatArray
    score: float
    log_evidence: float
    weight: float

    @functools.cached_property
    def pose(self) -> Pose:
        """The mode's best pose (built once: a pose validates its quaternion)."""
        return Pose(self.quaternion, self.translation)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (:meth:`from_dict` gives the same numbers back)."""
        return {
            "weight": self.weight,
            "pose": {"translation": self.translation.tolist(), "quaternion": self.quaternion.tolist()},
            "covariance": self.covariance.tolist(),
            "score": self.score,
            "log_evidence": self.log_evidence,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Mode:
        """Inverse of :meth:`to_dict` (keys it does not know are ignored)."""
        pose = data["pose"]
        return cls(
            np.asarray(pose["quaternion"], dtype=np.float64),
            np.asarray(pose["translation"], dtype=np.float64),
            np.asarray(data["covariance"], dtype=np.float64),
            float(data["score"]),
            float(data["log_evidence"]),
            float(data["weight"]),
        )


def laplace_covariances(information: FloatArray) -> FloatArray:
    """``A⁻¹`` of Gauss-Newton informations ``(H, d, d)``, symmetrized; pseudo-inverse where singular."""
    sym = symmetrize(information)
    try:
        return symmetrize(np.linalg.inv(sym))
    except np.linalg.LinAlgError:
        return symmetrize(np.linalg.pinv(sym, hermitian=True))


def find_modes(
    rot: FloatArray,
    u: FloatArray,
    cost: FloatArray,
    information: FloatArray,
    centroid: FloatArray,
    *,
    threshold: float,
    max_modes: int,
    group: SymmetryGroup | None = None,
    reference: FloatArray | None = None,
    count_equivalents: bool = False,
) -> tuple[list[Mode], list[int]]:
    """Group hypotheses into modes, best objective first.

    Parameters
    ----------
    rot : ndarray, shape (H, 3, 3)
    u : ndarray, shape (H, 3)
        Hypotheses: rotations and world positions of the centroid (metres).
    cost : ndarray, shape (H,)
        Their objective, nats.
    information : ndarray, shape (H, 6, 6)
        Their Gauss-Newton information ``A``.
    centroid : ndarray, shape (3,)
        The model's area centroid, object frame.
    threshold : float
        Squared Mahalanobis distance under a better mode's information below which
        a hypothesis belongs to that mode.
    max_modes : int
        Modes kept at most (the best objectives).
    group : SymmetryGroup, optional
        Poses equal up to it are one (module docstring); default none.
    reference : ndarray, shape (3, 3), optional
        With a group: each mode is reported at its equivalent nearest this rotation
        (the prior's); default the identity.
    count_equivalents : bool
        With a discrete group: a mode's evidence counts every equivalent (the
        orientation is unknown, so the prior weighs them all alike).

    Returns
    -------
    modes : list of Mode
        In order of objective; ``modes[0]`` holds the best hypothesis.
    representatives : list of int
        The index of each mode's best hypothesis.
    """
    symmetric = group is not None and not group.is_trivial
    order = np.argsort(cost, kind="stable")
    reps: list[int] = []
    member = np.zeros(len(cost), dtype=bool)
    for i in order:
        if member[i]:
            continue
        reps.append(int(i))
        if len(reps) == max_modes:
            break
        # Every hypothesis within the threshold of this mode's best belongs to it (a
        # worse one; the better ones are decided already).
        near = rot
        if symmetric:
            assert group is not None
            near = group.align(rot, rot[i])
        delta = np.concatenate([so3.log(near @ rot[i].T), u - u[i]], axis=1)
        member |= np.einsum("hi,ij,hj->h", delta, information[i], delta) < threshold
    rep_rot = rot[reps]
    if symmetric:
        assert group is not None
        cov, logdet, extra = up_to_symmetry(information[reps], rep_rot, group, count_equivalents)
        rep_rot = group.align(rep_rot, np.eye(3) if reference is None else reference)
        free = 1 if group.continuous else 0
        log_z = -cost[reps] + (3.0 - 0.5 * free) * math.log(2.0 * math.pi) + 0.5 * logdet + extra
    else:
        cov = laplace_covariances(information[reps])
        sign, logdet = np.linalg.slogdet(cov)
        logdet = np.where(sign > 0, logdet, -np.inf)
        log_z = -cost[reps] + 3.0 * math.log(2.0 * math.pi) + 0.5 * logdet
    finite = np.isfinite(log_z)
    weights = np.zeros(len(reps))
    if np.any(finite):
        shifted = np.exp(log_z[finite] - np.max(log_z[finite]))
        weights[finite] = shifted / shifted.sum()
    quats = quaternion_from_matrix(rep_rot)
    trans = u[reps] - rep_rot @ centroid
    modes = [
        Mode(quats[k], trans[k], cov[k], float(cost[reps[k]]), float(log_z[k]), float(weights[k]))
        for k in range(len(reps))
    ]
    return modes, reps


def free_directions(group: SymmetryGroup, rotations: FloatArray) -> FloatArray:
    """The unit directions of ``δ = (φ, δu)`` along which poses turn freely, (K, k, 6), k ≤ 1.

    A spin about the axis of revolution through the centroid is ``φ ∥ R a``, ``δu = 0``.
    """
    out = np.zeros((len(rotations), 1 if group.continuous else 0, 6))
    if group.axis is not None:
        out[:, 0, :3] = rotations @ group.axis
    return out


def up_to_symmetry(
    information: FloatArray, rotations: FloatArray, group: SymmetryGroup, count_equivalents: bool
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Laplace covariances ``(K, 6, 6)``, their log-determinants and evidence terms ``(K,)`` up to ``group``.

    Without an axis of revolution: :func:`laplace_covariances`, and ``log |G|`` when
    ``count_equivalents``. With one, in an orthonormal basis ``[V, v]`` split off the
    spin ``v`` (:func:`free_directions`): the covariance of the five other directions is
    the inverse of the Schur complement ``A_VV - A_Vv A_vV / A_vv`` (the marginal, where
    the spin is measured at all), embedded with zero variance along ``v``; the
    log-determinant is of that 5x5; the spin adds ``log min(2π, sqrt(2π / A_vv))`` to the
    evidence, the integral over its orbit of a Gaussian of information ``A_vv`` (the
    prior's, where one is known), and the half turns ``log |G|`` as above.
    """
    count = math.log(len(group.rotations)) if count_equivalents else 0.0
    if group.axis is None:
        cov = laplace_covariances(information)
        sign, logdet = np.linalg.slogdet(cov)
        return cov, np.where(sign > 0, logdet, -np.inf), np.full(len(information), count)
    v = free_directions(group, rotations)[:, 0]
    cov = np.zeros_like(information)
    logdet = np.empty(len(information))
    extra = np.empty(len(information))
    for k, (info, vk) in enumerate(zip(symmetrize(information), v, strict=True)):
        # The complement's basis: the left singular vectors of I - v vᵀ with unit values.
        basis = np.linalg.svd(np.eye(6) - np.outer(vk, vk))[0][:, :5]
        a_vv = float(vk @ info @ vk)
        a_cc = basis.T @ info @ basis
        tiny = 1e-12 * max(float(np.trace(info)), 1e-300)
        if a_vv > tiny:
            a_cv = basis.T @ info @ vk
            a_cc = a_cc - np.outer(a_cv, a_cv) / a_vv
        # The inverse from a clipped eigendecomposition, embedded through its square root:
        # positive semi-definite to the last bit (the planner factors it), whatever the
        # round-off of the complement.
        values, vectors = np.linalg.eigh(symmetrize(a_cc))
        floor = 1e-12 * max(float(values[-1]), 1e-300)
        clipped = np.maximum(values, floor)
        logdet[k] = -float(np.sum(np.log(clipped)))
        root = basis @ (vectors / np.sqrt(clipped))
        cov[k] = symmetrize(root @ root.T)
        orbit = 2.0 * math.pi if a_vv <= tiny else min(2.0 * math.pi, math.sqrt(2.0 * math.pi / a_vv))
        extra[k] = math.log(orbit) + count
    return cov, logdet, extra


def sobol_normal_draws(count: int, dimension: int) -> FloatArray:
    """Quasi-random standard-normal draws ``(count, dimension)``: SciPy's scrambled Sobol
    points (seed 0) through the normal quantile."""
    from scipy.stats import norm, qmc

    points = qmc.Sobol(d=dimension, scramble=True, seed=0).random(count)
    return np.asarray(norm.ppf(points), dtype=np.float64)


@functools.lru_cache(maxsize=4)
def gaussian_draws(count: int = CONFIDENCE_DRAWS, dimension: int = 6) -> FloatArray:
    """Fixed quasi-random standard-normal draws ``(count, dimension)``: :func:`sobol_normal_draws`.

    Once per process (read-only): every update integrates with the same draws. The
    default ones are read from the package, saved there by ``sobol_normal_draws``
    (a test checks they are its output bit for bit), since importing ``scipy.stats``
    costs a process most of a second.
    """
    if (count, dimension) == (CONFIDENCE_DRAWS, 6):
        draws = np.load(Path(__file__).with_name(_DRAWS_FILE))
    else:
        draws = sobol_normal_draws(count, dimension)
    draws.flags.writeable = False
    return draws


def confidence(
    modes: list[Mode],
    reported: Pose,
    centroid: FloatArray,
    tolerance_rotation: float,
    tolerance_translation: float,
    draws: FloatArray | None = None,
    group: SymmetryGroup | None = None,
) -> float:
    """The mixture's mass within the tolerance of ``reported``, in [0, 1].

    Parameters
    ----------
    modes : list of Mode
    reported : Pose
        The pose the estimate reports.
    centroid : ndarray, shape (3,)
        The model's area centroid (object frame), where the modes' covariances live.
    tolerance_rotation : float
        Largest rotation error, radians.
    tolerance_translation : float
        Largest error of the frame origin's position, metres.
    draws : ndarray, shape (N, 6), optional
        Standard-normal draws; default :func:`gaussian_draws`.
    group : SymmetryGroup, optional
        Within the tolerance of an equivalent counts (module docstring): each mode is
        integrated about its equivalent nearest ``reported``.
    """
    z = gaussian_draws() if draws is None else draws
    total = 0.0
    r_hat, t_hat = reported.rotation, reported.translation
    symmetric = group is not None and not group.is_trivial
    axis = np.zeros(3) if group is None or group.axis is None else group.axis
    for mode in modes:
        # A mode lighter than half a unit in the last place of the total cannot move it
        # (its term, weight times a share, would round away): its integral is skipped.
        if mode.weight == 0.0 or mode.weight < 0.5 * np.spacing(total):
            continue
        # A symmetric square root: a Laplace covariance may be singular where the
        # information left a direction unmeasured (then no spread along it).
        values, vectors = np.linalg.eigh(mode.covariance)
        root = vectors * np.sqrt(np.maximum(values, 0.0))
        mode_rot = mode.pose.rotation
        # The mode's centroid in the world: every equivalent keeps it.
        mode_u = mode.translation + mode_rot @ centroid
        if symmetric:
            assert group is not None
            mode_rot = group.align(mode_rot[None], r_hat)[0]
        inside = mass_within(
            z,
            root,
            mode_rot,
            mode_u,
            centroid,
            r_hat,
            t_hat,
            float(tolerance_rotation),
            float(tolerance_translation),
            axis,
            group is not None and group.axis is not None,
        )
        total += mode.weight * (inside / len(z))
    return float(min(max(total, 0.0), 1.0))


@jit
def mass_within(
    z: FloatArray,
    root: FloatArray,
    mode_rot: FloatArray,
    mode_u: FloatArray,
    centroid: FloatArray,
    reported_rot: FloatArray,
    reported_t: FloatArray,
    tolerance_rotation: float,
    tolerance_translation: float,
    axis: FloatArray,
    revolution: bool,
) -> int:
    """How many of a mode's draws lie within the tolerance of a reported pose.

    Draw ``k`` is ``δ = root @ z[k]`` (``z`` (N, 6) standard normal, ``root`` a
    square root of the mode's covariance), the pose ``R = exp([φ]_x) R_mode``,
    ``u = u_mode + δu`` (centroid coordinates, ``u_mode`` the mode's centroid in
    the world); it counts when ``angle(R R̂^T) < tolerance_rotation`` and its frame
    origin ``u - R c`` is closer than ``tolerance_translation`` to ``reported_t``.

    With ``revolution``, ``R`` is first spun about the object-frame ``axis`` through
    the centroid to its equivalent nearest ``R̂``, ``R E(θ)`` with ``θ = atan2(B, A)``
    (:meth:`~activetouch.objects.symmetry.SymmetryGroup.align`), and its frame origin
    is ``u - R E(θ) c``. The NumPy computation is in ``tests/reference.py``; the tests
    compare them.
    """
    inside = 0
    e = np.empty(6)
    r = np.empty((3, 3))
    for k in range(z.shape[0]):
        for x in range(6):
            acc = 0.0
            for y in range(6):
                acc += root[x, y] * z[k, y]
            e[x] = acc
        g = exp_matrix(e[0], e[1], e[2])
        if revolution:
            _spun_check(g, mode_rot, reported_rot, axis, centroid, r)
            trace = r[0, 0]
            rc0, rc1, rc2 = r[1, 0], r[1, 1], r[1, 2]
        else:
            # R = exp([phi]_x) R_mode, its trace against R̂ and R c, row by row.
            trace = 0.0
            rc0 = rc1 = rc2 = 0.0
            for y in range(3):
                r0 = g[0, 0] * mode_rot[0, y] + g[0, 1] * mode_rot[1, y] + g[0, 2] * mode_rot[2, y]
                r1 = g[1, 0] * mode_rot[0, y] + g[1, 1] * mode_rot[1, y] + g[1, 2] * mode_rot[2, y]
                r2 = g[2, 0] * mode_rot[0, y] + g[2, 1] * mode_rot[1, y] + g[2, 2] * mode_rot[2, y]
                trace += r0 * reported_rot[0, y] + r1 * reported_rot[1, y] + r2 * reported_rot[2, y]
                rc0 += r0 * centroid[y]
                rc1 += r1 * centroid[y]
                rc2 += r2 * centroid[y]
        cos = min(max(0.5 * (trace - 1.0), -1.0), 1.0)
        if np.arccos(cos) >= tolerance_rotation:
            continue
        d0 = mode_u[0] + e[3] - rc0 - reported_t[0]
        d1 = mode_u[1] + e[4] - rc1 - reported_t[1]
        d2 = mode_u[2] + e[5] - rc2 - reported_t[2]
        if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < tolerance_translation:
            inside += 1
    return inside


@jit
def _spun_check(
    g: FloatArray,
    mode_rot: FloatArray,
    reported_rot: FloatArray,
    axis: FloatArray,
    centroid: FloatArray,
    out: FloatArray,
) -> None:
    """For ``R = g R_mode`` spun to its equivalent ``R E`` nearest ``R̂``: ``tr(R̂ᵀ R E)`` in
    ``out[0, 0]`` and ``R E c`` in ``out[1]`` (the arithmetic of :func:`mass_within`)."""
    rot = np.empty((3, 3))
    for x in range(3):
        for y in range(3):
            rot[x, y] = g[x, 0] * mode_rot[0, y] + g[x, 1] * mode_rot[1, y] + g[x, 2] * mode_rot[2, y]
    # M = R̂ᵀ R; A = tr M - aᵀ M a, B = tr(M [a]_x), the best spin θ = atan2(B, A).
    m = np.empty((3, 3))
    for x in range(3):
        for y in range(3):
            m[x, y] = (
                reported_rot[0, x] * rot[0, y]
                + reported_rot[1, x] * rot[1, y]
                + reported_rot[2, x] * rot[2, y]
            )
    a0, a1, a2 = axis[0], axis[1], axis[2]
    along = 0.0
    for x in range(3):
        along += axis[x] * (m[x, 0] * a0 + m[x, 1] * a1 + m[x, 2] * a2)
    big_a = m[0, 0] + m[1, 1] + m[2, 2] - along
    # tr(M K) with K = [a]_x: K[0,1] = -a2, K[0,2] = a1, K[1,0] = a2, K[1,2] = -a0, K[2,0] = -a1, K[2,1] = a0.
    big_b = m[1, 0] * -a2 + m[2, 0] * a1 + m[0, 1] * a2 + m[2, 1] * -a0 + m[0, 2] * -a1 + m[1, 2] * a0
    theta = np.arctan2(big_b, big_a)
    s, c = np.sin(theta), np.cos(theta)
    out[0, 0] = c * big_a + s * big_b + along
    # E c = c cos θ + (a x c) sin θ + a (a · c)(1 - cos θ), then R (E c).
    dot = a0 * centroid[0] + a1 * centroid[1] + a2 * centroid[2]
    e0 = centroid[0] * c + (a1 * centroid[2] - a2 * centroid[1]) * s + a0 * dot * (1.0 - c)
    e1 = centroid[1] * c + (a2 * centroid[0] - a0 * centroid[2]) * s + a1 * dot * (1.0 - c)
    e2 = centroid[2] * c + (a0 * centroid[1] - a1 * centroid[0]) * s + a2 * dot * (1.0 - c)
    for x in range(3):
        out[1, x] = rot[x, 0] * e0 + rot[x, 1] * e1 + rot[x, 2] * e2
