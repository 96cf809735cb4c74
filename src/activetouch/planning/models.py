"""Belief models: what the planner scores, and how a candidate is chosen on it.

A belief model (:class:`BeliefModel`) turns the estimate into what it scores
(:meth:`~BeliefModel.prepare`), says what it needs of the caller
(:meth:`~BeliefModel.check`), and chooses among the candidates
(:meth:`~BeliefModel.choose`) from a :class:`Lookahead`: the belief now and after each
candidate's predicted contact, which any criterion then scores (``scores(name)``), so
that several criteria can be compared on the same candidates with one look-ahead. The
planner (:mod:`.planner`) is the template around them: a new belief is one class.

* :class:`TIQFModel` (``"tiqf"``, the paper): the TIQF 4x4 Gaussian on the
  quaternion, updated by one TIQF step per candidate (or K full iterations).
* :class:`GaussianModel` (``"6d"``): a Gaussian on the 6-D pose perturbation in
  centroid coordinates, whose information is the prior's plus the point-to-plane
  information of the contacts at the estimate; a candidate with predicted hit
  ``p`` and normal ``n`` adds ``g gᵀ / σ²`` with ``g = [(p - u) × n ; n]``. The
  mean does not move, so the look-ahead is exact and cheap (Sherman-Morrison).
* :class:`~.mixture.MixtureModel` (``"mixture"``, ``mi``): the modes of the bank.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from .._validation import as_positive_int
from ..errors import InputError, NumericalError
from ..estimation import quaternion_filter
from ..estimation.bank_options import HypothesesOptions
from ..estimation.belief import PoseBelief
from ..estimation.information import ContactNormals, contact_information, information_rows
from ..estimation.modes import free_directions
from ..estimation.prior import Prior
from ..estimation.quaternion_filter import pseudo_measurement_matrix
from ..estimation.tiqf import RegistrationResult, TIQFOptions, register_to_model
from ..estimation.tiqf_belief import as_registration
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..geometry.quaternion import align_sign
from ..objects.model import ObjectModel
from .candidates import Candidates
from .criteria import get_criterion, rank_one_scores
from .hits import HitCache, HitRule, sampling_covariance

__all__ = [
    "BELIEFS",
    "BeliefModel",
    "Choice",
    "Decision",
    "GaussianModel",
    "Lookahead",
    "PoseLookahead",
    "QuaternionLookahead",
    "TIQFModel",
    "without_outliers",
]

FloatArray = NDArray[np.float64]
#: Information (rad⁻²) the look-ahead gives the spin about a free axis of the part's symmetry:
#: a s.d. of 0.1 mrad, so that no touch's row along it changes the criteria.
FREE_INFORMATION = 1e8
#: The beliefs a user chooses (``"mixture"`` comes with the ``mi`` criterion, never alone).
BELIEFS = ("tiqf", "6d")


@dataclass(frozen=True)
class Decision:
    """What one decision weighs: the estimate as the model scores it, the contacts, the candidates.

    Attributes
    ----------
    estimate : PoseBelief or RegistrationResult
        The estimate, after :meth:`BeliefModel.prepare`.
    points : ndarray, shape (n, 3)
        The contacts that carry information (:meth:`BeliefModel.informative`).
    prior : Prior or None
    candidates : Candidates
    normals : ContactNormals or None
        The contacts' measured normals.
    criterion : str
    alpha : float
        Order of the Rényi divergence.
    hit_rule : HitRule
    compare : tuple of str
        Criteria whose choices among the same candidates are reported, where the model
        weighs hits (the 6-D belief).
    timings : dict of str to float
        Seconds per phase, filled in by the model.
    at_estimate : int
        How many of the candidates (the first) were drawn at the estimate's pose.
    """

    estimate: Any
    points: FloatArray
    prior: Prior | None
    candidates: Candidates
    normals: ContactNormals | None
    criterion: str
    alpha: float
    hit_rule: HitRule
    compare: tuple[str, ...]
    timings: dict[str, float]
    at_estimate: int


@dataclass(frozen=True)
class Choice:
    """A model's choice: the candidate's index, every candidate's score, and what it weighed.

    ``hit_probability`` is ``None`` where the model did not weigh hits (the planner then
    computes the chosen ray's, given a prior); ``information`` is the 6-D information it
    used, if any, so that the planner need not build it again.
    """

    index: int
    scores: FloatArray
    hit_probability: float | None = None
    choices: dict[str, int] = field(default_factory=dict)
    information: FloatArray | None = None


class BeliefModel:
    """What a criterion scores, and what that asks of whoever calls the planner.

    Subclasses set :attr:`name` (the results column ``belief``) and implement
    :meth:`choose`; the defaults below are the 6-D belief's.
    """

    #: ``"tiqf"``, ``"6d"`` or ``"mixture"``.
    name: ClassVar[str]
    #: What a refusal calls it.
    description: ClassVar[str]
    #: Whether :meth:`NextBestTouch.propose <activetouch.planning.planner.NextBestTouch.propose>`
    #: needs the pose prior.
    needs_prior: ClassVar[bool] = True

    def prepare(self, estimate: Any, contacts: FloatArray) -> Any:
        """The estimate as this model scores it (the estimate itself by default)."""
        return estimate

    def check(self, estimate: Any, points: FloatArray, prior: Prior | None) -> None:
        """Refuse an estimate or a missing prior the model cannot plan on."""
        if not isinstance(estimate, (RegistrationResult, PoseBelief)):
            raise InputError(
                "estimate must be an activetouch.PoseBelief or RegistrationResult; "
                f"received {type(estimate).__name__}"
            )
        if self.needs_prior and prior is None:
            raise InputError(
                f"planning on {self.description} needs the pose prior: pass prior=PosePrior(...)"
            )

    def informative(
        self, estimate: Any, points: FloatArray, normals: ContactNormals | None
    ) -> tuple[FloatArray, ContactNormals | None]:
        """The contacts that carry information: without those the estimate reads as false."""
        return without_outliers(estimate, points, normals)

    def other_poses(self, estimate: Any) -> list[Pose]:
        """Poses where more candidates are drawn besides the estimate's (none by default)."""
        return []

    def choose(self, decision: Decision) -> Choice:
        """The candidate this model's criterion prefers."""
        raise NotImplementedError

    def compare_choices(self, decision: Decision) -> Choice | None:
        """The criteria's choices among a random planner's candidates (``None``: it weighs none)."""
        return None


def without_outliers(
    estimate: Any, points: FloatArray, normals: ContactNormals | None
) -> tuple[FloatArray, ContactNormals | None]:
    """The contacts that carry information: without those the estimate reads as false.

    A contact the outlier model (``outlier_rate > 0``) holds more likely false than
    not carries no information about the pose, in the estimator's Gauss-Newton
    system as here.
    """
    if not isinstance(estimate, PoseBelief):
        return points, normals
    false = estimate.outlier_probabilities
    if len(false) != len(points) or not np.any(false > 0.5):
        return points, normals
    keep = false <= 0.5
    kept = None if normals is None else ContactNormals(normals.normals[keep], normals.noise[keep])
    return points[keep], kept


class Lookahead(Protocol):
    """The belief now and after each candidate's predicted contact."""

    def scores(self, criterion: str, alpha: float) -> FloatArray:
        """Criterion value ``D(posterior ‖ prior)`` per candidate, shape (B,)."""
        ...


@dataclass(frozen=True)
class QuaternionLookahead:
    """TIQF 4x4 beliefs: now ``(4,), (4, 4)`` and after each candidate ``(B, 4), (B, 4, 4)``."""

    mean: FloatArray
    cov: FloatArray
    post_mean: FloatArray
    post_cov: FloatArray
    tangent: bool

    def scores(self, criterion: str, alpha: float) -> FloatArray:
        """Criterion values per candidate (on the 3-D tangent space with ``tangent``)."""
        fn = get_criterion(criterion, alpha=alpha)
        prior_mean, prior_cov = self.mean, self.cov
        post_mean = align_sign(self.post_mean, prior_mean)
        post_cov = self.post_cov
        if self.tangent:
            basis = _tangent_basis(prior_mean)
            post_mean, prior_mean = post_mean @ basis, prior_mean @ basis
            post_cov = np.swapaxes(basis, 0, 1) @ post_cov @ basis
            prior_cov = basis.T @ prior_cov @ basis
        count = post_mean.shape[0]
        # The prior goes in unbatched: the criteria compute its terms once.
        scores = np.broadcast_to(fn(post_mean, post_cov, prior_mean, prior_cov), (count,))
        if not np.all(np.isfinite(scores)):
            bad = int(np.count_nonzero(~np.isfinite(scores)))
            raise NumericalError(
                f"criterion {criterion!r} gave {bad} non-finite score(s) of {count}; "
                "the covariances are singular to working precision (try tangent=True)"
            )
        return np.asarray(scores, dtype=np.float64)


class TIQFModel(BeliefModel):
    """The paper's belief: TIQF's 4x4 quaternion Gaussian.

    A bank's estimate is turned into TIQF's belief at its pose first (:meth:`prepare`);
    every contact counts (the paper registers them all); the best score wins.

    Parameters
    ----------
    model : ObjectModel
    options : TIQFOptions
        Filter options (rho, pairing) of the look-ahead, as in the registration.
    lookahead_iterations : int
        0 (default): one update from the current posterior with the pairs the
        predicted contact adds. ``K > 0``: K full TIQF iterations on the augmented
        contacts, correspondences included, from the current estimate.
    tangent : bool
        Score on the 3-D tangent space orthogonal to the prior mean instead of
        the 4-D quaternion (removes the unmeasured direction along the state).
    """

    name = "tiqf"
    description = "the TIQF belief"
    needs_prior = False

    def __init__(
        self, model: ObjectModel, options: TIQFOptions, lookahead_iterations: int = 0, tangent: bool = False
    ) -> None:
        self.model = model
        self.options = options
        self.lookahead_iterations = as_positive_int(lookahead_iterations, "lookahead_iterations", minimum=0)
        self.tangent = bool(tangent)
        # The last bank estimate turned into TIQF's belief, with its contact count: a
        # planner asked again on the same estimate (after a miss) reuses it.
        self._prepared: tuple[PoseBelief, int, RegistrationResult] | None = None

    def prepare(self, estimate: Any, contacts: FloatArray) -> Any:
        """A bank's :class:`PoseBelief` as TIQF's belief at its pose
        (:func:`~activetouch.estimation.tiqf_belief.as_registration`); TIQF's own as it is."""
        if not isinstance(estimate, PoseBelief):
            return estimate
        cached = self._prepared
        if cached is None or cached[0] is not estimate or cached[1] != len(contacts):
            points = np.asarray(contacts, dtype=np.float64)
            cached = (estimate, len(contacts), as_registration(self.model, estimate, points, self.options))
            self._prepared = cached
        return cached[2]

    def check(self, estimate: Any, points: FloatArray, prior: Prior | None) -> None:
        super().check(estimate, points, prior)
        if not isinstance(estimate, RegistrationResult):
            raise InputError(
                f"estimate must be an activetouch.RegistrationResult; received {type(estimate).__name__}"
            )
        if points.shape != estimate.model_points.shape:
            raise InputError(
                f"contacts must be the {len(estimate.model_points)} points the estimate registered; "
                f"received {len(points)}"
            )

    def informative(
        self, estimate: Any, points: FloatArray, normals: ContactNormals | None
    ) -> tuple[FloatArray, ContactNormals | None]:
        return points, normals  # the paper's belief registers every contact

    def choose(self, decision: Decision) -> Choice:
        start = time.perf_counter()
        look = self.lookahead(decision.estimate, decision.points, decision.candidates)
        middle = time.perf_counter()
        scores = look.scores(decision.criterion, decision.alpha)
        decision.timings["lookahead"] = middle - start
        decision.timings["scoring"] = time.perf_counter() - middle
        return Choice(int(np.argmax(scores)), scores)

    def lookahead(
        self, estimate: RegistrationResult, contacts: FloatArray, candidates: Candidates
    ) -> QuaternionLookahead:
        """Hypothetical posteriors, one per candidate, batched."""
        if self.lookahead_iterations == 0:
            mean, cov = self._single_update(estimate, contacts, candidates)
        else:
            mean, cov = self._iterated(estimate, contacts, candidates)
        return QuaternionLookahead(
            estimate.quaternion, estimate.quaternion_covariance, mean, cov, self.tangent
        )

    def _single_update(
        self, estimate: RegistrationResult, contacts: FloatArray, candidates: Candidates
    ) -> tuple[FloatArray, FloatArray]:
        # The pairs the new point adds: with consecutive pairing (the paper), the pair
        # (last contact, new contact); with the other pairings, every (i, new) pair.
        partners = (
            [len(contacts) - 1] if self.options.pairing == "consecutive" else list(range(len(contacts)))
        )
        ds = candidates.contacts[:, None, :] - contacts[partners][None, :, :]
        do = candidates.model_points[:, None, :] - estimate.model_points[partners][None, :, :]
        h = pseudo_measurement_matrix(ds, do)
        post_x, post_cov, norm = quaternion_filter.update_shared_prior(
            estimate.quaternion, estimate.quaternion_covariance, h, self.options.rho
        )
        if np.any(~np.isfinite(norm)) or np.any(norm < quaternion_filter.MIN_STATE_NORM):
            raise NumericalError(
                "the look-ahead update collapsed for some candidates (state norm below "
                f"{quaternion_filter.MIN_STATE_NORM:g}): increase rho"
            )
        return align_sign(post_x, estimate.quaternion), post_cov

    def _iterated(
        self, estimate: RegistrationResult, contacts: FloatArray, candidates: Candidates
    ) -> tuple[FloatArray, FloatArray]:
        """K full TIQF iterations per candidate, by the registration loop itself.

        The step and stall tests are disabled so that exactly K iterations run, as
        the option promises.
        """
        k = self.lookahead_iterations
        opts = replace(
            self.options, max_iterations=k, rotation_tol=1e-300, translation_tol=1e-300, stall_patience=k + 1
        )
        means = np.empty((len(candidates), 4))
        covs = np.empty((len(candidates), 4, 4))
        for b in range(len(candidates)):
            augmented = np.vstack([contacts, candidates.contacts[b]])
            result = register_to_model(self.model, augmented, estimate.pose, options=opts)
            means[b], covs[b] = result.quaternion, result.quaternion_covariance
        return align_sign(means, estimate.quaternion), covs


@dataclass(frozen=True)
class PoseLookahead:
    """6-D beliefs: information and covariance now (6, 6); rows ``g`` and ``Σg`` (B, 6); ``γ = gᵀ Σ g`` (B,).

    :attr:`post`, the covariances after each candidate (B, 6, 6), is built on first
    use: the built-in criteria but W2 have closed forms in ``γ`` (and ``‖g‖²``)
    (:func:`~.criteria.rank_one_scores`).
    """

    info: FloatArray
    cov: FloatArray
    sg: FloatArray
    gamma: FloatArray
    rows: FloatArray
    #: A measured normal's information per candidate (B, 6, 6), ``κ (I - n nᵀ)`` in the rotation
    #: block; ``None`` when the touches measure no normal.
    normal_information: FloatArray | None = None

    @functools.cached_property
    def post(self) -> FloatArray:
        """The covariances after each candidate, shape (B, 6, 6).

        ``Σ⁺ = Σ - Σg gᵀΣ / (1 + γ)`` (Sherman-Morrison) for a touch without a normal;
        with one, a rank-3 update, ``(Σ⁻¹ + g gᵀ + κ (I - n nᵀ))⁻¹``, inverted per candidate.
        """
        sg = self.sg
        if self.normal_information is not None:
            total = self.info[None] + self.rows[:, :, None] * self.rows[:, None, :] + self.normal_information
            return np.asarray(symmetrize(np.linalg.inv(symmetrize(total))), dtype=np.float64)
        return self.cov[None] - sg[:, :, None] * sg[:, None, :] / (1.0 + self.gamma)[:, None, None]

    def scores(self, criterion: str, alpha: float) -> FloatArray:
        """Criterion values per candidate; equal means, so only the covariances differ.

        A rank-one touch has closed forms in ``γ``; a touch with a normal does not (the
        criteria are then no longer monotone in one scalar, and may choose differently).
        """
        closed = (
            rank_one_scores(criterion, self.gamma, self.rows, alpha)
            if self.normal_information is None
            else None
        )
        if closed is not None:
            scores = closed
        else:
            fn = get_criterion(criterion, alpha=alpha)
            zero = np.zeros(6)
            scores = np.broadcast_to(
                fn(np.zeros((len(self.post), 6)), self.post, zero, self.cov), (len(self.post),)
            )
        if not np.all(np.isfinite(scores)):
            raise NumericalError(
                f"criterion {criterion!r} gave {int(np.count_nonzero(~np.isfinite(scores)))} non-finite "
                "score(s) on the 6-D belief"
            )
        return np.asarray(scores, dtype=np.float64)


class GaussianModel(BeliefModel):
    """A Gaussian on the 6-D pose perturbation in centroid coordinates (``"6d"``).

    The best ``hit_shortlist`` candidates are weighed by their probability of touching
    the object (:class:`~.hits.HitRule`), with poses drawn from the estimate's own
    covariance (a :class:`PoseBelief`'s) or the planning information's inverse.

    Parameters
    ----------
    model : ObjectModel
    noise : float
        Contact noise standard deviation σ (m) of the look-ahead.
    options : HypothesesOptions
        Likelihood options (``min_cos``, ``cost_cap``) of the information, as in
        the estimator.
    """

    name = "6d"
    description = "the 6-D belief"

    def __init__(
        self,
        model: ObjectModel,
        noise: float,
        options: HypothesesOptions,
        normal_noise: float | None = None,
        probe_radius: float = 0.0,
    ) -> None:
        self.model, self.noise, self.options = model, noise, options
        self.normal_noise = normal_noise
        self.probe_radius = probe_radius

    def hits(self, estimate: Any, look: PoseLookahead, candidates: Candidates, samples: int) -> HitCache:
        """The candidates' hit probabilities under poses drawn from the belief, computed as asked."""
        cov = sampling_covariance(estimate, look.info)
        return HitCache(self.model, estimate.pose, cov, candidates, samples, self.probe_radius)

    def _looked(self, decision: Decision) -> tuple[PoseLookahead, HitCache]:
        """The look-ahead on the decision's candidates and their hit probabilities (as asked)."""
        assert decision.prior is not None  # check() refused a missing prior
        estimate, cands = decision.estimate, decision.candidates
        look = self.lookahead(estimate.pose, decision.points, decision.prior, cands, decision.normals)
        return look, self.hits(estimate, look, cands, decision.hit_rule.samples)

    def choose(self, decision: Decision) -> Choice:
        start = time.perf_counter()
        look, hits = self._looked(decision)
        middle = time.perf_counter()
        decision.timings["lookahead"] = middle - start
        rule, alpha = decision.hit_rule, decision.alpha
        scores = look.scores(decision.criterion, alpha)
        decision.timings["scoring"] = time.perf_counter() - middle
        middle = time.perf_counter()
        index, hit_p = rule.pick(scores, hits)
        decision.timings["hits"] = time.perf_counter() - middle
        choices = {name: rule.pick(look.scores(name, alpha), hits)[0] for name in decision.compare}
        return Choice(index, scores, hit_p, choices, look.info)

    def compare_choices(self, decision: Decision) -> Choice | None:
        if not decision.compare:
            return None
        look, hits = self._looked(decision)
        rule, alpha = decision.hit_rule, decision.alpha
        choices = {name: rule.pick(look.scores(name, alpha), hits)[0] for name in decision.compare}
        return Choice(-1, np.zeros(len(decision.candidates)), None, choices, look.info)

    def information(
        self, pose: Pose, contacts: FloatArray, prior: Prior, normals: ContactNormals | None = None
    ) -> FloatArray:
        """Information (6, 6) at ``pose``: prior plus point-to-plane information of ``contacts``
        (and of their measured normals).

        About a free axis of the part's symmetry group (``options.symmetry``) the spin is
        counted as known (:data:`FREE_INFORMATION`): no touch can measure it, so the
        look-ahead gives no value to a touch for it, on a faceted mesh neither.
        """
        info = contact_information(
            self.model, pose, contacts, self.noise, prior, self.options, normals, self.probe_radius
        )
        if self.options.symmetry and self.model.symmetry.continuous:
            v = free_directions(self.model.symmetry, pose.rotation[None])[0]
            info = info + FREE_INFORMATION * (v.T @ v)
        return info

    def candidate_rows(self, pose: Pose, candidates: Candidates) -> FloatArray:
        """Whitened measurement rows ``g / σ`` (B, 6) of the candidates' predicted contacts."""
        u = pose.translation + pose.rotation @ self.model.centroid
        g = information_rows(candidates.contacts, candidates.normals, u)
        return np.asarray(g / self.noise, dtype=np.float64)

    def lookahead(
        self,
        pose: Pose,
        contacts: FloatArray,
        prior: Prior,
        candidates: Candidates,
        normals: ContactNormals | None = None,
    ) -> PoseLookahead:
        """The belief now and, exactly, after each candidate's predicted contact.

        ``Σ⁺ = Σ - Σg gᵀΣ / (1 + γ)`` (Sherman-Morrison), the posterior of adding
        ``g gᵀ`` to the information ``Σ⁻¹``; with ``normal_noise`` (the next touch
        measures its normal) also ``κ (I - n nᵀ)`` in the rotation block, a rank-3
        touch. ``normals`` are the contacts' measured ones, in the information now.
        """
        info = self.information(pose, contacts, prior, normals)
        g = self.candidate_rows(pose, candidates)
        cov = symmetrize(np.linalg.inv(info))
        sg = g @ cov
        extra = None
        if self.normal_noise is not None:
            n = candidates.normals
            extra = np.zeros((len(n), 6, 6))
            extra[:, :3, :3] = (np.eye(3)[None] - n[:, :, None] * n[:, None, :]) / self.normal_noise**2
        return PoseLookahead(info, cov, sg, np.einsum("bi,bi->b", sg, g), g, extra)


def _tangent_basis(x: FloatArray) -> FloatArray:
    """Orthonormal basis (4, 3) of the space orthogonal to unit quaternion ``x``."""
    u, _, _ = np.linalg.svd(np.eye(4) - np.outer(x, x))
    return u[:, :3]
