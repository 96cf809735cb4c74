"""Symmetry groups of a part: the motions that map its surface onto itself, detected or declared.

A symmetric part has several right answers: a can turned about its axis, or a box
turned upside down, is the same physical pose. A :class:`SymmetryGroup` holds

* **discrete elements** ``(S_i, o_i)``: a rotation and an offset in the model frame,
  a point ``p`` of the surface mapping to ``S_i p + o_i``;
* at most one **continuous axis**: a unit direction ``a`` through a point ``p_a``,
  every turn about it mapping the surface onto itself (a body of revolution).

Poses ``(R, t)`` and ``(R S, t + R o)`` are one physical pose. Every element keeps
the area centroid ``c`` in place (``S c + o = c``; a declared group is checked for
it), so in the estimator's centroid coordinates ``(R, u = R c + t)`` the group acts on
the rotation alone, ``R -> R S``, and a spin about the axis is the world turn
``exp(θ [R a]_x) R``, with ``u`` unchanged.

**Detection** (:func:`detect_symmetry`). The candidate axes are the principal axes of
the surface's second moment and the normals of its largest planar faces: where two
or three principal moments are equal (a hexagonal prism, a cube, a cylinder of some
proportions) the principal axes are not unique, but the faces still name the
axes. An axis is one of **revolution** when three turns by unrelated angles
(1, √2 and 7/3 radians) each map the surface samples onto the surface (99 % of
them within 0.5 % of the longest side, :data:`RELATIVE_TOLERANCE`). A body of
revolution then gets the half turn across its axis if it has one (a cylinder does,
a cone or a bottle does not). Otherwise the turns by ``2 π / k`` (``k`` in
:data:`ORDERS`) about each candidate axis are tried and the ones found closed under
composition. It finds boxes, cubes, regular prisms and pyramids, cylinders, cones
and other bodies of revolution. It does not find a symmetry about an axis that is
neither principal nor normal to a large face, an order not in :data:`ORDERS`
(7, or above 8 short of revolution), reflections (a mirror image is no rigid
motion) or symmetries a mesh's defects break by more than the tolerance. A
sphere (revolution about every axis) is reported with one free axis and a warning.

A **near-symmetry** (a flat, a notch, a hole: :mod:`.near_symmetry`) fails the
test: the feature moves more than 1 % of the samples, so its turned pose stays an
error and the estimator carries it as a twin.

**Declared** (:func:`~.declared_symmetry.symmetry_from`): a user's group overrides
detection, BOP's ``models_info.json`` entry or a short form such as ``"revolution:z"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .. import _notices as notices
from ..errors import SymmetryWarning
from ..geometry import so3
from ..geometry.pose import Pose
from ..geometry.quaternion import quaternion_from_matrix


class Surface(Protocol):
    """What the group needs of a model (:class:`~activetouch.objects.model.ObjectModel` has it)."""

    name: str
    vertices: FloatArray
    faces: NDArray[np.int64]
    centroid: FloatArray
    surface_points: FloatArray

    @property
    def extents(self) -> FloatArray: ...

    def plane_offsets(self, points: FloatArray) -> FloatArray: ...


__all__ = [
    "ORDERS",
    "SymmetryGroup",
    "closure",
    "contains",
    "detect_symmetry",
    "maps_onto_itself",
    "perpendicular",
    "surface_moment",
]

FloatArray = NDArray[np.float64]

#: Orders of the rotations tried about each candidate axis.
ORDERS = (2, 3, 4, 5, 6, 8)
#: Turns (radians) that test an axis for revolution: no two are commensurate with each
#: other or with a full turn, so a part of finite order fails at least one.
REVOLUTION_TEST_ANGLES = (1.0, math.sqrt(2.0), 7.0 / 3.0)
#: A rotation is a symmetry when 99 % of the surface samples land within this share of
#: the mesh's longest side of the surface (0.5 %: 0.75 mm at 0.15 m, below a touch's noise).
RELATIVE_TOLERANCE = 0.005
#: Surface samples checked per rotation.
CHECK_POINTS = 4000
#: Samples searched at a time: most rotations that are no symmetry fail within the first chunk.
CHUNK = 500
#: The share of the checked samples that must lie within the tolerance.
QUANTILE = 0.99
#: Planar faces whose normals are candidate axes: at most this many, each at least
#: :data:`FACE_SHARE` of the area, faces within :data:`FACE_ANGLE` of one normal.
FACE_CANDIDATES = 8
FACE_SHARE = 0.02
FACE_ANGLE = math.radians(2.0)
#: Elements of a discrete group at most (the icosahedron's rotations are 60, a prism's of
#: order 8 16): beyond it the generators do not close.
MAX_ORDER = 120


@dataclass(frozen=True, eq=False)
class SymmetryGroup:
    """The motions that map a part onto itself (model frame, metres).

    Attributes
    ----------
    rotations : ndarray, shape (S, 3, 3)
        The discrete elements' rotations, the identity first; closed under
        composition (with the axis, the elements besides the turns about it).
    offsets : ndarray, shape (S, 3)
        Their offsets: a surface point ``p`` maps to ``rotations[i] @ p + offsets[i]``.
    axis : ndarray, shape (3,), or None
        A unit axis of revolution (model frame), or ``None``.
    axis_point : ndarray, shape (3,), or None
        A point of that axis (the centroid for a detected one).
    source : {"detected", "declared", "off"}
        Where the group came from; ``"off"``: the trivial group of an estimator told not
        to use the part's (``HypothesesOptions(symmetry=False)``).
    """

    rotations: FloatArray
    offsets: FloatArray
    axis: FloatArray | None = None
    axis_point: FloatArray | None = None
    source: str = "detected"

    @classmethod
    def trivial(cls, source: str = "detected") -> SymmetryGroup:
        """The identity alone: no symmetry."""
        return cls(np.eye(3)[None], np.zeros((1, 3)), source=source)

    @property
    def is_trivial(self) -> bool:
        """No element but the identity."""
        return len(self.rotations) == 1 and self.axis is None

    @property
    def continuous(self) -> bool:
        """The group holds the turns about an axis."""
        return self.axis is not None

    @property
    def label(self) -> str:
        """A short name: ``"none"``, ``"revolution"``, ``"revolution and a half turn"``, ``"4 rotations"``."""
        if self.axis is not None:
            return "revolution" if len(self.rotations) == 1 else "revolution and a half turn"
        return "none" if len(self.rotations) == 1 else f"{len(self.rotations)} rotations"

    def describe(self) -> str:
        """One line for a person: the group, its axis, where it came from."""
        if self.axis is not None:
            axis = ", ".join(f"{v:.3g}" for v in np.round(self.axis, 6) + 0.0)
            extra = "" if len(self.rotations) == 1 else ", and a half turn across it"
            free = "in the model frame: the spin about it is free"
            return f"revolution about ({axis}) {free}{extra} ({self.source})"
        if self.source == "off":
            return "not used (HypothesesOptions.symmetry is off): equivalent poses are separate modes"
        if len(self.rotations) == 1:
            return f"none ({self.source})"
        return f"{len(self.rotations)} rotations onto itself ({self.source})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the label, the description, the source, the axis and the BOP form (:meth:`to_bop`)."""
        return {
            "label": self.label,
            "description": self.describe(),
            "source": self.source,
            "discrete": len(self.rotations),
            "axis": None if self.axis is None else _clean(self.axis),
            **self.to_bop(),
        }

    def to_bop(self) -> dict[str, Any]:
        """BOP's ``models_info.json`` keys: row-major 4x4 matrices and axis offsets in millimetres.

        The identity is left out, as BOP does; :func:`~.declared_symmetry.symmetry_from` reads this back.
        """
        out: dict[str, Any] = {}
        discrete = []
        for rot, off in zip(self.rotations[1:], self.offsets[1:], strict=True):
            matrix = np.eye(4)
            matrix[:3, :3], matrix[:3, 3] = rot, 1000.0 * off
            discrete.append(_clean(matrix.ravel()))
        if discrete:
            out["symmetries_discrete"] = discrete
        if self.axis is not None:
            assert self.axis_point is not None  # set with the axis
            out["symmetries_continuous"] = [
                {"axis": _clean(self.axis), "offset": _clean(1000.0 * self.axis_point)}
            ]
        return out

    def align(self, rotations: FloatArray, reference: FloatArray) -> FloatArray:
        """Each rotation's equivalent nearest to ``reference``, shape (N, 3, 3).

        Parameters
        ----------
        rotations : ndarray, shape (N, 3, 3)
            Pose rotations (model to world).
        reference : ndarray, shape (3, 3) or (N, 3, 3)

        Notes
        -----
        The equivalents of ``R`` are ``R S_i exp(θ [a]_x)``. For each ``S_i`` the best
        ``θ`` has a closed form: with ``M = Rᵣᵀ R S_i``, ``tr(M exp(θ[a]_x)) = A cos θ +
        B sin θ + aᵀMa`` for ``A = tr M - aᵀMa``, ``B = tr(M [a]_x)``, largest (the
        angle to the reference smallest) at ``θ = atan2(B, A)``.
        """
        if self.is_trivial:
            return rotations
        ref = np.broadcast_to(reference, rotations.shape)
        cand = rotations[:, None] @ self.rotations[None]
        rel = np.swapaxes(ref, -1, -2)[:, None] @ cand
        if self.axis is not None:
            a = self.axis
            k = so3.skew(a)
            along = np.einsum("i,nsij,j->ns", a, rel, a)
            theta = np.arctan2(np.einsum("nsij,ji->ns", rel, k), np.trace(rel, axis1=-2, axis2=-1) - along)
            spin = _turns(a, theta)
            cand = cand @ spin
            rel = rel @ spin
        best = np.argmin(so3.angle(rel), axis=1)
        return np.asarray(cand[np.arange(len(cand)), best], dtype=np.float64)

    def angle(self, rotations: FloatArray, reference: FloatArray) -> FloatArray:
        """The rotation angle (radians) from ``reference`` to each rotation's nearest equivalent, (N,).

        With an axis of revolution it is the angle between the two poses' axes
        (``R a`` and ``Rᵣ a``), minimised together with the discrete elements.
        """
        return np.asarray(
            so3.angle(
                np.swapaxes(np.broadcast_to(reference, rotations.shape), -1, -2)
                @ self.align(rotations, reference)
            ),
            dtype=np.float64,
        )

    def nearest(self, estimate: Pose, truth: Pose, centroid: FloatArray) -> Pose:
        """The equivalent of ``truth`` nearest to ``estimate`` in rotation, centroid kept in place.

        ``(R', t + R c - R' c)`` for the nearest equivalent rotation ``R'``: every
        element keeps the centroid ``c``; ``truth`` itself for the trivial group.
        """
        if self.is_trivial:
            return truth
        rot = self.align(truth.rotation[None], estimate.rotation)[0]
        if np.allclose(rot, truth.rotation, atol=1e-12):
            return truth
        return Pose(
            quaternion_from_matrix(rot), truth.translation + truth.rotation @ centroid - rot @ centroid
        )

    def free_axes(self, rotation: FloatArray) -> FloatArray:
        """The world directions about which a pose of this rotation turns freely, shape (k, 3), k ≤ 1."""
        if self.axis is None:
            return np.zeros((0, 3))
        return np.asarray((rotation @ self.axis)[None], dtype=np.float64)


