"""The planner's answer: the chosen touch and everything weighed to choose it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .candidates import Candidates

__all__ = ["PHASES", "Proposal"]

FloatArray = NDArray[np.float64]
#: The phases of a decision, timed in :attr:`Proposal.timings`.
PHASES = ("sampling", "raycast", "lookahead", "scoring", "hits")


@dataclass(frozen=True)
class Proposal:
    """The chosen touch and everything that was weighed to choose it.

    Attributes
    ----------
    origin, direction : ndarray, shape (3,)
        The ray to execute, world frame; ``direction`` is a unit vector.
    predicted_contact : ndarray, shape (3,)
        Where the ray should touch if the estimate is right.
    score : float
        The criterion's value for this ray (0 for the random policy).
    index : int
        Index of the chosen ray in ``candidates``.
    criterion : str
        The criterion's name, or ``"random"``.
    candidates : Candidates
        Every valid candidate.
    scores : ndarray, shape (B,)
        Criterion value of every candidate.
    timings : dict of str to float
        Seconds spent in each phase: sampling, raycast, lookahead, scoring, hits.
    hit_probability : float or None
        Predicted probability that the ray touches the object, from poses drawn from
        the 6-D belief; ``None`` where no prior was given to weigh it with.
    choices : dict of str to int
        With ``compare=`` on the 6-D belief: the candidate each named criterion would
        have chosen among the same candidates, by the same rule.
    """

    origin: FloatArray
    direction: FloatArray
    predicted_contact: FloatArray
    score: float
    index: int
    criterion: str
    candidates: Candidates = field(repr=False)
    scores: FloatArray = field(repr=False)
    timings: dict[str, float] = field(default_factory=dict)
    hit_probability: float | None = None
    choices: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The touch to execute as JSON: what ``next-touch --json`` and the service print.

        Keys: ``origin``, ``direction`` (world frame, m; unit), ``predicted_contact``
        (m), ``score`` (the criterion's value), ``criterion``, ``hit_probability``
        (``null`` where it was not weighed) and ``candidates`` (how many were weighed).
        """
        return {
            "origin": self.origin.tolist(),
            "direction": self.direction.tolist(),
            "predicted_contact": self.predicted_contact.tolist(),
            "score": self.score,
            "criterion": self.criterion,
            "hit_probability": self.hit_probability,
            "candidates": len(self.candidates),
        }
