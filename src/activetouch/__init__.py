"""activetouch: active tactile pose estimation with the TIQF filter.

A robot touches a known object a few times; :func:`estimate_pose` (a bank of
hypotheses scored by the sensor's ray likelihood, with a prior and missed rays) or
the paper's TIQF, :func:`register_to_model`, estimates the object's pose from the
contacts, and the next-best-touch planner chooses each next touch so that it
teaches the most.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from ._accel import PerformanceWarning, acceleration
from .divergence import register_criterion
from .errors import (
    ActiveTouchError,
    BackendError,
    CovarianceWarning,
    DataError,
    InputError,
    MeshError,
    NumericalError,
    ObservabilityError,
    PlanningError,
    UnitsWarning,
)
from .hypotheses import (
    HypothesesOptions,
    HypothesisFilter,
    PoseBelief,
    PosePrior,
    RayFallbackWarning,
    Touches,
    estimate_pose,
    make_touches,
)
from .model import ObjectModel
from .planner import Candidates, NextBestTouch, Proposal, RandomTouch, make_planner
from .pose import Pose
from .raycast import RayHits
from .session import TouchSession
from .tiqf import RegistrationResult, TIQFOptions, TouchFilter, register, register_to_model

try:
    __version__ = version("activetouch")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "ActiveTouchError",
    "BackendError",
    "Candidates",
    "CovarianceWarning",
    "DataError",
    "HypothesesOptions",
    "HypothesisFilter",
    "InputError",
    "MeshError",
    "NextBestTouch",
    "NumericalError",
    "ObjectModel",
    "ObservabilityError",
    "PerformanceWarning",
    "PlanningError",
    "Pose",
    "PoseBelief",
    "PosePrior",
    "Proposal",
    "RandomTouch",
    "RayFallbackWarning",
    "RayHits",
    "RegistrationResult",
    "TIQFOptions",
    "TouchFilter",
    "TouchSession",
    "Touches",
    "UnitsWarning",
    "__version__",
    "acceleration",
    "estimate_pose",
    "make_planner",
    "make_touches",
    "register",
    "register_criterion",
    "register_to_model",
]
