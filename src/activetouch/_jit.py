"""The one place numba is configured: every compiled kernel is ``@jit``.

numba is a required dependency; compiled code is cached on disk, so only the first
run on a machine compiles (about 30 s).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

__all__ = ["acceleration", "jit"]

F = TypeVar("F", bound=Callable[..., Any])


def jit(fn: F) -> F:
    """Compile ``fn`` in nopython mode, cached on disk, releasing the GIL."""
    return cast(F, numba.njit(cache=True, nogil=True)(fn))


def acceleration() -> str:
    """Which compiler runs the kernels, ``"numba X.Y"``."""
    return f"numba {numba.__version__}"
