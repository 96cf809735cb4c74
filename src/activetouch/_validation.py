"""Boundary checks shared by the public functions.

Messages name the argument, what was received and what was expected, so that a
user can fix the call without reading the source.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]
T = TypeVar("T")


def _describe(value: Any) -> str:
    arr = np.asarray(value) if not isinstance(value, np.ndarray) else value
    return f"an array of shape {arr.shape} and dtype {arr.dtype}"


def as_float_array(value: Any, name: str) -> FloatArray:
    """Convert ``value`` to a float64 array or raise :class:`InputError`.

    Numbers only: a string (``"0.3"``), a ``None`` (JSON's ``null``) or a boolean among
    the values is refused, naming it, where NumPy would convert it silently (or to NaN).
    """
    if not (isinstance(value, np.ndarray) and value.dtype.kind in "fiu"):
        raw = np.asarray(value, dtype=object) if isinstance(value, (list, tuple, str)) else None
        if raw is not None:
            for item in raw.ravel() if raw.ndim else [raw.item()]:
                if isinstance(item, (str, bool, np.bool_)) or item is None:
                    kind = "null" if item is None else f"the {type(item).__name__} {item!r}"
                    raise InputError(f"{name} must be numeric; it holds {kind}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be numeric; received {type(value).__name__}: {exc}") from None
    return arr


def check_finite(arr: FloatArray, name: str) -> None:
    """Raise :class:`InputError` if ``arr`` holds NaN or infinity."""
    # A pose's few numbers are checked in Python: NumPy's reductions cost microseconds each.
    small = arr.size <= 16
    finite = all(map(math.isfinite, arr.ravel().tolist())) if small else bool(np.all(np.isfinite(arr)))
    if not finite:
        bad = np.argwhere(~np.isfinite(arr))
        first = tuple(int(i) for i in bad[0])
        raise InputError(
            f"{name} contains {len(bad)} non-finite value(s) (NaN or inf), first at index "
            f"{first}: {float(arr[first])}; expected finite numbers"
        )


def as_points(value: Any, name: str, *, min_points: int = 0) -> FloatArray:
    """Validate an ``(n, 3)`` array of finite points with at least ``min_points`` rows."""
    arr = as_float_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (n, 3); received {_describe(arr)}")
    check_finite(arr, name)
    if arr.shape[0] < min_points:
        raise InputError(f"{name} must hold at least {min_points} points; received {arr.shape[0]}")
    return arr


def as_vector(value: Any, name: str, size: int) -> FloatArray:
    """Validate a finite vector of shape ``(size,)``."""
    arr = as_float_array(value, name)
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},); received {_describe(arr)}")
    check_finite(arr, name)
    return arr


#: Coordinates beyond this (metres) are no robot's workspace: a unit or parsing error.
MAX_COORDINATE = 1e4


def check_magnitude(arr: FloatArray, name: str) -> None:
    """Raise :class:`InputError` for coordinates beyond :data:`MAX_COORDINATE` metres."""
    if arr.size and float(np.max(np.abs(arr))) > MAX_COORDINATE:
        raise InputError(
            f"{name} holds a coordinate of {float(np.max(np.abs(arr))):.3g} m, beyond any workspace "
            f"({MAX_COORDINATE:g} m): check the units and the parsing"
        )


def as_positive(value: Any, name: str) -> float:
    """Validate a finite, strictly positive scalar."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive number; received {value!r}") from None
    if not np.isfinite(number) or number <= 0:
        raise InputError(f"{name} must be a finite positive number; received {value!r}")
    return number


#: Largest contact noise s.d. accepted, metres: a touch sensor 5 cm off is no sensor (and a
#: noise given in millimetres is 1000 times too large).
MAX_NOISE = 0.05
#: Largest spread (s.d. or half extent) of a prior's position accepted, metres: beyond any
#: workspace a robot touches in (and a spread in millimetres is 1000 times too large).
MAX_SPREAD = 2.0


def as_noise(value: Any, name: str = "noise") -> float:
    """A contact's noise s.d.: a positive number of metres, at most :data:`MAX_NOISE`."""
    number = as_positive(value, name)
    if number > MAX_NOISE:
        raise InputError(
            f"{name} is a standard deviation in metres, at most {MAX_NOISE:g}; received {value!r} "
            "(millimetres? 2 mm is 0.002)"
        )
    return number


