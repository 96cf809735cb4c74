"""The next touch over a library of objects: ``mi`` on every object's modes, or the best object's."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .._validation import as_positive_int
from ..errors import InputError
from ..estimation.information import ContactNormals
from ..estimation.library import LibraryBelief
from ..estimation.prior import Prior
from .mixture import MixtureLookahead, MixtureModel, mixture_choice
from .models import without_outliers
from .planner import NextBestTouch
from .proposal import PHASES, Proposal

__all__ = ["LibraryPlanner"]


class LibraryPlanner:
    """Chooses the next touch on the belief over (object, pose) of a library of models.

    ``mi`` scores the mixture of every object's modes, weighted by the object's
    probability times the mode's weight, so it tells objects apart as it tells modes
    apart; its candidates are drawn at the most probable object's estimate
    (``n_candidates``) and ``object_candidates`` more at the other objects' and modes'
    poses (shared evenly). Every other policy plans on the most probable object's
    belief with that object's planner.

    Parameters
    ----------
    planners : sequence of NextBestTouch or RandomTouch
        One per model, in the library's order, all of one policy.
    min_probability : float
        Objects less probable than this are left out of ``mi``'s mixture.
    object_candidates : int
        Candidates drawn at the other objects' and modes' poses: another object may
        stand elsewhere, where no ray drawn at the estimate goes (the identification
        sweep of ``docs/twins.md`` ran with 100).
    """

    def __init__(self, planners: Any, min_probability: float = 1e-3, object_candidates: int = 100) -> None:
        self.planners = tuple(planners)
        if not self.planners or len({type(p) for p in self.planners}) != 1:
            raise InputError("a library planner needs one planner per model, all of one kind")
        self.criterion = self.planners[0].criterion
        self.min_probability = float(min_probability)
        self.object_candidates = as_positive_int(object_candidates, "object_candidates", minimum=0)

    def propose(
        self,
        belief: LibraryBelief,
        contacts: Any,
        rng: np.random.Generator,
        *,
        prior: Prior | None = None,
        normals: ContactNormals | None = None,
    ) -> Proposal:
        """The next touch (arguments as :meth:`NextBestTouch.propose`, on a :class:`LibraryBelief`)."""
        best = belief.best
        planner = self.planners[best]
        if not isinstance(planner.scoring, MixtureModel):
            return planner.propose(belief.estimate, contacts, rng, prior=prior, normals=normals)
        assert isinstance(planner, NextBestTouch)
        _, points = planner.prepared(belief.estimate, contacts, rng, prior)
        assert prior is not None
        kept = [k for k in range(len(belief.names)) if belief.probabilities[k] >= self.min_probability]
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = planner.sampler.draw(belief.estimate.pose, rng, timings)
        # The other objects' and modes' poses, where the rays that tell them apart are.
        poses = [m.pose for m in belief.estimate.modes[1:]]
        poses += [m.pose for k in kept if k != best for m in belief.beliefs[k].modes]
        cands = planner.with_candidates_at(
            belief.estimate.pose, cands, poses, rng, timings, count=self.object_candidates
        )
        start = time.perf_counter()
        looks, own = [], []
        for k in kept:
            estimate_k = belief.beliefs[k]
            points_k, normals_k = without_outliers(estimate_k, points, normals)
            mixture = self.planners[k].scoring
            assert isinstance(mixture, MixtureModel)
            looks.append(
                mixture.lookahead(estimate_k, points_k, prior, cands, normals_k, drawn_at_estimate=False)
            )
            own.append((mixture, estimate_k))
        look = MixtureLookahead.joined(looks, belief.probabilities[kept] / belief.probabilities[kept].sum())
        choice = mixture_choice(
            look,
            lambda short: np.concatenate(
                [mixture.hit_probabilities(estimate_k, cands, short) for mixture, estimate_k in own], axis=1
            ),
            planner.hit_rule,
            timings,
            start,
        )
        decision = planner.decision(belief.estimate, points, prior, cands, normals, (), timings)
        return planner.proposal(decision, choice)
