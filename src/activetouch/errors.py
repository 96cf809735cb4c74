"""Exceptions raised by activetouch.

Every error the package raises on purpose derives from :class:`ActiveTouchError`, so
a caller (or the command-line interface) can catch them all with one clause. Input
errors also derive from :class:`ValueError` for code that already expects it.
"""

from __future__ import annotations

__all__ = [
    "ActiveTouchError",
    "BackendError",
    "CovarianceWarning",
    "DataError",
    "InputError",
    "MeshError",
    "NumericalError",
    "ObservabilityError",
    "PlanningError",
    "RayFallbackWarning",
    "SymmetryWarning",
    "UnitsWarning",
]


class ActiveTouchError(Exception):
    """Base class of every error raised by activetouch."""


class InputError(ActiveTouchError, ValueError):
    """An argument has the wrong shape, type or value."""


class ObservabilityError(InputError):
    """The data cannot determine the pose (too few, identical or collinear points)."""


class MeshError(InputError):
    """A mesh is empty, not made of triangles, or cannot be read."""


class DataError(ActiveTouchError):
    """A data file is missing, corrupted, or could not be downloaded."""


class BackendError(ActiveTouchError, ImportError):
    """An optional dependency needed for the requested feature is not installed."""


class PlanningError(ActiveTouchError):
    """No valid touch can be proposed (no candidate ray hits the object)."""


class NumericalError(ActiveTouchError, ArithmeticError):
    """A computation produced a non-finite result or lost its numerical meaning."""


class UnitsWarning(UserWarning):
    """A mesh's size is implausible for an object a robot touches: probably not in metres."""


class CovarianceWarning(UserWarning):
    """A filter covariance lost its meaning (inflated by the normalisation)."""


class RayFallbackWarning(UserWarning):
    """Some contacts came without their executed ray; they are scored point-to-plane."""


class SymmetryWarning(UserWarning):
    """A symmetry group that could not be detected or used in full (a sphere, turns that do not close)."""


class TableContactWarning(UserWarning):
    """A contact on the support plane, not the object: recorded as a miss of the object."""
