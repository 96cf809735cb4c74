"""Small linear algebra shared by every layer."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["symmetrize"]

FloatArray = NDArray[np.float64]


def symmetrize(m: NDArray[Any]) -> FloatArray:
    """``(m + m^T) / 2`` over the last two axes.

    Covariances and informations are symmetric in exact arithmetic; inverses and
    products leave round-off asymmetry that Cholesky factors and ``eigh`` reject or
    misread, so the code symmetrizes after them.
    """
    return np.asarray(0.5 * (m + np.swapaxes(m, -1, -2)), dtype=np.float64)
