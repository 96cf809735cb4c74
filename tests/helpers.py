"""Helpers shared by the tests: imported from here, never from another test module.

Bit-for-bit data (saved rows, a saved session's estimate) depends on the machine's
floating-point paths: NumPy picks its SIMD kernels (AVX-512 or AVX2) at run time, and
their last bits differ, so a long episode drifts into other choices. The data saved
first came from a machine with AVX-512; ``data/avx2/`` holds the same data written, by
the same code, on one without it (an AMD EPYC, NumPy 2.4). :func:`saved_data` picks
the copy of this machine's arithmetic; the comparison itself stays exact.
"""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"


def arithmetic() -> str:
    """The floating-point path NumPy takes here: ``"avx512"`` or ``"avx2"`` (or ``"other"``)."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    if features.get("AVX512F") and features.get("AVX512_SKX"):
        return "avx512"
    return "avx2" if features.get("AVX2") and features.get("FMA3") else "other"


def saved_data(relative: str) -> Path:
    """``data/<relative>`` as written on this machine's arithmetic (``data/avx2/`` without AVX-512)."""
    own = DATA / arithmetic() / relative
    return own if own.exists() else DATA / relative
