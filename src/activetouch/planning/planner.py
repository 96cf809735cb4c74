"""Next-best touch: candidate rays, a batched one-step look-ahead on a belief, a criterion, hit weighting.

:class:`NextBestTouch` draws candidates (:class:`~.candidates.CandidateSampler`),
predicts what each candidate's contact would do to the belief
(:mod:`~activetouch.planning.beliefs`), ranks the candidates by how far that
posterior moves from the prior (:mod:`~activetouch.planning.criteria`) and, on the
6-D belief, weighs them by their chance of touching the object
(:class:`~.hits.HitRule`). :class:`RandomTouch`, the baseline, is a sibling built on
the same sampler: a uniformly random candidate.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_points
from ..errors import InputError
from ..estimation.hypotheses import HypothesesOptions, PoseBelief
from ..estimation.information import contact_information
from ..estimation.prior import PosePrior
from ..estimation.tiqf import RegistrationResult, TIQFOptions
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .beliefs import BELIEFS, Lookahead, PoseBelief6D, PoseLookahead, TIQFBelief
from .candidates import Candidates, CandidateSampler
from .criteria import CRITERIA, get_criterion
from .hits import HitCache, HitRule, hit_probability, sampling_covariance
from .mixture import RANKING_NODES, MixtureBelief

#: The criterion of the mixture belief: the mutual information of the outcome and the pose.
MIXTURE_CRITERION = "mi"
#: The criterion a session uses unless told otherwise, in Python, the CLI and the service.
#: D-optimal: on the 6-D belief KL, Rényi and Bhattacharyya rank every candidate as it
#: does (a rank-1 update; docs/planning.md), it has the cheapest closed form, and its
#: score reads directly as the information gained, in nats.
DEFAULT_CRITERION = "dopt"

__all__ = [
    "DEFAULT_CRITERION",
    "MIXTURE_CRITERION",
    "PHASES",
    "NextBestTouch",
    "Proposal",
    "RandomTouch",
    "make_planner",
    "policy_names",
]

FloatArray = NDArray[np.float64]
PHASES = ("sampling", "raycast", "lookahead", "scoring", "hits")
#: Options that only a criterion uses; the random policy has no look-ahead of its own.
CRITERION_ONLY = ("tangent", "lookahead_iterations")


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


class _Planner:
    """What both planners share: the sampler, the 6-D belief (for hit weighting and ``compare``)."""

    def __init__(
        self,
        model: ObjectModel,
        n_candidates: int = 100,
        *,
        alpha: float = 0.3,
        margin: float = 0.005,
        forbidden_directions: Sequence[tuple[Any, float]] = (),
        workspace: tuple[Any, Any] | None = None,
        max_draws: int | None = None,
        max_incidence_deg: float | None = None,
        options: TIQFOptions | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        belief: str = "tiqf",
        noise: float = 0.005,
        hit_samples: int = 16,
        hit_shortlist: int = 32,
        min_hit_probability: float | None = 0.7,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        self.sampler = CandidateSampler(
            model,
            n_candidates,
            margin=margin,
            forbidden_directions=forbidden_directions,
            workspace=workspace,
            max_draws=max_draws,
            max_incidence_deg=max_incidence_deg,
        )
        self.model = model
        self.alpha = alpha
        self.options = options if options is not None else TIQFOptions()
        self.hypotheses_options = (
            hypotheses_options if hypotheses_options is not None else HypothesesOptions()
        )
        if belief not in (*BELIEFS, "mixture"):
            raise InputError(f"belief must be one of {', '.join(BELIEFS)}, mixture; received {belief!r}")
        self.belief = belief
        if not (isinstance(noise, (int, float)) and np.isfinite(noise) and noise > 0):
            raise InputError(f"noise must be a positive number of metres; received {noise!r}")
        self.noise = float(noise)
        self.pose_belief = PoseBelief6D(model, self.noise, self.hypotheses_options)
        self.hit_rule = HitRule(hit_samples, hit_shortlist, min_hit_probability)

    @property
    def n_candidates(self) -> int:
        """Valid candidate rays per decision."""
        return self.sampler.n_candidates

    def candidates(
        self, pose: Pose, rng: np.random.Generator, timings: dict[str, float] | None = None
    ) -> Candidates:
        """Draw rays until ``n_candidates`` hit the mesh at ``pose`` and obey the constraints."""
        return self.sampler.draw(pose, rng, timings)

    def _check(
        self, estimate: Any, contacts: Any, rng: np.random.Generator, prior: PosePrior | None
    ) -> FloatArray:
        if not isinstance(rng, np.random.Generator):
            raise InputError(
                "rng must be a numpy.random.Generator (np.random.default_rng(seed)); "
                f"received {type(rng).__name__}"
            )
        if prior is not None and not isinstance(prior, PosePrior):
            raise InputError(f"prior must be an activetouch.PosePrior; received {type(prior).__name__}")
        points = as_points(contacts, "contacts", min_points=1)
        if self.belief == "mixture":
            if not isinstance(estimate, PoseBelief):
                raise InputError(
                    "planning on the mixture of modes (mi) needs the hypotheses estimator's PoseBelief; "
                    f"received {type(estimate).__name__}"
                )
            if prior is None:
                raise InputError("planning on the mixture needs the pose prior: pass prior=PosePrior(...)")
            return points
        if self.belief == "6d":
            if not isinstance(estimate, (RegistrationResult, PoseBelief)):
                raise InputError(
                    "estimate must be an activetouch.PoseBelief or RegistrationResult; "
                    f"received {type(estimate).__name__}"
                )
            if prior is None:
                raise InputError("planning on the 6-D belief needs the pose prior: pass prior=PosePrior(...)")
            return points
        if not isinstance(estimate, RegistrationResult):
            raise InputError(
                f"estimate must be an activetouch.RegistrationResult; received {type(estimate).__name__}"
            )
        if points.shape != estimate.model_points.shape:
            raise InputError(
                f"contacts must be the {len(estimate.model_points)} points the estimate registered; "
                f"received {len(points)}"
            )
        return points

    def _chosen_hit(
        self,
        estimate: Any,
        points: FloatArray,
        prior: PosePrior,
        cands: Candidates,
        index: int,
        info: FloatArray | None,
    ) -> float:
        """The chosen ray's probability of touching the object under the 6-D belief."""
        pose = estimate.pose
        if info is None:
            info = contact_information(self.model, pose, points, self.noise, prior, self.hypotheses_options)
        chosen = slice(index, index + 1)
        cov = sampling_covariance(estimate, info)
        return float(
            hit_probability(
                self.model, pose, cov, cands.origins[chosen], cands.directions[chosen], self.hit_rule.samples
            )[0]
        )

    def _hits(self, estimate: Any, look: PoseLookahead, cands: Candidates) -> HitCache:
        cov = sampling_covariance(estimate, look.info)
        return HitCache(self.model, estimate.pose, cov, cands, self.hit_rule.samples)


