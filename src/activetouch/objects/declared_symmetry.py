"""A symmetry group as a user declares it: BOP's ``models_info.json`` entry, or a short form.

A declared group overrides detection (:func:`~.symmetry.detect_symmetry`). BOP's entry
holds ``symmetries_discrete``, row-major 4x4 matrices with translations in
millimetres, and ``symmetries_continuous``, ``{"axis": [..], "offset": [..]}`` in
millimetres; the short forms (:data:`SHORT_FORMS`) name the common groups about a model
axis. Every declaration is checked against the part: an element must keep its centroid
in place, which a declaration in metres or in another frame does not.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..geometry import so3
from .symmetry import MAX_ORDER, Surface, SymmetryGroup, closure, contains, detect_symmetry, perpendicular

__all__ = ["SHORT_FORMS", "symmetry_from"]

FloatArray = NDArray[np.float64]

#: A declared element may move the centroid by at most this share of the longest side
#: (2 %, 3 mm at 0.15 m) before the declaration is refused as being in other units or frame.
DECLARED_SHARE = 0.02
#: The short forms of a declared group (``AXIS``: ``x``, ``y``, ``z`` or three numbers
#: ``ax,ay,az`` in the model frame; every axis passes through the area centroid).
SHORT_FORMS = {
    "detect": "detect the group from the mesh (the default)",
    "none": "no symmetry: every turned pose is an error",
    "revolution:AXIS": "any turn about AXIS (a cone, a bottle)",
    "cylinder:AXIS": "any turn about AXIS and a half turn across it (a can)",
    "cyclic:N:AXIS": "the N turns by 2 pi / N about AXIS",
    "dihedral:N:AXIS": "cyclic:N:AXIS and the half turns across AXIS, one of them about the next model axis",
}


def symmetry_from(declared: Any, model: Surface) -> SymmetryGroup:
    """The group a user declares, checked against the model.

    Parameters
    ----------
    declared : str or mapping or None
        ``None`` or ``"detect"``: :func:`detect_symmetry`. A short form
        (:data:`SHORT_FORMS`), or a BOP ``models_info.json`` entry (a mapping with
        ``symmetries_discrete`` and/or ``symmetries_continuous``; an entry with
        neither declares no symmetry).
    model : Surface

    Raises
    ------
    InputError
        A form not understood, a matrix that is no rotation, or an element that moves
        the part's centroid by more than 2 % of its longest side (a declaration in
        metres, or in another frame).
    """
    if declared is None or declared == "detect":
        return detect_symmetry(model)
    if isinstance(declared, str):
        return _from_short_form(declared.strip(), model)
    if isinstance(declared, Mapping):
        return _from_bop(declared, model)
    raise InputError(
        f"a symmetry is declared as a short form ({', '.join(SHORT_FORMS)}) or a BOP models_info "
        f"entry; received {type(declared).__name__}"
    )


def _declaredclosure(generators: list[FloatArray]) -> FloatArray:
    group = closure(generators)
    if group is None:
        raise InputError(f"the declared rotations do not close into a group of at most {MAX_ORDER} elements")
    return group


def _axis_of(text: str) -> FloatArray:
    named = {"x": 0, "y": 1, "z": 2}
    if text in named:
        return np.eye(3)[named[text]]
    try:
        axis = np.array([float(v) for v in text.split(",")])
    except ValueError:
        axis = np.zeros(0)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.linalg.norm(axis) > 0:
        raise InputError(f"a symmetry axis is x, y, z or three numbers 'ax,ay,az'; received {text!r}")
    return np.asarray(axis / np.linalg.norm(axis), dtype=np.float64)


def _from_short_form(text: str, model: Surface) -> SymmetryGroup:
    c = model.centroid
    kind, _, rest = text.partition(":")
    if kind == "none" and not rest:
        return SymmetryGroup.trivial("declared")
    if kind in ("revolution", "cylinder") and rest:
        axis = _axis_of(rest)
        rot = [np.eye(3)] + ([so3.exp(math.pi * perpendicular(axis))] if kind == "cylinder" else [])
        rotations = np.asarray(rot)
        return SymmetryGroup(rotations, c - rotations @ c, axis, c.copy(), "declared")
    if kind in ("cyclic", "dihedral"):
        order, _, axis_text = rest.partition(":")
        if not order.isdigit() or not 2 <= int(order) <= 60 or not axis_text:
            raise InputError(
                f"{kind} symmetry is written {kind}:N:AXIS with N from 2 to 60; received {text!r}"
            )
        axis = _axis_of(axis_text)
        generators = [so3.exp((2.0 * math.pi / int(order)) * axis)]
        if kind == "dihedral":
            generators.append(so3.exp(math.pi * perpendicular(axis)))
        rotations = _declaredclosure(generators)
        return SymmetryGroup(rotations, c - rotations @ c, source="declared")
    raise InputError(
        f"unknown symmetry {text!r}; the short forms are {', '.join(SHORT_FORMS)} (or a BOP entry)"
    )


def _rotation_of(values: Any, what: str) -> tuple[FloatArray, FloatArray]:
    """A BOP 4x4 (16 numbers, row-major; or 4 rows) as a rotation and an offset in metres."""
    try:
        matrix = np.asarray(values, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be 16 numbers (a row-major 4x4 matrix); received {values!r}") from None
    if not np.all(np.isfinite(matrix)):
        raise InputError(f"{what} holds a non-finite number")
    rot = matrix[:3, :3]
    # BOP files round their matrices: orthonormalised, but a matrix far from a rotation is refused.
    u, _, vt = np.linalg.svd(rot)
    nearest = u @ vt
    if np.linalg.det(nearest) < 0 or np.max(np.abs(nearest - rot)) > 1e-3:
        raise InputError(f"{what} is no rotation (its 3x3 block is not orthonormal with determinant 1)")
    return nearest, matrix[:3, 3] / 1000.0


def _from_bop(entry: Mapping[str, Any], model: Surface) -> SymmetryGroup:
    known = {"symmetries_discrete", "symmetries_continuous"}
    c = model.centroid
    allowed = DECLARED_SHARE * float(np.max(model.extents))
    discrete = entry.get("symmetries_discrete", []) or []
    continuous = entry.get("symmetries_continuous", []) or []
    if not isinstance(discrete, list) or not isinstance(continuous, list):
        raise InputError(f"{sorted(known)} are lists in BOP's models_info format")
    rotations, offsets = [np.eye(3)], [np.zeros(3)]
    for i, values in enumerate(discrete):
        rot, off = _rotation_of(values, f"symmetries_discrete[{i}]")
        moved = float(np.linalg.norm(rot @ c + off - c))
        if moved > allowed:
            raise InputError(
                f"symmetries_discrete[{i}] moves the part's centroid by {1000 * moved:.1f} mm: a symmetry "
                "keeps it in place (translations are in millimetres, in the model's frame)"
            )
        if not contains(np.asarray(rotations), rot):
            rotations.append(rot)
            offsets.append(off)
    axis = point = None
    if len(continuous) > 1:
        raise InputError("more than one continuous axis (a sphere) is not supported; declare one")
    if continuous:
        item = continuous[0]
        if not isinstance(item, Mapping) or "axis" not in item:
            raise InputError('symmetries_continuous[0] is {"axis": [ax, ay, az], "offset": [x, y, z] in mm}')
        axis = _axis_of(",".join(str(float(v)) for v in np.ravel(item["axis"])))
        try:
            point = np.asarray(item.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3) / 1000.0
        except (TypeError, ValueError):
            raise InputError("symmetries_continuous[0].offset is three numbers, millimetres") from None
        off_axis = float(np.linalg.norm(c - point - float((c - point) @ axis) * axis))
        if off_axis > allowed:
            raise InputError(
                f"the declared axis passes {1000 * off_axis:.1f} mm from the part's centroid: an axis "
                "of revolution passes through it (its offset is in millimetres, model frame)"
            )
        for i, rot in enumerate(rotations[1:], start=1):
            if abs(abs(float(axis @ rot @ axis)) - 1.0) > 1e-3:
                raise InputError(
                    f"symmetries_discrete[{i - 1}] does not map the continuous axis onto itself; "
                    "with an axis, list only the half turns across it"
                )
    rot_all = _declaredclosure(rotations[1:])
    # The offsets that keep the centroid exactly (the declared ones do within the check above),
    # also for the products the closure adds.
    return SymmetryGroup(rot_all, c - rot_all @ c, axis, None if point is None else point, "declared")
