"""Planning: candidate rays, the one-step look-ahead on a belief, criteria, hit weighting, the floor."""

from __future__ import annotations

from .candidates import Candidates, CandidateSampler
from .criteria import CRITERIA, get_criterion, register_criterion
from .floor import cramer_rao, floor_rms
from .library import LibraryPlanner
from .options import PlannerOptions, SamplerOptions
from .planner import NextBestTouch, RandomTouch, make_planner
from .proposal import Proposal

__all__ = [
    "CRITERIA",
    "CandidateSampler",
    "Candidates",
    "LibraryPlanner",
    "NextBestTouch",
    "PlannerOptions",
    "Proposal",
    "RandomTouch",
    "SamplerOptions",
    "cramer_rao",
    "floor_rms",
    "get_criterion",
    "make_planner",
    "register_criterion",
]
