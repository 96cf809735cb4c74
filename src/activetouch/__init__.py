"""activetouch: active tactile pose estimation with the TIQF filter.

A robot touches a known object a few times; :func:`estimate_pose` (a bank of
hypotheses scored by the sensor's ray likelihood, with a prior and missed rays) or
the paper's TIQF, :func:`register_to_model`, estimates the object's pose from the
contacts, and the next-best-touch planner chooses each next touch so that it
teaches the most.
"""

from __future__ import annotations

from importlib import metadata as _metadata

from ._jit import acceleration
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
    RayFallbackWarning,
    TableContactWarning,
    UnitsWarning,
)
from .estimation.bank_options import HypothesesOptions
from .estimation.evidence import Touches, make_touches
from .estimation.hypotheses import HypothesisFilter, PoseBelief, estimate_pose
from .estimation.library import LibraryBelief
from .estimation.prior import PosePrior, Prior, RestingPrior, UnknownOrientationPrior
from .estimation.tiqf import RegistrationResult, TIQFOptions, TouchFilter, register, register_to_model
from .geometry.plane import SupportPlane
from .geometry.pose import Pose
from .objects.model import ObjectModel
from .objects.raycast import RayHits
from .planning.candidates import Candidates, CandidateSampler
from .planning.criteria import register_criterion
from .planning.options import PlannerOptions, SamplerOptions
from .planning.planner import NextBestTouch, RandomTouch, make_planner
from .planning.proposal import Proposal
from .sensors.simulated import SimulatedSensor
from .session import LibrarySession, TouchSession, open_session
from .spec import SessionSpec

try:
    __version__ = _metadata.version("activetouch")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "ActiveTouchError",
    "BackendError",
    "CandidateSampler",
    "Candidates",
    "CovarianceWarning",
    "DataError",
    "HypothesesOptions",
    "HypothesisFilter",
    "InputError",
    "LibraryBelief",
    "LibrarySession",
    "MeshError",
    "NextBestTouch",
    "NumericalError",
    "ObjectModel",
    "ObservabilityError",
    "PlannerOptions",
    "PlanningError",
    "Pose",
    "PoseBelief",
    "PosePrior",
    "Prior",
    "Proposal",
    "RandomTouch",
    "RayFallbackWarning",
    "RayHits",
    "RegistrationResult",
    "RestingPrior",
    "SamplerOptions",
    "SessionSpec",
    "SimulatedSensor",
    "SupportPlane",
    "TIQFOptions",
    "TableContactWarning",
    "TouchFilter",
    "TouchSession",
    "Touches",
    "UnitsWarning",
    "UnknownOrientationPrior",
    "__version__",
    "acceleration",
    "estimate_pose",
    "make_planner",
    "make_touches",
    "open_session",
    "register",
    "register_criterion",
    "register_to_model",
]


def __dir__() -> list[str]:
    # The public API only: not the submodules that importing them binds here, nor helpers.
    return list(__all__)
