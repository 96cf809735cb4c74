"""Noise models of what a sensor measures: a normal turned outward and perturbed."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["noisy_normal"]

FloatArray = NDArray[np.float64]


def noisy_normal(
    normal: FloatArray, direction: FloatArray, sd: float, rng: np.random.Generator
) -> FloatArray:
    """A measured normal: ``normal`` turned outward (against the unit ray ``direction``), plus
    Gaussian noise of ``sd`` per axis, renormalised (for small ``sd``, about ``sd`` radians per
    tangent axis, as the von Mises-Fisher with ``κ = 1 / sd²``); kept outward."""
    n = -normal if float(normal @ direction) > 0 else normal
    noisy = n + rng.normal(scale=sd, size=3)
    noisy /= np.linalg.norm(noisy)
    along = float(noisy @ direction)
    if along > 0:  # noise past the tangent plane: a sensor reports an outward normal
        noisy = noisy - (along + 1e-9) * direction
        noisy /= np.linalg.norm(noisy)
    return np.asarray(noisy, dtype=np.float64)
