"""Candidate touches: rays on the faces of the object's bounding box at the estimated pose.

A face of the box (enlarged by a margin) is drawn with probability proportional to
its area, a uniform point on it is the ray origin, the inward face normal its
direction (docs/method.md §3). A ray is a candidate where it hits the mesh at the
estimated pose and obeys the constraints (forbidden directions, the workspace, a
largest incidence angle).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from .._validation import as_float_array, as_positive_int, check_finite, check_probe_radius
from ..errors import InputError, PlanningError
from ..estimation.prior import Prior
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel

__all__ = ["CandidateSampler", "Candidates", "box_rays", "candidates_at", "check_cone", "check_workspace"]

FloatArray = NDArray[np.float64]
#: Rays drawn at most per wanted candidate before giving up (unless ``max_draws`` is given).
DRAWS_PER_CANDIDATE = 50
#: Smallest batch of rays cast at once: below it the ray caster's call overhead dominates.
MIN_BATCH = 16
#: Rays drawn per missing candidate are ``HEADROOM / hit rate`` (10 % more than expected).
HEADROOM = 1.1
#: The hit rate assumed before the first batch, and the lowest one assumed after.
FIRST_HIT_RATE, MIN_HIT_RATE = 0.5, 0.05
#: With a support plane: how far above the table (m) the probe must stay, its ball's
#: surface or the point, at the ray's start and at its predicted contact.
TABLE_CLEARANCE = 0.001


@dataclass(frozen=True)
class Candidates:
    """Valid candidate touches, in draw order (world frame, metres).

    Attributes
    ----------
    origins, directions : ndarray, shape (B, 3)
        Ray origins and unit directions.
    contacts : ndarray, shape (B, 3)
        Predicted contacts: first hits on the mesh at the estimated pose.
    model_points : ndarray, shape (B, 3)
        The same points in the object frame, ``R̂^T (ŝ - t̂)``.
    normals : ndarray, shape (B, 3)
        Unit surface normals there, world frame (the sign follows the mesh's winding).
    drawn : int
        Rays drawn to find these (misses and excluded rays included).
    """

    origins: FloatArray
    directions: FloatArray
    contacts: FloatArray
    model_points: FloatArray
    normals: FloatArray
    drawn: int

    def __len__(self) -> int:
        return int(self.origins.shape[0])


def candidates_at(
    model: ObjectModel, pose: Pose, candidates: Candidates, probe_radius: float = 0.0
) -> Candidates:
    """The same rays' first hits on ``model`` at another pose (NaN rows where they miss)."""
    hits = model.cast(candidates.origins, candidates.directions, pose, radius=probe_radius)
    normals = model.hit_normals(hits, pose).copy()
    normals[~hits.hit] = np.nan
    return Candidates(
        candidates.origins,
        candidates.directions,
        hits.locations,
        pose.inverse_apply(hits.locations),
        normals,
        candidates.drawn,
    )


def box_rays(
    bounds: FloatArray, margin: float, pose: Pose, count: int, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Rays on the faces of a posed, enlarged bounding box, pointing inwards.

    Parameters
    ----------
    bounds : ndarray, shape (2, 3)
        Object-frame box, min and max corners (metres).
    margin : float
        Added on every side (metres).
    pose : Pose
        Pose of the box in the world.
    count : int
        Number of rays.
    rng : numpy.random.Generator

    Returns
    -------
    origins, directions : ndarray, shape (count, 3)
        World frame; directions are unit inward face normals.
    """
    lo, hi = bounds[0] - margin, bounds[1] + margin
    size = hi - lo
    # Faces in the order -x, +x, -y, +y, -z, +z; face k is normal to axis k // 2.
    areas = np.repeat([size[1] * size[2], size[0] * size[2], size[0] * size[1]], 2)
    # rng.choice(6, size=count, p=...) spelled out, as NumPy draws it (the same faces from
    # the same stream), without its checks of a p that is valid by construction.
    cdf = np.cumsum(areas / areas.sum())
    cdf /= cdf[-1]
    local, normal = _faces(cdf, rng.random(count), rng.random((count, 3)), lo, hi)
    rot = pose.rotation
    return local @ rot.T + pose.translation, normal @ rot.T


@jit
def _faces(
    cdf: FloatArray, pick: FloatArray, uniform: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Box-frame origins and inward normals of the rays, shapes (n, 3).

    Ray ``i`` starts on face ``searchsorted(cdf, pick[i], "right")`` at
    ``lo + uniform[i] (hi - lo)``, its face's coordinate set to the face: the
    operations of the NumPy expressions, element for element (``tests/reference.py``
    has them, and the tests compare the bits).
    """
    n = pick.shape[0]
    size = hi - lo
    local = np.empty((n, 3))
    normal = np.zeros((n, 3))
    for i in range(n):
        face = 0
        while face < 5 and cdf[face] <= pick[i]:
            face += 1
        for k in range(3):
            local[i, k] = lo[k] + uniform[i, k] * size[k]
        axis = face // 2
        if face % 2 == 1:
            local[i, axis] = hi[axis]
            normal[i, axis] = -1.0
        else:
            local[i, axis] = lo[axis]
            normal[i, axis] = 1.0
    return local, normal


class CandidateSampler:
    """Draws valid candidate rays for a pose.

    Parameters
    ----------
    model : ObjectModel
    n_candidates : int
        Valid candidate rays per draw.
    margin : float
        Bounding-box margin, metres.
    forbidden_directions : sequence of (axis, half_angle)
        Rays whose direction lies within ``half_angle`` (radians) of a unit
        ``axis`` are not considered; ``[((0, 0, 1), pi / 2)]`` forbids every ray
        that travels upwards, i.e. approaches from below a table.
    workspace : (lo, hi), optional
        World-frame box the ray origins must lie in (the robot's reach).
    max_draws : int, optional
        Rays drawn at most per draw before giving up; default
        ``50 * n_candidates``.
    max_incidence_deg : float, optional
        Discard candidates that meet the estimated surface more obliquely than
        this (angle between the ray and the surface normal). The information gain
        favours rays grazing the silhouette, which miss the real object as soon
        as the estimate is a little off; a limit such as 70 keeps them out.
        ``None`` (the paper): no limit.
    probe_radius : float
        The fingertip's radius, metres (0: a point probe). Above 0 a candidate's
        predicted contact is the ball's centre at first contact along its ray, its
        normal the offset surface's (:meth:`ObjectModel.cast`), and the rays start
        ``margin + probe_radius`` outside the bounding box, so that the ball starts
        clear of the object.
    support_plane : SupportPlane, optional
        The table the object rests on: a candidate must start and reach its
        predicted contact at least the probe's radius plus ``TABLE_CLEARANCE``
        above it, so that no ray passes through the table (the half-space above a
        plane is convex: the segment between two points above it stays above it).
    """

    def __init__(
        self,
        model: ObjectModel,
        n_candidates: int = 100,
        *,
        margin: float = 0.005,
        forbidden_directions: Sequence[tuple[Any, float]] = (),
        workspace: tuple[Any, Any] | None = None,
        max_draws: int | None = None,
        max_incidence_deg: float | None = None,
        probe_radius: float = 0.0,
        support_plane: SupportPlane | None = None,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        self.model = model
        self.n_candidates = as_positive_int(n_candidates, "n_candidates")
        self.margin = float(margin)
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise InputError(f"margin must be a non-negative number of metres; received {margin!r}")
        self.forbidden = [check_cone(axis, angle) for axis, angle in forbidden_directions]
        self.workspace = None if workspace is None else check_workspace(workspace)
        self.max_draws = None if max_draws is None else as_positive_int(max_draws, "max_draws")
        if max_incidence_deg is None:
            self._min_cos = -1.0
        else:
            limit = float(max_incidence_deg)
            if not 0 < limit <= 90:
                raise InputError(
                    f"max_incidence_deg must be in (0, 90] degrees; received {max_incidence_deg!r}"
                )
            self._min_cos = math.cos(math.radians(limit))
        self.max_incidence_deg = max_incidence_deg
        self.probe_radius = check_probe_radius(probe_radius)
        if support_plane is not None and not isinstance(support_plane, SupportPlane):
            raise InputError(
                f"support_plane must be an activetouch.SupportPlane; received {type(support_plane).__name__}"
            )
        self.support_plane = support_plane

    def _above_table(self, origins: FloatArray, contacts: FloatArray) -> NDArray[np.bool_]:
        """Whether each ray starts and ends (its predicted contact, a ball's centre) clear of the table."""
        if self.support_plane is None:
            return np.ones(len(origins), dtype=bool)
        # A ball's centre stays its radius above the table; a point its clearance.
        lowest = self.probe_radius + TABLE_CLEARANCE
        plane = self.support_plane
        return (plane.height(origins) >= lowest) & (plane.height(contacts) >= lowest)

    def _allowed(self, origins: FloatArray, directions: FloatArray) -> NDArray[np.bool_]:
        keep = np.ones(len(origins), dtype=bool)
        for axis, cos_limit in self.forbidden:
            keep &= directions @ axis <= cos_limit
        if self.workspace is not None:
            lo, hi = self.workspace
            keep &= np.all((origins >= lo) & (origins <= hi), axis=1)
        return keep

    def _until_enough(
        self,
        wanted: int,
        batch_of: Callable[[int], tuple[tuple[FloatArray, ...], int]],
        message: Callable[[int, int], str],
    ) -> tuple[list[tuple[FloatArray, ...]], int]:
        """Draw batches until ``wanted`` valid rays are found: the parts and the rays drawn.

        Each batch is sized from the hit rate of the one before (``HEADROOM`` over
        the expected need, at least ``MIN_BATCH``); ``batch_of(size)`` returns its
        valid rays and how many there are.

        Raises
        ------
        PlanningError
            ``message(found, drawn)``, when ``max_draws`` rays found too few.
        """
        limit = self.max_draws if self.max_draws is not None else DRAWS_PER_CANDIDATE * wanted
        parts: list[tuple[FloatArray, ...]] = []
        found = drawn = 0
        hit_rate = FIRST_HIT_RATE
        while found < wanted:
            if drawn >= limit:
                raise PlanningError(message(found, drawn))
            batch = min(max(math.ceil(HEADROOM * (wanted - found) / hit_rate), MIN_BATCH), limit - drawn)
            part, valid = batch_of(batch)
            parts.append(part)
            drawn += batch
            hit_rate = max(MIN_HIT_RATE, valid / batch)
            found += valid
        return parts, drawn

    def aim(self, prior: Prior, rng: np.random.Generator, count: int = 1) -> Candidates:
        """``count`` rays aimed where the prior lets the object be, each hitting the mesh at its own draw.

        Each ray is drawn on the enlarged bounding box of a pose drawn from
        ``prior``, and kept where it hits the mesh at that pose and obeys the
        limits: a random touch that needs no estimate, whose chance of touching the
        object is the prior's own (rays drawn at one guessed pose all miss a thin
        part that lies a few centimetres away). The candidates' contacts and normals
        are those at each ray's own draw.

        Raises
        ------
        PlanningError
            Too few rays hit within ``max_draws``.
        """
        wanted = as_positive_int(count, "count")
        reach = self.margin + self.probe_radius
        box = np.stack([self.model.bounds[0] - reach, self.model.bounds[1] + reach])
        centroid = self.model.centroid

        def batch_of(size: int) -> tuple[tuple[FloatArray, ...], int]:
            rot, u = prior.sample(rng, size, centroid)
            trans = u - rot @ centroid
            # Box rays in the object frame, then each moved by its own pose: whether a ray
            # hits is decided in the object frame, where the pose does not enter.
            local_o, local_d = box_rays(box, 0.0, Pose.identity(), size, rng)
            origins = _rotate(rot, local_o) + trans
            directions = _rotate(rot, local_d)
            keep = self._allowed(origins, directions)
            hits = self.model.cast(local_o[keep], local_d[keep], Pose.identity(), radius=self.probe_radius)
            local_n = (
                hits.normals
                if hits.normals is not None
                else self.model.face_normals[np.where(hits.hit, hits.triangles, 0)]
            )
            valid = hits.hit
            if self._min_cos > -1.0:
                valid = valid & (np.abs(np.einsum("ij,ij->i", local_n, local_d[keep])) >= self._min_cos)
            r, t = rot[keep][valid], trans[keep][valid]
            points = hits.locations[valid]
            world = _rotate(r, points) + t
            clear = self._above_table(origins[keep][valid], world)
            part = (
                origins[keep][valid][clear],
                directions[keep][valid][clear],
                world[clear],
                points[clear],
                _rotate(r, local_n[valid])[clear],
            )
            return part, int(np.count_nonzero(clear))

        parts, drawn = self._until_enough(
            wanted,
            batch_of,
            lambda found, drawn: (
                f"only {found} of {wanted} rays aimed at the prior hit {self.model.name!r} at their own "
                f"draw after {drawn} draws; relax forbidden_directions/workspace or increase max_draws"
            ),
        )
        o, d, s, m, n = (_joined([p[k] for p in parts], wanted) for k in range(5))
        return Candidates(o, d, s, m, n, drawn)

    def draw(
        self,
        pose: Pose,
        rng: np.random.Generator,
        timings: dict[str, float] | None = None,
        *,
        count: int | None = None,
        edge_margin: float = 0.0,
    ) -> Candidates:
        """Draw rays until ``count`` (default ``n_candidates``) hit the mesh at ``pose`` and obey the limits.

        ``timings`` (if given) accumulates the seconds of the ``sampling`` and
        ``raycast`` phases. ``edge_margin`` > 0 (m): then only the candidates whose
        contact at ``pose`` lies that far from an edge (:func:`away_from_edges`).

        Raises
        ------
        PlanningError
            Too few rays hit within ``max_draws``.
        """
        clock = timings if timings is not None else {}
        clock.setdefault("sampling", 0.0)
        clock.setdefault("raycast", 0.0)
        wanted = self.n_candidates if count is None else as_positive_int(count, "count")

        def batch_of(size: int) -> tuple[tuple[FloatArray, ...], int]:
            start = time.perf_counter()
            origins, directions = box_rays(
                self.model.bounds, self.margin + self.probe_radius, pose, size, rng
            )
            keep = self._allowed(origins, directions)
            if not keep.all():
                origins, directions = origins[keep], directions[keep]
            middle = time.perf_counter()
            hits = self.model.cast(origins, directions, pose, radius=self.probe_radius)
            valid = hits.hit
            normals = self.model.hit_normals(hits, pose)
            if self._min_cos > -1.0:
                valid = valid & (np.abs(np.einsum("ij,ij->i", normals, directions)) >= self._min_cos)
            if self.support_plane is not None:
                valid = valid & self._above_table(origins, np.where(valid[:, None], hits.locations, origins))
            clock["sampling"] += middle - start
            clock["raycast"] += time.perf_counter() - middle
            rows = np.flatnonzero(valid)
            part = tuple(np.take(a, rows, axis=0) for a in (origins, directions, hits.locations, normals))
            return part, len(rows)

        parts, drawn = self._until_enough(
            wanted,
            batch_of,
            lambda found, drawn: (
                f"only {found} of {wanted} candidate rays hit {self.model.name!r} at the estimated pose "
                f"after {drawn} draws; relax forbidden_directions/workspace, increase max_draws, or "
                "check that the estimated pose places the object inside the workspace"
            ),
        )
        o, d, s, n = (_joined([p[k] for p in parts], wanted) for k in range(4))
        found = Candidates(o, d, s, pose.inverse_apply(s), n, drawn)
        return found if edge_margin <= 0.0 else away_from_edges(self.model, found, edge_margin)


#: The share of the candidates that :func:`away_from_edges` keeps at least.
MIN_KEPT_SHARE = 0.2


def away_from_edges(model: ObjectModel, candidates: Candidates, margin: float) -> Candidates:
    """The candidates whose predicted contact lies at least ``margin`` (m) from an edge.

    At least ``MIN_KEPT_SHARE`` of them are kept, the farthest from an edge, so that a
    part that is all edges at this margin still has a choice. Why: a contact closer to
    an edge than the noise may belong to either face, and the Gaussian at the estimate
    is built on the face its ray hits there (docs/planning.md).
    """
    distance = model.edge_distance(candidates.model_points)
    keep = distance >= margin
    least = max(1, math.ceil(MIN_KEPT_SHARE * len(candidates)))
    if keep.sum() < least:
        keep = np.zeros(len(candidates), dtype=bool)
        keep[np.argsort(-distance, kind="stable")[:least]] = True
    if keep.all():
        return candidates
    rows = np.flatnonzero(keep)
    return Candidates(
        candidates.origins[rows],
        candidates.directions[rows],
        candidates.contacts[rows],
        candidates.model_points[rows],
        candidates.normals[rows],
        candidates.drawn,
    )


def _joined(parts: list[FloatArray], wanted: int) -> FloatArray:
    """The first ``wanted`` rows of the batches' parts, in order (no copy when one batch sufficed)."""
    return parts[0][:wanted] if len(parts) == 1 else np.concatenate(parts)[:wanted]


def _rotate(rot: FloatArray, v: FloatArray) -> FloatArray:
    """``R_h v_h`` for rotations (H, 3, 3) and vectors (H, 3), as three elementwise products."""
    return rot[:, :, 0] * v[:, None, 0] + rot[:, :, 1] * v[:, None, 1] + rot[:, :, 2] * v[:, None, 2]


def check_cone(axis: Any, angle: float) -> tuple[FloatArray, float]:
    """A forbidden cone (unit axis, cosine of the half angle), checked; :class:`InputError` otherwise."""
    vector = as_float_array(axis, "forbidden direction axis")
    if vector.shape != (3,) or not np.all(np.isfinite(vector)) or np.linalg.norm(vector) == 0:
        raise InputError(f"a forbidden direction axis must be a non-zero 3-vector; received {axis!r}")
    try:
        half = float(angle)
    except (TypeError, ValueError):
        raise InputError(f"a forbidden direction's half angle must be radians; received {angle!r}") from None
    if not 0 <= half <= math.pi:
        raise InputError(f"a forbidden direction's half angle must be in [0, pi] radians; received {angle!r}")
    # A direction d is forbidden when angle(d, axis) < half, i.e. d·axis > cos(half).
    return vector / np.linalg.norm(vector), math.cos(half)


def check_workspace(workspace: tuple[Any, Any]) -> tuple[FloatArray, FloatArray]:
    """A workspace box (lo, hi), metres, checked; :class:`InputError` otherwise."""
    try:
        lo, hi = workspace
    except (TypeError, ValueError):
        raise InputError("workspace must be a pair (lo, hi) of 3-vectors in metres") from None
    lo_arr, hi_arr = as_float_array(lo, "workspace lo"), as_float_array(hi, "workspace hi")
    if lo_arr.shape != (3,) or hi_arr.shape != (3,):
        raise InputError(
            f"workspace corners must have shape (3,); received {lo_arr.shape} and {hi_arr.shape}"
        )
    check_finite(lo_arr, "workspace lo")
    check_finite(hi_arr, "workspace hi")
    if np.any(lo_arr >= hi_arr):
        raise InputError(f"workspace lo must be below hi on every axis; received {lo_arr} and {hi_arr}")
    return lo_arr, hi_arr