def _clean(values: FloatArray) -> list[float]:
    """Numbers for JSON, round-off below 1e-12 made 0 (a file a person reads)."""
    return [float(v) for v in np.where(np.abs(values) < 1e-12, 0.0, values)]


def _turns(axis: FloatArray, theta: FloatArray) -> FloatArray:
    """``exp(θ [a]_x)`` for one unit axis and angles of any shape, shape (*theta.shape, 3, 3)."""
    k = so3.skew(axis)
    s, c = np.sin(theta)[..., None, None], np.cos(theta)[..., None, None]
    return np.asarray(np.eye(3) + s * k + (1.0 - c) * (k @ k), dtype=np.float64)


# detection ------------------------------------------------------------------------


def detect_symmetry(model: Surface, tolerance: float | None = None) -> SymmetryGroup:
    """The rotations about the centroid that map the surface onto itself (module docstring).

    Parameters
    ----------
    model : Surface
    tolerance : float, optional
        Largest distance (m) of the mapped samples (99th percentile) to the
        surface; default 0.5 % of the longest side.

    Returns
    -------
    SymmetryGroup
        ``source="detected"``; the trivial group for a part with no symmetry.
    """
    tol = RELATIVE_TOLERANCE * float(np.max(model.extents)) if tolerance is None else float(tolerance)
    # A fixed subset of the samples is plenty to refute a rotation that is no symmetry.
    count = len(model.surface_points)
    pick = np.random.default_rng(0).choice(count, min(count, CHECK_POINTS), replace=False)
    points = model.surface_points[pick]
    c = model.centroid
    axes = candidate_axes(model)

    def maps(rot: FloatArray) -> bool:
        return maps_onto_itself(model, points, rot, tol)

    revolution = [a for a in axes if all(maps(so3.exp(angle * a)) for angle in REVOLUTION_TEST_ANGLES)]
    if revolution:
        axis = revolution[0]
        if len(revolution) > 1:
            notices.warn(
                f"{model.name!r} turns onto itself about {len(revolution)} axes (a sphere?): its "
                "orientation cannot be known; only one axis is treated as free",
                SymmetryWarning,
                stacklevel=2,
            )
        across = [b for b in axes if abs(float(b @ axis)) < 0.02] + [perpendicular(axis)]
        # With every spin about the axis in the group, one half turn across it is all of them.
        flip = next((f for f in (so3.exp(math.pi * b) for b in across[:4]) if maps(f)), None)
        rot = np.eye(3)[None] if flip is None else np.stack([np.eye(3), flip])
        return SymmetryGroup(rot, c - rot @ c, axis, c.copy(), "detected")
    group = np.eye(3)[None]
    for axis in axes:
        for order in ORDERS:
            rot = so3.exp((2.0 * math.pi / order) * axis)
            if not contains(group, rot) and maps(rot):
                group = _grown(group, rot, maps)
    return SymmetryGroup(group, c - group @ c, source="detected")