class NextBestTouch(_Planner):
    """Chooses the touch whose predicted contact changes the pose belief the most.

    Parameters
    ----------
    model : ObjectModel
        The object.
    criterion : str
        A name in :data:`activetouch.planning.criteria.CRITERIA` (``"kl"``,
        ``"renyi"``, ``"fisher"``, ``"bhattacharyya"``, ``"wasserstein"``, ``"dopt"``,
        or one added with :func:`~activetouch.planning.criteria.register_criterion`).
    n_candidates : int
        Valid candidate rays to evaluate per decision.
    alpha : float
        Order of the Rényi divergence.
    margin, forbidden_directions, workspace, max_draws, max_incidence_deg
        Where candidates may come from: see :class:`~.candidates.CandidateSampler`.
    tangent, lookahead_iterations
        The TIQF belief's look-ahead: see :class:`~.beliefs.TIQFBelief`.
    options : TIQFOptions, optional
        Filter options (rho, pairing) for the TIQF look-ahead; as in the registration.
    hypotheses_options : HypothesesOptions, optional
        Likelihood options (``min_cos``, ``cost_cap``) of the 6-D belief's
        information, as in the estimator.
    belief : {"tiqf", "6d"}
        ``"tiqf"`` (the paper): the criterion compares TIQF 4x4 quaternion beliefs.
        ``"6d"``: it compares Gaussian beliefs on the 6-D pose perturbation
        (:class:`~.beliefs.PoseBelief6D`), and the best ``hit_shortlist`` candidates
        are weighed by their probability of touching the object
        (:class:`~.hits.HitRule`). Needs the ``prior`` argument of :meth:`propose`.
    noise : float
        Contact noise standard deviation σ (m) of the 6-D look-ahead.
    hit_samples, hit_shortlist, min_hit_probability
        The hit rule: see :class:`~.hits.HitRule`.
    """

    def __init__(
        self,
        model: ObjectModel,
        criterion: str = "kl",
        n_candidates: int = 100,
        *,
        alpha: float = 0.3,
        margin: float = 0.005,
        tangent: bool = False,
        lookahead_iterations: int = 0,
        forbidden_directions: Sequence[tuple[Any, float]] = (),
        workspace: tuple[Any, Any] | None = None,
        max_draws: int | None = None,
        max_incidence_deg: float | None = None,
        options: TIQFOptions | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        belief: str = "tiqf",
        noise: float = 0.005,
        hit_samples: int = 16,
        hit_shortlist: int = 32,
        min_hit_probability: float | None = 0.7,
    ) -> None:
        if criterion == "random":
            raise InputError("the random policy is RandomTouch (or make_planner(model, 'random'))")
        if criterion == MIXTURE_CRITERION:
            belief = "mixture"
        else:
            get_criterion(criterion, alpha=alpha)  # an unknown name fails here
            if belief == "mixture":
                raise InputError(
                    f"the mixture belief is scored by {MIXTURE_CRITERION!r}; received {criterion!r}"
                )
        self.criterion = str(criterion)
        super().__init__(
            model,
            n_candidates,
            alpha=alpha,
            margin=margin,
            forbidden_directions=forbidden_directions,
            workspace=workspace,
            max_draws=max_draws,
            max_incidence_deg=max_incidence_deg,
            options=options,
            hypotheses_options=hypotheses_options,
            belief=belief,
            noise=noise,
            hit_samples=hit_samples,
            hit_shortlist=hit_shortlist,
            min_hit_probability=min_hit_probability,
        )
        self.tiqf_belief = TIQFBelief(model, self.options, lookahead_iterations, tangent)
        self.mixture_belief = MixtureBelief(model, self.pose_belief, self.hit_rule.samples)

    def propose(
        self,
        estimate: Any,
        contacts: Any,
        rng: np.random.Generator,
        *,
        prior: PosePrior | None = None,
        compare: tuple[str, ...] = (),
    ) -> Proposal:
        """Choose the next touch.

        Parameters
        ----------
        estimate : RegistrationResult or PoseBelief
            The current estimate from ``contacts``. The TIQF belief needs a
            :class:`~activetouch.estimation.tiqf.RegistrationResult`; the 6-D belief
            takes either (a :class:`~activetouch.estimation.hypotheses.PoseBelief`'s
            own covariance then drives the hit probabilities, else the planning
            information's inverse).
        contacts : array-like, shape (n, 3)
            The contacts that the estimate used, in acquisition order.
        rng : numpy.random.Generator
            Source of the candidate rays.
        prior : PosePrior, optional
            The pose prior; needed by the 6-D belief, and with the TIQF belief it
            adds the chosen ray's hit probability to the proposal.
        compare : tuple of str
            6-D belief only: criteria whose choice among the same candidates is
            reported in :attr:`Proposal.choices` (to measure how often they agree).

        Returns
        -------
        Proposal
        """
        points = self._check(estimate, contacts, rng, prior)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = self.sampler.draw(estimate.pose, rng, timings)
        hit_p: float | None = None
        choices: dict[str, int] = {}
        info: FloatArray | None = None
        start = time.perf_counter()
        if self.belief == "mixture":
            assert prior is not None
            return self._propose_mixture(estimate, points, prior, cands, timings, start)
        if self.belief == "6d":
            assert prior is not None
            look = self.pose_belief.lookahead(estimate.pose, points, prior, cands)
            info = look.info
            middle = time.perf_counter()
            timings["lookahead"] = middle - start
            hits = self._hits(estimate, look, cands)
            scores = look.scores(self.criterion, self.alpha)
            timings["scoring"] = time.perf_counter() - middle
            middle = time.perf_counter()
            index, hit_p = self.hit_rule.pick(scores, hits)
            timings["hits"] = time.perf_counter() - middle
            choices = {name: self.hit_rule.pick(look.scores(name, self.alpha), hits)[0] for name in compare}
        else:
            tiqf_look: Lookahead = self.tiqf_belief.lookahead(estimate, points, cands)
            middle = time.perf_counter()
            scores = tiqf_look.scores(self.criterion, self.alpha)
            index = int(np.argmax(scores))
            timings["lookahead"] = middle - start
            timings["scoring"] = time.perf_counter() - middle
        if hit_p is None and prior is not None:
            start = time.perf_counter()
            hit_p = self._chosen_hit(estimate, points, prior, cands, index, info)
            timings["hits"] = time.perf_counter() - start
        return Proposal(
            origin=cands.origins[index],
            direction=cands.directions[index],
            predicted_contact=cands.contacts[index],
            score=float(scores[index]),
            index=index,
            criterion=self.criterion,
            candidates=cands,
            scores=scores,
            timings=timings,
            hit_probability=hit_p,
            choices=choices,
        )

    def _propose_mixture(
        self,
        estimate: PoseBelief,
        points: FloatArray,
        prior: PosePrior,
        cands: Candidates,
        timings: dict[str, float],
        start: float,
    ) -> Proposal:
        """``mi`` on the mixture: every candidate scored with the modes' mean hits, the best
        ``hit_shortlist`` again with hit probabilities drawn from each mode's Gaussian.

        The choice follows the hit rule on the information per expected hit, ``mi / P(hit)``:
        the best among the rays that touch with probability >= ``min_hit_probability``,
        else the best ``mi``; with one mode this is exactly ``dopt``'s choice. (Choosing
        the best ``mi`` outright, the expected gain, measured worse on the bunny and the
        built-in shapes: 89 % success at 30 touches against 94 %, 50 paired runs each.)
        """
        look = self.mixture_belief.lookahead(estimate, points, prior, cands)
        middle = time.perf_counter()
        timings["lookahead"] = middle - start
        first = look.scores(look.hits.astype(np.float64), nodes=RANKING_NODES)
        timings["scoring"] = time.perf_counter() - middle
        middle = time.perf_counter()
        short = self.hit_rule.shortlisted(first)
        q = self.mixture_belief.hit_probabilities(estimate, cands, short)
        exact = look.scores(q, short)
        timings["hits"] = time.perf_counter() - middle
        scores = first.copy()
        scores[short] = exact
        # The hit rule of the 6-D belief on the information per expected hit (with one mode,
        # dopt's own choice): the best among the rays likely to touch.
        hit = q @ look.weights
        threshold = self.hit_rule.min_probability
        likely = hit >= threshold if threshold is not None else np.zeros(len(hit), dtype=bool)
        if np.any(likely):
            pick = int(np.argmax(np.where(likely, exact / np.maximum(hit, 1e-300), -np.inf)))
        else:
            pick = int(np.argmax(exact))  # the expected gain, as the hit rule's fallback
        index = int(short[pick])
        return Proposal(
            origin=cands.origins[index],
            direction=cands.directions[index],
            predicted_contact=cands.contacts[index],
            score=float(exact[pick]),
            index=index,
            criterion=self.criterion,
            candidates=cands,
            scores=scores,
            timings=timings,
            hit_probability=float(look.weights @ q[pick]),
        )


