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
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_points
from ..errors import InputError, PlanningError
from ..estimation.hypotheses import PoseBelief
from ..estimation.information import ContactNormals, contact_information
from ..estimation.prior import PosePrior
from ..estimation.tiqf import RegistrationResult
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .beliefs import Gaussian6D, Lookahead, PoseLookahead, TIQFBelief, belief_kind
from .candidates import Candidates, CandidateSampler
from .criteria import CRITERIA, get_criterion
from .hits import HitCache, HitRule, hit_probability, sampling_covariance
from .mixture import RANKING_NODES, MixtureBelief, MixtureLookahead
from .options import SAMPLER_KEYWORDS, PlannerOptions
from .proposal import PHASES, Proposal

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
    "NextBestTouch",
    "RandomTouch",
    "make_planner",
    "mixture_choice",
    "policy_names",
    "without_outliers",
]

FloatArray = NDArray[np.float64]


_CANDIDATE_ARRAYS = ("origins", "directions", "contacts", "model_points", "normals")


class _Planner:
    """What both planners share: the sampler, the 6-D belief (for hit weighting and ``compare``)."""

    def __init__(
        self,
        model: ObjectModel,
        n_candidates: int = 100,
        *,
        belief: str = "tiqf",
        options: PlannerOptions | None = None,
        sampler: CandidateSampler | None = None,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        if sampler is None:
            sampler = CandidateSampler(
                model,
                n_candidates,
                probe_radius=options.hypotheses_options.probe_radius if options is not None else 0.0,
            )
        elif not isinstance(sampler, CandidateSampler) or sampler.model is not model:
            raise InputError("sampler must be an activetouch CandidateSampler of the planner's model")
        elif sampler.n_candidates != n_candidates:
            raise InputError(
                f"n_candidates is the sampler's ({sampler.n_candidates}); received {n_candidates}"
            )
        self.sampler = sampler
        self.model = model
        self.options = options if options is not None else PlannerOptions()
        if not isinstance(self.options, PlannerOptions):
            raise InputError(f"options must be a PlannerOptions; received {type(self.options).__name__}")
        #: The fingertip's radius (m): the likelihood's, which the sampler must share.
        self.probe_radius = float(self.options.hypotheses_options.probe_radius)
        if sampler.probe_radius != self.probe_radius:
            raise InputError(
                f"the sampler's probe_radius ({sampler.probe_radius:g} m) is not the likelihood's "
                f"({self.probe_radius:g} m, hypotheses_options.probe_radius)"
            )
        #: What the criterion scores, and what that asks of the caller.
        self.kind = belief_kind(belief)
        self.belief = belief
        self.alpha = self.options.alpha
        self.noise = float(self.options.noise)
        self.pose_belief = Gaussian6D(
            model, self.noise, self.options.hypotheses_options, self.options.normal_noise
        )
        self.hit_rule = HitRule(
            self.options.hit_samples, self.options.hit_shortlist, self.options.min_hit_probability
        )

    @property
    def n_candidates(self) -> int:
        """Valid candidate rays per decision."""
        return self.sampler.n_candidates

    def candidates(
        self, pose: Pose, rng: np.random.Generator, timings: dict[str, float] | None = None
    ) -> Candidates:
        """Draw rays until ``n_candidates`` hit the mesh at ``pose`` and obey the constraints."""
        return self.sampler.draw(pose, rng, timings)

    def check(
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
        kind = self.kind
        if kind.needs_modes and not isinstance(estimate, PoseBelief):
            raise InputError(
                "planning on the mixture of modes (mi) needs the hypotheses estimator's PoseBelief; "
                f"received {type(estimate).__name__}"
            )
        if not isinstance(estimate, (RegistrationResult, PoseBelief)):
            raise InputError(
                "estimate must be an activetouch.PoseBelief or RegistrationResult; "
                f"received {type(estimate).__name__}"
            )
        if kind.needs_prior and prior is None:
            what = "the mixture" if kind.needs_modes else "the 6-D belief"
            raise InputError(f"planning on {what} needs the pose prior: pass prior=PosePrior(...)")
        if not kind.registration:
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
        normals: ContactNormals | None = None,
    ) -> float:
        """The chosen ray's probability of touching the object under the 6-D belief."""
        pose = estimate.pose
        if info is None:
            info = contact_information(
                self.model, pose, points, self.noise, prior, self.options.hypotheses_options, normals
            )
        chosen = slice(index, index + 1)
        cov = sampling_covariance(estimate, info)
        return float(
            hit_probability(
                self.model,
                pose,
                cov,
                cands.origins[chosen],
                cands.directions[chosen],
                self.hit_rule.samples,
                self.probe_radius,
            )[0]
        )

    def _hits(self, estimate: Any, look: PoseLookahead, cands: Candidates) -> HitCache:
        cov = sampling_covariance(estimate, look.info)
        return HitCache(self.model, estimate.pose, cov, cands, self.hit_rule.samples, self.probe_radius)


class NextBestTouch(_Planner):
    """Chooses the touch whose predicted contact changes the pose belief the most.

    Parameters
    ----------
    model : ObjectModel
        The object.
    criterion : str
        A name in :data:`activetouch.planning.criteria.CRITERIA` (``"dopt"``, the
        default, ``"kl"``, ``"renyi"``, ``"fisher"``, ``"bhattacharyya"``,
        ``"wasserstein"``, or one added with
        :func:`~activetouch.planning.criteria.register_criterion`), or ``"mi"``.
    n_candidates : int
        Valid candidate rays to evaluate per decision.
    belief : {"tiqf", "6d"}
        ``"tiqf"`` (the paper): the criterion compares TIQF 4x4 quaternion beliefs.
        ``"6d"``: it compares Gaussian beliefs on the 6-D pose perturbation
        (:class:`~.beliefs.Gaussian6D`), and the best ``hit_shortlist`` candidates
        are weighed by their probability of touching the object
        (:class:`~.hits.HitRule`). Needs the ``prior`` argument of :meth:`propose`.
        ``"mi"`` always scores the mixture of modes.
    options : PlannerOptions, optional
        How the candidates are weighed (Rényi order, look-ahead noise, the TIQF
        look-ahead, the hit rule).
    sampler : CandidateSampler, optional
        Where the candidates come from (default: ``CandidateSampler(model,
        n_candidates)``, rays from the faces of the bounding box).

    :func:`make_planner` builds a planner from flat keywords, as sessions and sweeps do.
    """

    def __init__(
        self,
        model: ObjectModel,
        criterion: str = DEFAULT_CRITERION,
        n_candidates: int = 100,
        *,
        belief: str = "tiqf",
        options: PlannerOptions | None = None,
        sampler: CandidateSampler | None = None,
    ) -> None:
        if criterion == "random":
            raise InputError("the random policy is RandomTouch (or make_planner(model, 'random'))")
        opts = options if options is not None else PlannerOptions()
        if criterion == MIXTURE_CRITERION:
            belief = "mixture"
        else:
            get_criterion(criterion, alpha=opts.alpha)  # an unknown name fails here
            if belief == "mixture":
                raise InputError(
                    f"the mixture belief is scored by {MIXTURE_CRITERION!r}; received {criterion!r}"
                )
        self.criterion = str(criterion)
        super().__init__(model, n_candidates, belief=belief, options=opts, sampler=sampler)
        self.tiqf_belief = TIQFBelief(
            model, self.options.tiqf_options, self.options.lookahead_iterations, self.options.tangent
        )
        self.mixture_belief = MixtureBelief(model, self.pose_belief, self.hit_rule.samples, self.probe_radius)

    def propose(
        self,
        estimate: Any,
        contacts: Any,
        rng: np.random.Generator,
        *,
        prior: PosePrior | None = None,
        compare: tuple[str, ...] = (),
        normals: ContactNormals | None = None,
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
        normals : ContactNormals, optional
            The contacts' measured normals, in the 6-D belief's information now.

        Returns
        -------
        Proposal
        """
        points = self.check(estimate, contacts, rng, prior)
        points, normals = without_outliers(estimate, points, normals, self.kind.registration)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = self.sampler.draw(estimate.pose, rng, timings)
        if self.kind.needs_modes and len(estimate.modes) > 1:
            poses = [m.pose for m in estimate.modes[1:]]
            cands = self.with_candidates_at(estimate.pose, cands, poses, rng, timings)
        hit_p: float | None = None
        choices: dict[str, int] = {}
        info: FloatArray | None = None
        start = time.perf_counter()
        if self.kind.needs_modes:
            assert prior is not None
            return self._propose_mixture(estimate, points, prior, cands, timings, start, normals)
        if self.kind.hit_weighted:
            assert prior is not None
            look = self.pose_belief.lookahead(estimate.pose, points, prior, cands, normals)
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
            hit_p = self._chosen_hit(estimate, points, prior, cands, index, info, normals)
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

    def with_candidates_at(
        self,
        estimate_pose: Pose,
        cands: Candidates,
        poses: list[Pose],
        rng: np.random.Generator,
        timings: dict[str, float],
        count: int | None = None,
    ) -> Candidates:
        """``cands`` (drawn at the estimate) and ``count`` (default ``mode_candidates``) more,
        shared evenly over ``poses``.

        A ray drawn at another pose keeps as its predicted contact its hit at the
        estimate where it has one, else its hit at the pose it was drawn at. A pose that
        puts the object where too few rays may go (outside the workspace) adds none.
        """
        total = self.options.mode_candidates if count is None else count
        if not poses or not total:
            return cands
        each = max(1, -(-total // len(poses)))
        parts = [cands]
        for pose in poses:
            try:
                drawn = self.sampler.draw(pose, rng, timings, count=each)
            except PlanningError:
                continue
            at_estimate = self.mixture_belief.candidates_at(estimate_pose, drawn)
            hit = np.all(np.isfinite(at_estimate.contacts), axis=1)[:, None]
            parts.append(
                Candidates(
                    drawn.origins,
                    drawn.directions,
                    np.where(hit, at_estimate.contacts, drawn.contacts),
                    np.where(hit, at_estimate.model_points, drawn.model_points),
                    np.where(hit, at_estimate.normals, drawn.normals),
                    drawn.drawn,
                )
            )
        if len(parts) == 1:
            return cands
        o, d, s, m, n = (np.concatenate([getattr(p, name) for p in parts]) for name in _CANDIDATE_ARRAYS)
        return Candidates(o, d, s, m, n, sum(p.drawn for p in parts))

    def _propose_mixture(
        self,
        estimate: PoseBelief,
        points: FloatArray,
        prior: PosePrior,
        cands: Candidates,
        timings: dict[str, float],
        start: float,
        normals: ContactNormals | None = None,
    ) -> Proposal:
        """``mi`` on the mixture of modes (:func:`_mixture_choice`), hit probabilities drawn
        from each mode's Gaussian."""
        look = self.mixture_belief.lookahead(
            estimate, points, prior, cands, normals, drawn_at_estimate=len(cands) == self.n_candidates
        )
        return mixture_choice(
            look,
            lambda short: self.mixture_belief.hit_probabilities(estimate, cands, short),
            self.hit_rule,
            cands,
            self.criterion,
            timings,
            start,
        )


def mixture_choice(
    look: MixtureLookahead,
    hit_probabilities: Callable[[NDArray[np.intp]], FloatArray],
    hit_rule: HitRule,
    cands: Candidates,
    criterion: str,
    timings: dict[str, float],
    start: float,
) -> Proposal:
    """``mi``'s choice among ``cands``: every candidate ranked with the components' mean hits,
    the best ``hit_shortlist`` scored again with ``hit_probabilities(index)`` (B, K).

    The choice follows the hit rule on the information per expected hit, ``mi / P(hit)``:
    the best among the rays that touch with probability >= ``min_hit_probability``,
    else the best ``mi``; with one mode this is exactly ``dopt``'s choice. (Choosing
    the best ``mi`` outright, the expected gain, measured worse on the bunny and the
    built-in shapes: 89 % success at 30 touches against 94 %, 50 paired runs each.)
    """
    middle = time.perf_counter()
    timings["lookahead"] = middle - start
    first = look.scores(look.hits.astype(np.float64), nodes=RANKING_NODES)
    timings["scoring"] = time.perf_counter() - middle
    middle = time.perf_counter()
    short = hit_rule.shortlisted(first)
    q = hit_probabilities(short)
    exact = look.scores(q, short)
    timings["hits"] = time.perf_counter() - middle
    scores = first.copy()
    scores[short] = exact
    hit = q @ look.weights
    threshold = hit_rule.min_probability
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
        criterion=criterion,
        candidates=cands,
        scores=scores,
        timings=timings,
        hit_probability=float(look.weights @ q[pick]),
    )


class RandomTouch(_Planner):
    """The baseline: a uniformly random valid candidate, with the planner's interface.

    It takes the sampler, belief and options of :class:`NextBestTouch` (the look-ahead
    options go unused); on the 6-D belief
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
        normals: ContactNormals | None = None,
    ) -> Proposal:
        """A uniformly random candidate (the same arguments as :meth:`NextBestTouch.propose`)."""
        points = self.check(estimate, contacts, rng, prior)
        points, normals = without_outliers(estimate, points, normals, self.kind.registration)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = self.sampler.draw(estimate.pose, rng, timings)
        info: FloatArray | None = None
        choices: dict[str, int] = {}
        if self.kind.hit_weighted and not self.kind.needs_modes and compare:
            assert prior is not None
            look = self.pose_belief.lookahead(estimate.pose, points, prior, cands, normals)
            info = look.info
            hits = self._hits(estimate, look, cands)
            choices = {name: self.hit_rule.pick(look.scores(name, self.alpha), hits)[0] for name in compare}
        index = int(rng.integers(len(cands)))
        hit_p: float | None = None
        if prior is not None:
            start = time.perf_counter()
            hit_p = self._chosen_hit(estimate, points, prior, cands, index, info, normals)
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


def without_outliers(
    estimate: Any, points: FloatArray, normals: ContactNormals | None, registration: bool
) -> tuple[FloatArray, ContactNormals | None]:
    """The contacts that carry information: without those the estimate reads as false.

    A contact the outlier model (``outlier_rate > 0``) holds more likely false than
    not carries no information about the pose, in the estimator's Gauss-Newton
    system as here. The TIQF belief is the paper's and registers every contact.
    """
    if registration or not isinstance(estimate, PoseBelief):
        return points, normals
    false = estimate.outlier_probabilities
    if len(false) != len(points) or not np.any(false > 0.5):
        return points, normals
    keep = false <= 0.5
    kept = None if normals is None else ContactNormals(normals.normals[keep], normals.noise[keep])
    return points[keep], kept


def make_planner(
    model: ObjectModel, policy: str, n_candidates: int = 100, **kwargs: Any
) -> NextBestTouch | RandomTouch:
    """A planner for a policy name (a criterion, ``"mi"`` or ``"random"``) from flat keywords.

    ``belief``; the sampler's keywords (:data:`SAMPLER_KEYWORDS`); every other keyword
    is a :class:`PlannerOptions` field. Sessions (``planner_options``) and sweeps build
    their planners here.
    """
    belief = kwargs.pop("belief", "tiqf")
    sampling = {k: kwargs.pop(k) for k in SAMPLER_KEYWORDS if k in kwargs}
    if isinstance(sampling.get("support_plane"), dict):  # a session's JSON planner_options
        sampling["support_plane"] = SupportPlane.from_dict(sampling["support_plane"])
    options = PlannerOptions.build(None, **kwargs)
    sampler = CandidateSampler(
        model, n_candidates, probe_radius=options.hypotheses_options.probe_radius, **sampling
    )
    if policy == "random":
        return RandomTouch(model, n_candidates, belief=belief, options=options, sampler=sampler)
    if policy not in CRITERIA and policy != MIXTURE_CRITERION:
        raise InputError(f"unknown policy {policy!r}; known: {', '.join(policy_names())}")
    return NextBestTouch(model, policy, n_candidates, belief=belief, options=options, sampler=sampler)


def policy_names() -> list[str]:
    """Every policy name: the Gaussian criteria, ``mi`` (the mixture) and ``random``."""
    return [*sorted(CRITERIA), MIXTURE_CRITERION, "random"]