def candidate_axes(model: Surface) -> FloatArray:
    """The principal axes of the surface and the normals of its largest planar faces, (k, 3), distinct.

    Axes within 1° of each other (either sign) are one.
    """
    axes = list(np.linalg.eigh(surface_moment(model))[1].T)
    for normal in _face_directions(model):
        if all(abs(float(normal @ a)) < math.cos(math.radians(1.0)) for a in axes):
            axes.append(normal)
    return np.asarray(axes, dtype=np.float64)


def _face_directions(model: Surface) -> list[FloatArray]:
    """Normals of the planar faces holding at least :data:`FACE_SHARE` of the area, largest first.

    Faces whose normals lie within :data:`FACE_ANGLE` of a seed face's (either sign)
    are one face; the seeds are the largest faces not yet grouped, tried
    ``4 FACE_CANDIDATES`` times at most (a smooth scan has no planar face at all).
    """
    tri = model.vertices[model.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    doubled = np.linalg.norm(cross, axis=1)
    valid = doubled > 0
    normals = cross[valid] / doubled[valid, None]
    area = doubled[valid] / doubled[valid].sum()
    free = np.ones(len(area), dtype=bool)
    order = np.argsort(-area, kind="stable")
    found: list[tuple[float, FloatArray]] = []
    cos = math.cos(FACE_ANGLE)
    seeds = 0
    for seed in order:
        if len(found) >= FACE_CANDIDATES or seeds >= 4 * FACE_CANDIDATES:
            break
        if not free[seed]:
            continue
        seeds += 1
        dots = normals @ normals[seed]
        member = free & (np.abs(dots) > cos)
        free &= ~member
        share = float(area[member].sum())
        if share >= FACE_SHARE:
            signed = normals[member] * np.sign(dots[member])[:, None]
            mean = area[member] @ signed
            found.append((share, mean / np.linalg.norm(mean)))
    found.sort(key=lambda f: -f[0])
    return [f[1] for f in found]


def perpendicular(axis: FloatArray) -> FloatArray:
    """A unit vector perpendicular to ``axis``: across it from the model axis least aligned with it."""
    other = np.eye(3)[int(np.argmin(np.abs(axis)))]
    v = np.cross(axis, other)
    return np.asarray(v / np.linalg.norm(v), dtype=np.float64)


def surface_moment(model: Surface) -> FloatArray:
    """The surface's second moment about the centroid, exact per triangle, (3, 3).

    For a triangle of area ``A`` and corners ``a, b, c``:
    ``integral x x^T dA = A / 12 (a a^T + b b^T + c c^T + s s^T)``, ``s = a + b + c``;
    exact, where random samples would tilt the axes by their noise.
    """
    tri = model.vertices[model.faces] - model.centroid
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = tri.sum(axis=1)
    outer = np.einsum("fki,fkj->fij", tri, tri) + np.einsum("fi,fj->fij", total, total)
    return np.asarray(np.einsum("f,fij->ij", area / 12.0, outer), dtype=np.float64)


def maps_onto_itself(model: Surface, points: FloatArray, rot: FloatArray, tolerance: float) -> bool:
    """Whether the 99th percentile of the moved samples' distances to the surface is below ``tolerance``.

    The samples ``points`` (object frame) turn by ``rot`` about the centroid. The
    distance is to the nearest sample's tangent plane: free of the samples'
    spacing. The samples are searched a chunk at a time: once ``n - j`` of them lie
    beyond the tolerance, with ``j = floor(0.99 (n - 1))``, the two order statistics
    that the percentile interpolates between lie beyond it too, so the rotation fails
    without searching the rest (most rotations tried are no symmetry).
    """
    c = model.centroid
    moved = (points - c) @ rot.T + c
    n = len(moved)
    beyond_allowed = n - math.floor(QUANTILE * (n - 1))
    distances = np.empty(n)
    beyond = 0
    for begin in range(0, n, CHUNK):
        part = np.abs(model.plane_offsets(moved[begin : begin + CHUNK]))
        distances[begin : begin + CHUNK] = part
        beyond += int(np.count_nonzero(part >= tolerance))
        if beyond >= beyond_allowed:
            return False
    return bool(np.quantile(distances, QUANTILE) < tolerance)


def contains(group: FloatArray, rot: FloatArray) -> bool:
    """Whether ``rot`` is within 1e-4 rad of an element of ``group`` (S, 3, 3)."""
    return bool(np.any(so3.angle(group @ rot.T) < 1e-4))


def closure(generators: list[FloatArray]) -> FloatArray | None:
    """All products of ``generators`` (a finite group of rotations), identity first.

    Elements within 1e-4 rad are one (a mesh's axes carry round-off); ``None`` past
    :data:`MAX_ORDER` elements (the generators do not close).
    """
    group = np.eye(3)[None]
    frontier = list(generators)
    while frontier:
        rot = frontier.pop()
        if contains(group, rot):
            continue
        if len(group) >= MAX_ORDER:
            return None
        group = np.concatenate([group, rot[None]])
        frontier.extend(rot @ g for g in generators)
    return group


def _grown(group: FloatArray, generator: FloatArray, maps: Any) -> FloatArray:
    """``group`` and ``generator``'s closure, if every element it adds maps the part onto itself.

    A turn that passes the test only nearly (an order-5 turn of a 16-sided prism) would
    compose with the true ones into turns that do not: then the group stays as it was.
    """
    if contains(group, generator):
        return group
    grown = closure([*group[1:], generator])
    if grown is None or not all(maps(r) for r in grown if not contains(group, r)):
        return group
    return grown
