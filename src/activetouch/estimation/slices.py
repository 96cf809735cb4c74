"""The slice check: the Laplace covariance's tails tested against the objective itself.

The confidence is a mode's mass within the tolerance, and the Laplace Gaussian reads
that mass off the objective's curvature at the mode. Where the objective is not
quadratic out to the tolerance, the Gaussian is wrong exactly where the confidence is
decided: a contact near the edge of a flat leaves a plateau beyond a cliff, and the
curvature at the mode says nothing of it. So along each principal direction of a
mode's covariance the objective is evaluated out to twice the tolerance, the
one-dimensional density ``exp(-Δf)`` on that line is integrated, and where it puts more
mass beyond the tolerance than the Gaussian does, that direction's standard deviation
is widened until the Gaussian puts as much there. Never narrowed: a cliff that makes the
objective steeper than its curvature is not trusted to cut the tail.

The density along an eigenvector of the covariance is, for a Gaussian, exactly its
marginal along that direction, so where the objective is quadratic the check changes
nothing (up to the grid's rounding, the same for both, since the Gaussian is integrated
on the same grid).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..geometry import so3
from .likelihood import Likelihood
from .modes import Mode

__all__ = [
    "SLICE_STEPS",
    "TOLERANCE_STEPS",
    "SliceGrid",
    "Slices",
    "probe_slices",
    "slice_grid",
    "widened_sd",
]

FloatArray = NDArray[np.float64]

#: Points along each side of a direction, in standard deviations of the Laplace
#: Gaussian, and in steps to the tolerance (the boundary itself is a point, so the mass
#: within it is integrated exactly on the grid).
SLICE_STEPS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
TOLERANCE_STEPS = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
_PER_SIDE = len(SLICE_STEPS) + len(TOLERANCE_STEPS)
_POINTS = 2 * _PER_SIDE + 1
#: Slice points further out than this many standard deviations seed the search where the
#: objective rises less than ``SEED_RISE`` nats (a Gaussian rises 2 at 2 s.d.).
SEED_FROM = 2.0
SEED_RISE = 2.0
#: The widest a direction is widened, in its own standard deviations.
MAX_WIDENING = 1000.0


def _segments(grid: FloatArray, cost: FloatArray) -> FloatArray:
    """The integral of ``exp(-cost)`` over each grid interval, the cost linear between
    points (exact for an exponential tail and for a plateau). ``grid`` (..., P) sorted."""
    h = np.diff(grid, axis=-1)
    f1, f2 = cost[..., :-1], cost[..., 1:]
    # From the lower end, so that nothing overflows: h e^(-lo) (1 - e^(-a)) / a, a = |Δf|.
    low = np.minimum(f1, f2)
    a = np.abs(f2 - f1)
    small = a < 1e-9
    ramp = np.where(small, 1.0, -np.expm1(-a) / np.where(small, 1.0, a))
    return np.asarray(h * np.exp(-low) * ramp)


def _outer_share(grid: FloatArray, cost: FloatArray, inner: NDArray[np.bool_]) -> FloatArray:
    """The share of the line's mass on the intervals outside the tolerance (``inner`` marks
    the intervals within it)."""
    seg = _segments(grid, cost)
    total = seg.sum(axis=-1)
    return np.asarray(np.where(inner, 0.0, seg).sum(axis=-1) / total)


def widened_sd(grid: FloatArray, rise: FloatArray, sd: FloatArray, reach: FloatArray) -> FloatArray:
    """Standard deviations widened to the slices' mass beyond the tolerance.

    Parameters
    ----------
    grid : ndarray, shape (D, P)
        Steps along each direction, sorted.
    rise : ndarray, shape (D, P)
        The objective there above the mode's, nats.
    sd : ndarray, shape (D,)
        The Laplace standard deviations.
    reach : ndarray, shape (D,)
        The steps at which the tolerance is left (points of ``grid``, both signs).

    Returns
    -------
    ndarray, shape (D,)
        The smallest ``s >= sd`` whose Gaussian, integrated on the same grid, puts as
        large a share of the line's mass beyond ``reach`` as ``exp(-rise)`` does (at most
        ``MAX_WIDENING`` times ``sd``).
    """
    mid = 0.5 * (grid[:, 1:] + grid[:, :-1])
    inner = np.abs(mid) < reach[:, None]
    seen = _outer_share(grid, rise, inner)

    def gaussian(s: FloatArray) -> FloatArray:
        return _outer_share(grid, 0.5 * (grid / s[:, None]) ** 2, inner)

    wider = seen > gaussian(sd)
    if not np.any(wider):
        return sd  # the usual case where the basin is quadratic: no bisection
    # Bisection on log s: the Gaussian's share outside grows with s.
    lo, hi = np.zeros(len(sd)), np.full(len(sd), np.log(MAX_WIDENING))
    for _ in range(40):
        m = 0.5 * (lo + hi)
        below = gaussian(sd * np.exp(m)) < seen
        lo, hi = np.where(below, m, lo), np.where(below, hi, m)
    return np.asarray(np.where(wider, sd * np.exp(hi), sd))


@dataclass(frozen=True)
class Slices:
    """The objective along each principal direction of some modes' covariances.

    Attributes
    ----------
    rot : ndarray, shape (M, 3, 3)
    u : ndarray, shape (M, 3)
        Every point of every slice (centroid coordinates), mode by mode.
    rise : ndarray, shape (M,)
        The objective there above its mode's own, nats.
    beyond : ndarray, shape (M,)
        Whether the point lies further out than ``SEED_FROM`` standard deviations.
    grids : tuple of SliceGrid
        Each mode's grid (its live directions' points are in ``rot``, ``u`` and ``rise``
        in order, ``2 * _PER_SIDE + 1`` each).
    """

    rot: FloatArray
    u: FloatArray
    rise: FloatArray
    beyond: NDArray[np.bool_]
    grids: tuple[SliceGrid, ...]

    def seeds(self) -> tuple[FloatArray, FloatArray]:
        """The points where the objective is flatter than the Gaussian promised: beyond
        ``SEED_FROM`` standard deviations and less than ``SEED_RISE`` nats up (a Gaussian is
        at least 2 up there), or below the mode. A basin there, or a valley the mode's
        refinement never followed, is searched from them."""
        pick = (self.beyond & (self.rise < SEED_RISE)) | (self.rise < -SEED_RISE)
        return self.rot[pick], self.u[pick]

    def widened(self) -> list[FloatArray]:
        """Each mode's covariance, each principal direction widened where its slice puts more
        mass beyond the tolerance than the Laplace Gaussian does (module docstring)."""
        out = []
        start = 0
        for grid in self.grids:
            live = grid.live
            widened = grid.sd.copy()
            n = int(np.count_nonzero(live)) * _POINTS
            if n:
                f = self.rise[start : start + n].reshape(-1, _POINTS)
                start += n
                widened[live] = widened_sd(grid.grid[live], f, grid.sd[live], grid.reach[live])
            out.append((grid.vectors * widened**2) @ grid.vectors.T)
        return out


@dataclass(frozen=True)
class SliceGrid:
    """Where one mode's slices are probed.

    Attributes
    ----------
    vectors : ndarray, shape (6, 6)
        The covariance's eigenvectors (columns), in centroid coordinates.
    sd : ndarray, shape (6,)
        The Laplace standard deviation along each.
    reach : ndarray, shape (6,)
        The step along each at which the pose leaves the tolerance (to first order: the
        rotation reaches its tolerance, or the frame origin its own).
    live : ndarray of bool, shape (6,)
        The directions probed (not those the information left unmeasured).
    grid : ndarray, shape (6, P)
        The steps along each, sorted, ``0`` in the middle.
    """

    vectors: FloatArray
    sd: FloatArray
    reach: FloatArray
    live: NDArray[np.bool_]
    grid: FloatArray


def slice_grid(
    covariance: FloatArray,
    rotation: FloatArray,
    centroid: FloatArray,
    tolerance_rotation: float,
    tolerance_translation: float,
) -> SliceGrid:
    """The steps along each principal direction of a mode's ``covariance`` (6, 6) at which
    the slice check evaluates the objective: ``SLICE_STEPS`` standard deviations and
    ``TOLERANCE_STEPS`` of the way to the tolerance, on both sides. ``rotation`` (3, 3) is
    the mode's, ``centroid`` (3,) the model's (object frame)."""
    values, vectors = np.linalg.eigh(covariance)
    sd = np.sqrt(np.maximum(values, 0.0))
    rc = rotation @ centroid
    phi, du = vectors[:3].T, vectors[3:].T  # (6, 3) each: direction k's parts
    # A unit step along a direction turns by |φ| and moves the frame origin by du - φ × Rc
    # (the origin is u - R c).
    turn = np.linalg.norm(phi, axis=1)
    shift = np.linalg.norm(du - np.cross(phi, rc), axis=1)
    with np.errstate(divide="ignore"):
        reach = np.minimum(tolerance_rotation / turn, tolerance_translation / shift)
    live = (sd > 1e-12 * reach) & np.isfinite(reach)
    steps = np.asarray(SLICE_STEPS)[None] * sd[:, None]
    to_tolerance = np.asarray(TOLERANCE_STEPS)[None] * reach[:, None]
    side = np.sort(np.concatenate([steps, to_tolerance], axis=1), axis=1)
    grid = np.concatenate([-side[:, ::-1], np.zeros((6, 1)), side], axis=1)
    return SliceGrid(vectors, sd, reach, live, grid)


def probe_slices(
    like: Likelihood, modes: list[Mode], tolerance_rotation: float, tolerance_translation: float
) -> Slices:
    """The objective along each principal direction of the modes' covariances, out to twice
    the tolerance (:func:`slice_grid`), in one evaluation of the bank's objective.

    Parameters
    ----------
    like : Likelihood
        The objective the modes were found on.
    modes : list of Mode
        Their covariances in centroid coordinates ``δ = (φ, δu)`` (radians, metres).
    tolerance_rotation, tolerance_translation : float
        The confidence's tolerance, radians and metres (of the frame origin).
    """
    rots, us, beyond, grids = [], [], [], []
    for mode in modes:
        rot = mode.pose.rotation
        grid = slice_grid(mode.covariance, rot, like.centroid, tolerance_rotation, tolerance_translation)
        delta = (grid.grid[:, :, None] * grid.vectors.T[:, None, :])[grid.live].reshape(-1, 6)
        rots.append(so3.exp(delta[:, :3]) @ rot)
        us.append(mode.translation + rot @ like.centroid + delta[:, 3:])
        beyond.append((np.abs(grid.grid) > SEED_FROM * grid.sd[:, None])[grid.live].ravel())
        grids.append(grid)
    rot_all, u_all = np.concatenate(rots), np.concatenate(us)
    cost = like.system(rot_all, u_all, use_rays=True).cost.reshape(-1, _POINTS)
    rise = (cost - cost[:, _PER_SIDE : _PER_SIDE + 1]).ravel()
    return Slices(rot_all, u_all, rise, np.concatenate(beyond), tuple(grids))