class RandomTouch(_Planner):
    """The baseline: a uniformly random valid candidate, with the planner's interface.

    It takes the candidate, belief and hit options of :class:`NextBestTouch` (not
    ``criterion``, ``tangent``, ``lookahead_iterations``); on the 6-D belief
    ``compare=`` still reports the criteria's choices among the same candidates, and
    with a prior the proposal carries the chosen ray's hit probability.
    """

    criterion = "random"

    def propose(
        self,
        estimate: Any,
        contacts: Any,
        rng: np.random.Generator,
        *,
        prior: PosePrior | None = None,
        compare: tuple[str, ...] = (),
    ) -> Proposal:
        """A uniformly random candidate (the same arguments as :meth:`NextBestTouch.propose`)."""
        points = self._check(estimate, contacts, rng, prior)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = self.sampler.draw(estimate.pose, rng, timings)
        info: FloatArray | None = None
        choices: dict[str, int] = {}
        if self.belief == "6d" and compare:
            assert prior is not None
            look = self.pose_belief.lookahead(estimate.pose, points, prior, cands)
            info = look.info
            hits = self._hits(estimate, look, cands)
            choices = {name: self.hit_rule.pick(look.scores(name, self.alpha), hits)[0] for name in compare}
        index = int(rng.integers(len(cands)))
        hit_p: float | None = None
        if prior is not None:
            start = time.perf_counter()
            hit_p = self._chosen_hit(estimate, points, prior, cands, index, info)
            timings["hits"] = time.perf_counter() - start
        return Proposal(
            origin=cands.origins[index],
            direction=cands.directions[index],
            predicted_contact=cands.contacts[index],
            score=0.0,
            index=index,
            criterion=self.criterion,
            candidates=cands,
            scores=np.zeros(len(cands)),
            timings=timings,
            hit_probability=hit_p,
            choices=choices,
        )


def make_planner(
    model: ObjectModel, policy: str, n_candidates: int = 100, **kwargs: Any
) -> NextBestTouch | RandomTouch:
    """A planner for a policy name: a criterion, or ``"random"``.

    Options that only a criterion's look-ahead uses (``tangent``,
    ``lookahead_iterations``) do not apply to the random policy and are left out.
    """
    if policy == "random":
        shared = {k: v for k, v in kwargs.items() if k not in CRITERION_ONLY}
        return RandomTouch(model, n_candidates, **shared)
    if policy == MIXTURE_CRITERION:
        return NextBestTouch(model, policy, n_candidates, **{**kwargs, "belief": "mixture"})
    if policy not in CRITERIA:
        raise InputError(f"unknown policy {policy!r}; known: {', '.join(policy_names())}")
    return NextBestTouch(model, policy, n_candidates, **kwargs)


def policy_names() -> list[str]:
    """Every policy name: the Gaussian criteria, ``mi`` (the mixture) and ``random``."""
    return [*sorted(CRITERIA), MIXTURE_CRITERION, "random"]