def check_spread(values: FloatArray, name: str) -> None:
    """Raise :class:`InputError` for a prior's position spread beyond :data:`MAX_SPREAD` metres."""
    largest = float(np.max(values))
    if largest > MAX_SPREAD:
        raise InputError(
            f"{name} is in metres, at most {MAX_SPREAD:g}; received {largest:g} (millimetres? 20 mm is 0.02)"
        )


#: Farthest a plane or position may lie from the world origin, metres: beyond any workspace a
#: robot touches in (and a table's height in millimetres is 1000 times too far).
MAX_REACH = 10.0


def check_reach(value: float, name: str) -> None:
    """Raise :class:`InputError` for a position or offset beyond :data:`MAX_REACH` metres."""
    if abs(value) > MAX_REACH:
        raise InputError(
            f"{name} is in metres, at most {MAX_REACH:g} from the origin; received {value:g} "
            "(millimetres? a table 0.7 m high is 0.7)"
        )


#: Largest fingertip radius accepted, metres: a ball larger than this is not a fingertip
#: (and is most likely a radius given in millimetres).
MAX_PROBE_RADIUS = 0.05


def check_threshold(value: Any, name: str = "threshold") -> float:
    """A confidence to stop at: a number in (0, 1], as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name} must be a confidence in (0, 1]; received {_describe(value)}")
    out = float(value)
    if not 0.0 < out <= 1.0:
        raise InputError(f"{name} must be a confidence in (0, 1]; received {out:g}")
    return out


def check_probe_radius(value: Any) -> float:
    """Validate a probe radius: metres, ``0 <= r <= MAX_PROBE_RADIUS``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"probe_radius must be a number of metres; received {value!r}") from None
    if isinstance(value, bool) or not np.isfinite(number) or number < 0:
        raise InputError(f"probe_radius must be a non-negative number of metres; received {value!r}")
    if number > MAX_PROBE_RADIUS:
        raise InputError(
            f"probe_radius must be at most {MAX_PROBE_RADIUS:g} m; received {value!r} "
            "(in millimetres? 5 mm is 0.005)"
        )
    return number


def as_positive_int(value: Any, name: str, *, minimum: int = 1) -> int:
    """Validate an integer of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be an integer >= {minimum}; received {value!r}")
    if value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}; received {value!r}")
    return int(value)


def check_choice(value: Any, name: str, choices: tuple[str, ...]) -> str:
    """Validate that ``value`` is one of ``choices``."""
    if value not in choices:
        raise InputError(f"{name} must be one of {', '.join(map(repr, choices))}; received {value!r}")
    return str(value)


#: Names that were options once and are now given once, elsewhere: what to do instead.
_GIVEN_ELSEWHERE = {
    "probe_radius": "the fingertip's radius is given once, as the session's or the sweep's "
    "probe_radius (--probe-radius)",
    "noise": "the contact noise is the session's default_noise (--noise), or the sweep's noise",
    "tiqf_options": "the planner looks ahead with the estimator's own tiqf_options",
    "hypotheses_options": "the planner looks ahead with the estimator's own hypotheses_options",
    "support_plane": "the table is the prior's (a resting prior, --table)",
}


def build_options(cls: type[T], base: T | None, overrides: dict[str, Any], what: str) -> T:
    """A frozen options dataclass from an optional base and keyword overrides.

    Unknown names raise :class:`InputError` listing the known ones.
    """
    start = base if base is not None else cls()
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(overrides) - known)
    for name in unknown:
        if name in _GIVEN_ELSEWHERE:
            raise InputError(f"{name} is not a {what} option: {_GIVEN_ELSEWHERE[name]}")
    if unknown:
        raise InputError(
            f"unknown {what} option(s) {', '.join(unknown)}; known options: {', '.join(sorted(known))}"
        )
    return replace(start, **overrides) if overrides else start  # type: ignore[type-var]


def check_seed(seed: Any) -> int:
    """Validate a seed: a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer; received {seed!r}")
    return int(seed)
