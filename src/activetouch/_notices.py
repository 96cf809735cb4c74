"""Warnings that a caller on another channel can collect: the service returns them in its reply.

:func:`warn` is :func:`warnings.warn`, and also appends ``"Category: message"`` to the
list of the innermost :func:`collected` block open in the same thread. Thread-local, so
that requests served at once in several threads each get their own (the ``warnings``
module's own capture is process-wide).
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["collected", "repeat", "warn"]

_local = threading.local()


def warn(message: str, category: type[Warning], stacklevel: int = 2) -> None:
    """Warn as :func:`warnings.warn` does, and note it for an open :func:`collected` block."""
    warnings.warn(message, category, stacklevel=stacklevel + 1)
    notes = getattr(_local, "notes", None)
    if notes is not None:
        notes.append(f"{category.__name__}: {message}")


@contextmanager
def collected() -> Iterator[list[str]]:
    """The warnings :func:`warn` gives in this thread inside the block, in order."""
    previous = getattr(_local, "notes", None)
    _local.notes = []
    try:
        yield _local.notes
    finally:
        _local.notes = previous


def repeat(notes: list[str]) -> None:
    """Note warnings already given (``"Category: message"``) for the open :func:`collected` block,
    without warning again: what loading a shared model said, for every session that uses it."""
    current = getattr(_local, "notes", None)
    if current is not None:
        current.extend(notes)
