"""Next-best touch: candidate rays, a batched one-step look-ahead on a belief, a criterion, hit weighting.

:class:`NextBestTouch` draws candidates (:class:`~.candidates.CandidateSampler`),
predicts what each candidate's contact would do to the belief
(:mod:`~activetouch.planning.models`), ranks the candidates by how far that
posterior moves from the prior (:mod:`~activetouch.planning.criteria`) and, on the
6-D belief, weighs them by their chance of touching the object
(:class:`~.hits.HitRule`). :class:`RandomTouch`, the baseline, is a sibling built on
the same sampler: a uniformly random candidate.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_points
from ..errors import InputError, PlanningError
from ..estimation.bank_options import HypothesesOptions
from ..estimation.information import ContactNormals
from ..estimation.prior import Prior
from ..estimation.tiqf import TIQFOptions
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .candidates import Candidates, CandidateSampler, candidates_at
from .criteria import CRITERIA, get_criterion
from .hits import HitRule, hit_probability, sampling_covariance
from .mixture import MixtureModel
from .models import BELIEFS, BeliefModel, Choice, Decision, GaussianModel, TIQFModel
from .options import PlannerOptions, SamplerOptions
from .proposal import PHASES, Proposal

#: The criterion of the mixture belief: the mutual information of the outcome and the pose.
MIXTURE_CRITERION = "mi"
#: The look-ahead's contact noise s.d. (m) of a planner built without one.
DEFAULT_LOOKAHEAD_NOISE = 0.005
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
    "policy_names",
]

FloatArray = NDArray[np.float64]


_CANDIDATE_ARRAYS = ("origins", "directions", "contacts", "model_points", "normals")


class _Planner:
    """The template both planners share: check, prepare, draw, let the belief model choose.

    The belief model (:mod:`.models`) says what it needs and how it chooses; the planner
    only draws the candidates, adds the chosen ray's hit probability where the model
    weighed none, and returns the :class:`~.proposal.Proposal`.
    """

    #: The criterion's name, or ``"random"``.
    criterion: str

    def __init__(
        self,
        model: ObjectModel,
        n_candidates: int = 100,
        *,
        options: PlannerOptions | None = None,
        sampler: CandidateSampler | None = None,
        noise: float = DEFAULT_LOOKAHEAD_NOISE,
        tiqf_options: TIQFOptions | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        probe_radius: float = 0.0,
        support_plane: SupportPlane | None = None,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        self.options = options if options is not None else PlannerOptions()
        if not isinstance(self.options, PlannerOptions):
            raise InputError(f"options must be a PlannerOptions; received {type(self.options).__name__}")
        if sampler is None:
            sampler = CandidateSampler(
                model,
                n_candidates,
                probe_radius=probe_radius,
                support_plane=support_plane,
                **self.options.sampler.keywords(),
            )
        elif not isinstance(sampler, CandidateSampler) or sampler.model is not model:
            raise InputError("sampler must be an activetouch CandidateSampler of the planner's model")
        elif sampler.n_candidates != n_candidates:
            raise InputError(
                f"n_candidates is the sampler's ({sampler.n_candidates}); received {n_candidates}"
            )
        elif self.options.sampler != SamplerOptions() or probe_radius or support_plane is not None:
            raise InputError(
                "the sampler is given: give where candidates come from in one place (the sampler, "
                "or options.sampler with probe_radius and support_plane)"
            )
        if not (isinstance(noise, (int, float)) and np.isfinite(noise) and noise > 0):
            raise InputError(f"noise must be a positive number of metres; received {noise!r}")
        if tiqf_options is not None and not isinstance(tiqf_options, TIQFOptions):
            raise InputError("tiqf_options must be an activetouch.TIQFOptions")
        if hypotheses_options is not None and not isinstance(hypotheses_options, HypothesesOptions):
            raise InputError("hypotheses_options must be an activetouch.HypothesesOptions")
        self.sampler = sampler
        self.model = model
        #: The fingertip's radius (m), the sampler's: its rays, hits and look-ahead are the ball's.
        self.probe_radius = float(sampler.probe_radius)
        self.alpha = self.options.alpha
        #: The contact noise s.d. (m) of the look-ahead.
        self.noise = float(noise)
        #: How far (m) a candidate's contact must lie from an edge (``options.edge_margin``
        #: noise s.d.; the point probe only: a ball rounds the edges by its radius).
        self.edge_margin = self.options.edge_margin * self.noise if self.probe_radius == 0.0 else 0.0
        #: TIQF's options, of the TIQF look-ahead (as in the registration).
        self.tiqf_options = tiqf_options if tiqf_options is not None else TIQFOptions()
        #: The likelihood's options (``min_cos``, ``cost_cap``, ``symmetry``) of the 6-D
        #: belief's information, as in the estimator.
        self.hypotheses_options = (
            hypotheses_options if hypotheses_options is not None else HypothesesOptions()
        )
        #: The 6-D Gaussian: every planner's hit probabilities come from it.
        self.gaussian = GaussianModel(
            model, self.noise, self.hypotheses_options, self.options.normal_noise, self.probe_radius
        )
        self.hit_rule = HitRule(
            self.options.hit_samples, self.options.hit_shortlist, self.options.min_hit_probability
        )
        belief = self.belief_name()
        #: What the criterion scores (:class:`~.models.BeliefModel`), and what that asks of the caller.
        self.scoring = self._model(belief)
        self.belief = belief

    def belief_name(self) -> str:
        """The belief the options name; ``"auto"`` without an estimator is TIQF's, the paper's."""
        return "tiqf" if self.options.belief == "auto" else self.options.belief

    def _model(self, belief: str) -> BeliefModel:
        """The belief model of a name: ``"tiqf"``, ``"6d"`` or ``"mixture"``."""
        if belief == "tiqf":
            opts = self.options
            return TIQFModel(self.model, self.tiqf_options, opts.lookahead_iterations, opts.tangent)
        if belief == "6d":
            return self.gaussian
        if belief == "mixture":
            return MixtureModel(self.model, self.gaussian, self.hit_rule.samples, self.probe_radius)
        raise InputError(
            f"belief must be one of {', '.join(BELIEFS)} (mixture comes with mi); received {belief!r}"
        )

    @property
    def n_candidates(self) -> int:
        """Valid candidate rays per decision."""
        return self.sampler.n_candidates

    def candidates(
        self, pose: Pose, rng: np.random.Generator, timings: dict[str, float] | None = None
    ) -> Candidates:
        """Draw rays until ``n_candidates`` hit the mesh at ``pose`` and obey the constraints."""
        return self.sampler.draw(pose, rng, timings, edge_margin=self.edge_margin)

    def prepared(
        self, estimate: Any, contacts: Any, rng: np.random.Generator, prior: Prior | None
    ) -> tuple[Any, FloatArray]:
        """The estimate as the belief model scores it and the contacts, both checked."""
        if not isinstance(rng, np.random.Generator):
            raise InputError(
                "rng must be a numpy.random.Generator (np.random.default_rng(seed)); "
                f"received {type(rng).__name__}"
            )
        if prior is not None and not isinstance(prior, Prior):
            raise InputError(f"prior must be an activetouch.PosePrior; received {type(prior).__name__}")
        points = as_points(contacts, "contacts", min_points=1)
        estimate = self.scoring.prepare(estimate, points)
        self.scoring.check(estimate, points, prior)
        return estimate, points

    def decision(
        self,
        estimate: Any,
        points: FloatArray,
        prior: Prior | None,
        cands: Candidates,
        normals: ContactNormals | None,
        compare: tuple[str, ...],
        timings: dict[str, float],
    ) -> Decision:
        """What the belief model weighs, the contacts it holds false left out."""
        points, normals = self.scoring.informative(estimate, points, normals)
        return Decision(
            estimate,
            points,
            prior,
            cands,
            normals,
            self.criterion,
            self.alpha,
            self.hit_rule,
            compare,
            timings,
            self.n_candidates,
        )

    def proposal(self, decision: Decision, choice: Choice) -> Proposal:
        """The chosen touch, with its hit probability where the model weighed none and a prior is known."""
        hit_p, index, cands = choice.hit_probability, choice.index, decision.candidates
        if hit_p is None and decision.prior is not None:
            start = time.perf_counter()
            hit_p = self._chosen_hit(decision, index, choice.information)
            decision.timings["hits"] = time.perf_counter() - start
        return Proposal(
            origin=cands.origins[index],
            direction=cands.directions[index],
            predicted_contact=cands.contacts[index],
            score=float(choice.scores[index]),
            index=index,
            criterion=self.criterion,
            candidates=cands,
            scores=choice.scores,
            timings=decision.timings,
            hit_probability=hit_p,
            choices=choice.choices,
        )

    def _chosen_hit(self, decision: Decision, index: int, info: FloatArray | None) -> float:
        """The chosen ray's probability of touching the object under the 6-D belief."""
        estimate, cands = decision.estimate, decision.candidates
        pose = estimate.pose
        if info is None:
            assert decision.prior is not None
            info = self.gaussian.information(pose, decision.points, decision.prior, decision.normals)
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
                drawn = self.sampler.draw(pose, rng, timings, count=each, edge_margin=self.edge_margin)
            except PlanningError:
                continue
            at_estimate = candidates_at(self.model, estimate_pose, drawn, self.probe_radius)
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
    options : PlannerOptions, optional
        The planner's choices: what it scores (``belief``: ``"tiqf"``, the paper's
        TIQF 4x4 quaternion beliefs, which ``"auto"`` means here; ``"6d"``, Gaussian
        beliefs on the 6-D pose perturbation, :class:`~.models.GaussianModel`, whose
        best ``hit_shortlist`` candidates are weighed by their probability of
        touching the object, :class:`~.hits.HitRule`, and which needs the ``prior``
        argument of :meth:`propose`; ``"mi"`` always scores the mixture of modes),
        the Rényi order, the TIQF look-ahead, the hit rule, and where candidates come
        from (``options.sampler``).
    sampler : CandidateSampler, optional
        A sampler built already, instead of ``options.sampler``, ``probe_radius``
        and ``support_plane``.
    noise : float
        Contact noise s.d. (m) of the look-ahead (a session's ``default_noise``).
    tiqf_options, hypotheses_options : TIQFOptions, HypothesesOptions, optional
        The estimator's options, which the look-ahead shares (defaults otherwise).
    probe_radius : float
        The fingertip's radius, metres (0: the point probe).
    support_plane : SupportPlane, optional
        The table: no ray is proposed through it.

    :func:`make_planner` builds a planner from flat keywords, as sessions and sweeps do.
    """

    def __init__(
        self,
        model: ObjectModel,
        criterion: str = DEFAULT_CRITERION,
        n_candidates: int = 100,
        *,
        options: PlannerOptions | None = None,
        sampler: CandidateSampler | None = None,
        noise: float = DEFAULT_LOOKAHEAD_NOISE,
        tiqf_options: TIQFOptions | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        probe_radius: float = 0.0,
        support_plane: SupportPlane | None = None,
    ) -> None:
        if criterion == "random":
            raise InputError("the random policy is RandomTouch (or make_planner(model, 'random'))")
        self.criterion = str(criterion)
        if criterion != MIXTURE_CRITERION:
            alpha = options.alpha if isinstance(options, PlannerOptions) else PlannerOptions().alpha
            get_criterion(criterion, alpha=alpha)  # an unknown name fails here
        super().__init__(
            model,
            n_candidates,
            options=options,
            sampler=sampler,
            noise=noise,
            tiqf_options=tiqf_options,
            hypotheses_options=hypotheses_options,
            probe_radius=probe_radius,
            support_plane=support_plane,
        )

    def belief_name(self) -> str:
        """``mi`` scores the mixture of modes whatever the options say."""
        return "mixture" if self.criterion == MIXTURE_CRITERION else super().belief_name()

    def propose(
        self,
        estimate: Any,
        contacts: Any,
        rng: np.random.Generator,
        *,
        prior: Prior | None = None,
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
        prior : Prior, optional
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
        estimate, points = self.prepared(estimate, contacts, rng, prior)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = self.sampler.draw(estimate.pose, rng, timings, edge_margin=self.edge_margin)
        cands = self.with_candidates_at(
            estimate.pose, cands, self.scoring.other_poses(estimate), rng, timings
        )
        decision = self.decision(estimate, points, prior, cands, normals, compare, timings)
        return self.proposal(decision, self.scoring.choose(decision))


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
        prior: Prior | None = None,
        compare: tuple[str, ...] = (),
        normals: ContactNormals | None = None,
    ) -> Proposal:
        """A uniformly random candidate (the same arguments as :meth:`NextBestTouch.propose`)."""
        estimate, points = self.prepared(estimate, contacts, rng, prior)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        cands = self.sampler.draw(estimate.pose, rng, timings, edge_margin=self.edge_margin)
        decision = self.decision(estimate, points, prior, cands, normals, compare, timings)
        compared = self.scoring.compare_choices(decision)
        index = int(rng.integers(len(cands)))
        choice = Choice(
            index,
            np.zeros(len(cands)),
            None,
            {} if compared is None else compared.choices,
            None if compared is None else compared.information,
        )
        return self.proposal(decision, choice)


def make_planner(
    model: ObjectModel, policy: str, n_candidates: int = 100, **kwargs: Any
) -> NextBestTouch | RandomTouch:
    """A planner for a policy name (a criterion, ``"mi"`` or ``"random"``).

    ``options`` (:class:`PlannerOptions`), and the planner's context (:data:`CONTEXT`:
    ``noise``, ``tiqf_options``, ``hypotheses_options``, ``probe_radius``,
    ``support_plane``; see :class:`NextBestTouch`). Any other keyword is a field of
    :class:`PlannerOptions` or of its :class:`SamplerOptions`, given flat
    (``make_planner(model, "dopt", alpha=0.5, workspace=box)``). Sessions and sweeps
    build their planners through the :class:`~activetouch.tracking.Tracker`, here.
    """
    context = {k: kwargs.pop(k) for k in CONTEXT if k in kwargs}
    options = PlannerOptions.build(kwargs.pop("options", None), **kwargs)
    if policy == "random":
        return RandomTouch(model, n_candidates, options=options, **context)
    if policy not in CRITERIA and policy != MIXTURE_CRITERION:
        raise InputError(f"unknown policy {policy!r}; known: {', '.join(policy_names())}")
    return NextBestTouch(model, policy, n_candidates, options=options, **context)


#: What a planner is given by its caller, not chosen in its options (:func:`make_planner`).
CONTEXT = ("noise", "tiqf_options", "hypotheses_options", "probe_radius", "support_plane")


def policy_names() -> list[str]:
    """Every policy name: the Gaussian criteria, ``mi`` (the mixture) and ``random``."""
    return [*sorted(CRITERIA), MIXTURE_CRITERION, "random"]
