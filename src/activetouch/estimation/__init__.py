"""Estimation: the paper's TIQF, and the ``hypotheses`` bank with its prior, evidence and likelihood."""

from __future__ import annotations

from .bank_options import HypothesesOptions
from .estimators import ESTIMATORS
from .evidence import Touches, make_touches
from .hypotheses import HypothesisFilter, PoseBelief, estimate_pose
from .information import contact_information, information_rows
from .library import LibraryBelief
from .prior import PosePrior, Prior, RestingPrior, UnknownOrientationPrior
from .tiqf import RegistrationResult, TIQFOptions, TouchFilter, register, register_to_model

__all__ = [
    "ESTIMATORS",
    "HypothesesOptions",
    "HypothesisFilter",
    "LibraryBelief",
    "PoseBelief",
    "PosePrior",
    "Prior",
    "RegistrationResult",
    "RestingPrior",
    "TIQFOptions",
    "TouchFilter",
    "Touches",
    "UnknownOrientationPrior",
    "contact_information",
    "estimate_pose",
    "information_rows",
    "make_touches",
    "register",
    "register_to_model",
]
