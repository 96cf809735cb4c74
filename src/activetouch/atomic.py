"""Writes that a crash cannot leave half done: one fsynced append, or a temporary file renamed."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["append_bytes", "append_text", "replace_bytes", "replace_text"]


def append_text(path: Path, text: str) -> None:
    """Append ``text`` with one write and fsync, so a completed call is on disk whole."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def replace_text(path: Path, text: str) -> None:
    """Write ``path`` atomically (temporary file, fsync, rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def append_bytes(path: Path, data: bytes) -> None:
    """:func:`append_text` for bytes."""
    with path.open("ab") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


def replace_bytes(path: Path, data: bytes) -> None:
    """:func:`replace_text` for bytes."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
