"""Rotations spread evenly over SO(3), for a search that knows nothing about the orientation.

A set of independent uniform draws leaves holes and clumps: with 2,048 of them the
largest gap on SO(3) is about twice that of an even set of the same size. The
super-Fibonacci spirals of Alexa (2022, "Super-Fibonacci Spirals: Fast,
Low-Discrepancy Sampling of SO(3)") place ``n`` unit quaternions so that every
region of SO(3) holds a share of them close to its share of the volume, in
closed form and in O(n).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .._validation import as_positive_int
from .quaternion import matrix_from_quaternion, multiply

__all__ = ["super_fibonacci", "uniform_rotations"]

FloatArray = NDArray[np.float64]

# Alexa (2022), eq. (13): phi = sqrt(2) and psi, the real root of psi^4 = psi + 4, are
# the two irrationals whose spirals interleave the least.
_PHI = math.sqrt(2.0)
_PSI = 1.533751168755204288118041


def super_fibonacci(count: int) -> FloatArray:
    """``count`` unit quaternions ``(w, x, y, z)`` spread evenly over SO(3), shape (count, 4).

    Alexa (2022), algorithm 1: for ``s = i + 1/2``, ``r = sqrt(s / n)``,
    ``R = sqrt(1 - s / n)``, ``alpha = 2 pi s / phi``, ``beta = 2 pi s / psi``, the
    quaternion ``(r sin alpha, r cos alpha, R sin beta, R cos beta)``. The order of
    the components does not matter for uniformity; the set is deterministic.
    """
    n = as_positive_int(count, "count")
    s = np.arange(n) + 0.5
    r = np.sqrt(s / n)
    big_r = np.sqrt(1.0 - s / n)
    alpha = 2.0 * math.pi * s / _PHI
    beta = 2.0 * math.pi * s / _PSI
    q = np.stack([r * np.sin(alpha), r * np.cos(alpha), big_r * np.sin(beta), big_r * np.cos(beta)], axis=1)
    return np.asarray(q, dtype=np.float64)


def uniform_rotations(rng: np.random.Generator, count: int) -> FloatArray:
    """An even set of ``count`` rotation matrices (count, 3, 3), turned by one uniform random rotation.

    The super-Fibonacci set, multiplied on the left by a rotation drawn uniformly
    (a normalised 4-D standard normal): every rotation of the set is then
    uniformly distributed, while the set keeps its even spacing. Two calls with
    different generators give two different, equally even sets.
    """
    offset = rng.standard_normal(4)
    offset /= np.linalg.norm(offset)
    q = multiply(offset[None], super_fibonacci(count))
    return matrix_from_quaternion(q)
