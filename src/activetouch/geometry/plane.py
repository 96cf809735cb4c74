"""A support plane: the table an object rests on, ``{x : n · x = offset}``, the object above it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, check_finite, check_reach
from ..errors import InputError

__all__ = ["SupportPlane"]

FloatArray = NDArray[np.float64]

#: A contact this many noise s.d. or fewer above the table (a ball's centre: above its
#: radius) is a touch of the table: the ray went past the object.
TABLE_BAND = 3.0


@dataclass(frozen=True, eq=False)
class SupportPlane:
    """A plane in the world frame that the object rests on.

    Attributes
    ----------
    normal : ndarray, shape (3,)
        Unit normal, pointing up: away from the table, to the side the object is on.
    offset : float
        ``n · x`` of the plane's points, metres: the plane ``z = 0.7`` is
        ``normal (0, 0, 1)``, ``offset 0.7``.
    """

    normal: FloatArray
    offset: float

    def __init__(self, normal: Any, offset: Any) -> None:
        n = as_float_array(normal, "the support plane's normal")
        if n.shape != (3,):
            raise InputError(f"the support plane's normal must have shape (3,); received shape {n.shape}")
        check_finite(n, "the support plane's normal")
        length = float(np.linalg.norm(n))
        if length < 1e-9:
            raise InputError("the support plane's normal must be a non-zero 3-vector")
        try:
            h = float(offset)
        except (TypeError, ValueError):
            raise InputError(f"the support plane's offset must be metres; received {offset!r}") from None
        if not math.isfinite(h):
            raise InputError(f"the support plane's offset must be finite metres; received {offset!r}")
        check_reach(h / length, "the support plane's offset")
        object.__setattr__(self, "normal", n / length)
        object.__setattr__(self, "offset", h / length)

    def height(self, points: FloatArray) -> FloatArray:
        """Signed heights (m) of world points ``(n, 3)`` above the plane (negative below it)."""
        return np.asarray(points @ self.normal - self.offset, dtype=np.float64)

    def ray_distance(self, origins: FloatArray, directions: FloatArray, clearance: float = 0.0) -> FloatArray:
        """How far along rays ``(n, 3)`` (unit directions) a point reaches ``clearance`` m above the
        plane, coming down to it: a ball of that radius touching the table. ``inf`` for a ray
        that never comes down to it; 0 for one that starts below it."""
        above = self.height(origins) - clearance
        rate = directions @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            travel = np.where(rate < 0, above / -rate, np.inf)
        return np.asarray(np.where(above <= 0, 0.0, travel), dtype=np.float64)

    def touches(
        self, points: FloatArray, probe_radius: float, noise: FloatArray | float
    ) -> NDArray[np.bool_]:
        """Whether contacts ``(n, 3)`` are on the table rather than the object: a point within three
        noise s.d. of the plane, a ball's centre within that of its radius above it."""
        return np.asarray(self.height(points) - probe_radius < TABLE_BAND * np.asarray(noise), dtype=bool)

    def frame(self) -> FloatArray:
        """A rotation (3, 3) whose third column is the normal: the plane's own axes in the world
        (for a horizontal plane, the world's own)."""
        n = self.normal
        # The world's x (or y, for a wall facing x) projected onto the plane: for z = h the
        # plane's axes are the world's.
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = helper - (helper @ n) * n
        x /= np.linalg.norm(x)
        return np.stack([x, np.cross(n, x), n], axis=1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``{"normal": [nx, ny, nz], "offset": h}``."""
        return {"normal": self.normal.tolist(), "offset": self.offset}

    @classmethod
    def from_dict(cls, data: Any) -> SupportPlane:
        """Inverse of :meth:`to_dict`, with a clear error for anything else."""
        if not isinstance(data, dict) or set(data) != {"normal", "offset"}:
            keys = sorted(data) if isinstance(data, dict) else type(data).__name__
            raise InputError(f"a support plane is {{normal, offset}}; received {keys}")
        return cls(data["normal"], data["offset"])
