"""Planning: candidate rays, the one-step look-ahead on a belief, criteria, hit weighting, the floor."""

from __future__ import annotations

from .criteria import CRITERIA, get_criterion, register_criterion
from .floor import cramer_rao, floor_rms
from .planner import Candidates, NextBestTouch, Proposal, RandomTouch, make_planner

__all__ = [
    "CRITERIA",
    "Candidates",
    "NextBestTouch",
    "Proposal",
    "RandomTouch",
    "cramer_rao",
    "floor_rms",
    "get_criterion",
    "make_planner",
    "register_criterion",
]
