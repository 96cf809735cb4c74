"""The one place numba is configured: every compiled kernel is ``@jit``.

numba is a required dependency; compiled code is cached on disk, so only the first
run on a machine compiles (about 30 s).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

__all__ = ["acceleration", "jit", "jit_inline"]

F = TypeVar("F", bound=Callable[..., Any])


def jit(fn: F) -> F:
    """Compile ``fn`` in nopython mode, cached on disk, releasing the GIL."""
    return cast(F, numba.njit(cache=True, nogil=True)(fn))


def jit_inline(fn: F) -> F:
    """:func:`jit`, inlined into its compiled callers: a small helper called in an inner loop,
    whose arrays would otherwise be reference-counted on every call."""
    return cast(F, numba.njit(cache=True, nogil=True, inline="always")(fn))


def acceleration() -> str:
    """Which compiler runs the kernels, ``"numba X.Y"``."""
    return f"numba {numba.__version__}"
