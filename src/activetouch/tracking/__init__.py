"""Tracking: the one place where an object's evidence, its estimator and its planner meet.

:class:`Tracker` for one object, :class:`LibraryTracker` for a library of them. The
session, the simulated episode and identification all drive these.
"""

from __future__ import annotations

from .library import LibraryTracker
from .tracker import Estimate, Tracker

__all__ = ["Estimate", "LibraryTracker", "Tracker"]
