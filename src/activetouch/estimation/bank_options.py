"""The options of the ``hypotheses`` estimator, checked once when they are made."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .._validation import as_positive, as_positive_int, build_options
from ..errors import InputError

__all__ = ["HypothesesOptions"]


@dataclass(frozen=True)
class HypothesesOptions:
    """Tunable parts of the hypothesis estimator (the reasons for the defaults: ``docs/estimators.md``).

    Attributes
    ----------
    initial_hypotheses : int
        Size of the first bank: the initial pose plus draws from the prior.
    keep : int
        Best distinct hypotheses carried from one touch to the next.
    fresh : int
        New draws from the prior added at every later update.
    prefit_iterations : int
        Point-to-plane Gauss-Newton steps for new draws (a smooth cost with a wide
        basin) before the ray likelihood.
    iterations : int
        Levenberg-Marquardt steps on the ray likelihood per update.
    patience, settle_nats : int, float
        A hypothesis whose last ``patience`` steps were all rejected while its
        objective is more than ``settle_nats`` above the best is settled for the rest
        of the refinement (and of the pre-fit of draws near the previous modes; fresh
        draws from the prior are all pre-fitted in full): its weight is below
        ``exp(-settle_nats)``, and its damping has grown 64-fold at 3, so that its
        next steps would move it by slivers. ``patience=0``: never.
    min_cos : float
        ``|cos|`` of the angle between ray and surface normal below which a
        predicted hit counts as grazing and the point-to-plane residual is used.
    miss_penalty : float
        Nats paid where a touch's ray misses a hypothesis, and where a missed ray
        would hit it.
    soft_miss : bool
        A contact whose ray misses a hypothesis pays its point-to-plane cost ``½ (d/σ)²``
        once more, capped at ``miss_penalty``, instead of the flat ``miss_penalty``: a
        slope toward the poses where its ray hits (:mod:`~activetouch.estimation.likelihood`;
        why: ``docs/stop.md``). Missed rays keep the flat penalty.
    cost_cap : float
        Largest cost of one contact, nats.
    max_rotation_step, max_translation_step : float
        Step caps of one iteration (radians, metres): the ray cost jumps at
        silhouettes, where a linearisation is no guide far away.
    duplicate_rotation, duplicate_translation : float
        Hypotheses closer than this to a better one are dropped when the bank is
        cut to ``keep`` (radians, metres), so that the bank stays diverse.
    mode_threshold : float
        Squared Mahalanobis distance (under a better mode's Laplace information)
        below which a hypothesis belongs to that mode; the default is the 0.999
        quantile of χ²₆.
    max_modes : int
        Modes the bank keeps from one touch to the next (their best hypotheses are
        carried even when other hypotheses score better), and reports at most.
    min_mode_weight : float
        Modes lighter than this are not reported in :attr:`PoseBelief.modes`.
    tolerance_rotation, tolerance_translation : float
        The tolerance of :attr:`PoseBelief.confidence` (radians; metres, at the
        frame origin): by default the success test, 5 degrees and 5 mm.
    confidence_threshold : float
        :attr:`PoseBelief.ambiguous` when the confidence is below this.
    fit_alpha : float
        Significance of the χ² test of fit (:func:`~activetouch.estimation.fit.fit_test`).
    fit_max_distance_sd : float
        Largest median distance of the contacts to the posed surface, noise s.d.
    fit_max_miss_depth_sd : float
        Largest depth of a missed ray's path inside the estimated object, in s.d.
        of that depth (the noise and the estimate's covariance there): a deeper miss
        fails the test of fit (:func:`~activetouch.estimation.fit.fit_test`).
    global_hypotheses : int
        Unknown orientation only (:meth:`PosePrior.unknown_orientation`): the size
        of the coarse bank drawn from the whole space, orientations spread evenly
        over SO(3), once ``global_start`` contacts are in.
    global_start : int
        Contacts before the coarse bank: fewer fix too little to rank thousands of
        poses.
    global_fresh : int
        Draws from the whole space at every other update while the confidence is
        below ``confidence_threshold``.
    global_survivors : int
        Draws from the whole space that go on to the ray likelihood after the
        pre-fit: the best by one evaluation of the objective.
    local_draws : int
        Draws around the previous update's modes (unknown orientation only; the renewed
        search draws about the modes whatever the prior), with
        s.d. ``local_rotation_sd`` (radians) and ``local_translation_sd`` (metres):
        the refinement stage of a coarse-to-fine search.
    coarse_noise : float
        Smallest contact s.d. (metres) with which the draws of an unknown orientation
        are pre-fitted and ranked, before the refinement at the sensor's own noise.
    anneal_iterations : int
        Known orientation, contacts more precise than ``coarse_noise``: the new draws
        first take this many Levenberg-Marquardt steps on the ray likelihood with the
        noise floored to ``coarse_noise``, then refine at the sensor's own. A sharp
        likelihood is flat (capped) a few noise s.d. from a basin, so draws would
        settle in the nearest wrong one; the wider likelihood leads them into the
        right one first. 0: off.
    prefit_contacts : int
        Contacts that the pre-fit of new draws, and the first pass of the ray
        likelihood, use at most, spread evenly over the acquisition order; the bank
        then finishes with ``max(2, iterations // 3)`` steps on every contact. A
        dense batch (a tactile array, a file of thousands) so costs about as much as
        that many contacts plus a few passes of the hypotheses that still weigh (the
        best ``keep``, and any within ``settle_nats`` of the best) over all of them.
        No effect up to this many contacts.
    outlier_rate : float
        The prior probability ε that a contact is false: stopped early, before the
        object, by something else (clutter, a cable, the table's edge). 0 turns the
        outlier model off (why 0.02: ``docs/scenes.md``). Above 0 each
        contact before its predicted surface is a mixture of the sensor model and a
        uniform density along its ray (``docs/estimators.md``), the rows are weighted
        by each contact's posterior of being true, and
        :attr:`PoseBelief.outlier_probabilities`
        reports each contact's posterior of being false.
    twin_tolerance : float
        Unknown orientation only: a near-symmetry of the model
        (:func:`~activetouch.objects.symmetry.near_symmetries`) whose median surface
        deviation is below this share of the contacts' median noise s.d. makes
        *twins*: at every update each mode's twins (the mode turned by it) join the
        bank and are refined with it, so a twin that few touches cannot tell apart
        is never lost, and the confidence of a tie between ``k`` of them reads about
        ``1/k``. The modes carried grow by ``max_modes`` per twin.
    max_twins : int
        Near-symmetries used at most (the best aligned first); 0 turns twins off.
    objective_test : bool
        Whether the test of fit also tests the best objective found against what the
        true pose would score (:mod:`~activetouch.estimation.fit`): a pose whose
        contacts each fit, but whose objective (missed rays that would hit it, contacts
        explained as false, rays that miss it) is far worse than the truth's would be,
        is not the posterior's mode, and its confidence is 0 (why: ``docs/stop.md``).
    recheck_draws : int
        The renewed search (``docs/stop.md``): when an update's confidence reaches
        ``recheck_threshold`` on a pose the search has not confirmed (a new best pose,
        or contacts grown ``recheck_growth``-fold since it last did), this many
        independent draws from the prior (from no orientation: the best
        ``global_survivors`` of them), every mode turned by half and quarter turns
        about the principal axes, and a quarter as many draws about the modes (s.d.
        ``local_rotation_sd``, ``local_translation_sd``) are refined with the bank
        before the estimate is reported. A basin found that scores better takes over; one close behind
        shares the confidence. 0 turns it off.
    recheck_threshold : float
        The confidence at which the renewed search runs.
    recheck_growth : float
        The factor by which the contacts must grow before a confirmed pose is searched again;
        1 searches at every update from ``recheck_threshold`` on: surer at the stop, at
        about six times the time (``docs/stop.md``).
    recheck_surer : float
        The factor by which the error probability the estimate states (1 - confidence)
        must fall since the search last confirmed it before it searches again, whether
        the pose moved or not: from 0.5 the default 5 searches again at 0.9, 0.98 and
        0.996 (not beyond 0.999), so a robot that stops at 0.9 or 0.99 acts on a searched
        estimate. 0 turns it off.
    slice_search : bool
        The slice check's search (``docs/stop.md``): when an update's confidence reaches
        ``recheck_threshold``, the objective is evaluated along each principal direction
        of the modes' covariances out to twice the tolerance, and the points where it is
        flatter than the Laplace Gaussian promised (beyond 2 s.d. and less than 2 nats up,
        or below the mode) are refined with the bank: a valley the mode's refinement never
        followed, or a basin at the tolerance's edge.
    slice_confidence : bool
        The slice check's confidence: each of those directions' standard deviation is
        widened until the Gaussian puts as much of the line's mass beyond the tolerance as
        the objective's slice does, and the confidence is counted with the widened
        covariances (never above the Laplace one; the reported covariance is unchanged).
    hold_ruled_out : bool
        In a library, whether the bank of an object all but ruled out (probability below
        one in a million) is left as it is until the contacts have grown
        ``recheck_growth``-fold since it last updated (``docs/twins.md``); its evidence is
        computed at every update either way. Off, it updates at every contact.
    symmetry : bool
        Whether poses equal up to the model's symmetry group
        (:attr:`ObjectModel.symmetry <activetouch.objects.model.ObjectModel.symmetry>`,
        declared or detected) are one pose: one mode, reported at the equivalent
        nearest the prior's rotation, a confidence counted up to the group, and a
        covariance with no variance about an axis of revolution, which is named free
        (``docs/symmetry.md``). Off, a symmetric part's confidence splits among its
        equivalents.
    """

    initial_hypotheses: int = 64
    keep: int = 16
    fresh: int = 16
    prefit_iterations: int = 5
    iterations: int = 10
    patience: int = 3
    settle_nats: float = 20.0
    min_cos: float = 0.3
    miss_penalty: float = 12.5
    soft_miss: bool = True
    cost_cap: float = 50.0
    max_rotation_step: float = 0.1
    max_translation_step: float = 0.01
    duplicate_rotation: float = math.radians(0.5)
    duplicate_translation: float = 0.0005
    mode_threshold: float = 22.458
    max_modes: int = 4
    min_mode_weight: float = 1e-3
    tolerance_rotation: float = math.radians(5.0)
    tolerance_translation: float = 0.005
    confidence_threshold: float = 0.9
    fit_alpha: float = 1e-3
    fit_max_distance_sd: float = 5.0
    fit_max_miss_depth_sd: float = 5.0
    global_hypotheses: int = 2048
    global_start: int = 5
    global_fresh: int = 128
    global_survivors: int = 48
    local_draws: int = 32
    local_rotation_sd: float = 0.15
    local_translation_sd: float = 0.015
    coarse_noise: float = 0.005
    anneal_iterations: int = 5
    prefit_contacts: int = 128
    outlier_rate: float = 0.02
    twin_tolerance: float = 0.5
    max_twins: int = 3
    objective_test: bool = True
    recheck_draws: int = 512
    recheck_threshold: float = 0.5
    recheck_growth: float = 1.5
    recheck_surer: float = 5.0
    slice_search: bool = True
    slice_confidence: bool = True
    hold_ruled_out: bool = True
    symmetry: bool = True

    def __post_init__(self) -> None:
        for name in (
            "initial_hypotheses",
            "keep",
            "max_modes",
            "global_start",
            "global_survivors",
            "prefit_contacts",
        ):
            as_positive_int(getattr(self, name), name)
        for name in (
            "fresh",
            "prefit_iterations",
            "iterations",
            "patience",
            "global_hypotheses",
            "global_fresh",
            "local_draws",
            "anneal_iterations",
            "max_twins",
            "recheck_draws",
        ):
            as_positive_int(getattr(self, name), name, minimum=0)
        for name in (
            "miss_penalty",
            "cost_cap",
            "max_rotation_step",
            "max_translation_step",
            "duplicate_rotation",
            "duplicate_translation",
            "settle_nats",
            "mode_threshold",
            "min_mode_weight",
            "tolerance_rotation",
            "tolerance_translation",
            "fit_alpha",
            "fit_max_distance_sd",
            "fit_max_miss_depth_sd",
            "local_rotation_sd",
            "local_translation_sd",
            "coarse_noise",
            "twin_tolerance",
        ):
            as_positive(getattr(self, name), name)
        if self.recheck_surer != 0.0 and not self.recheck_surer > 1.0:
            raise InputError(f"recheck_surer must be 0 (off) or above 1; received {self.recheck_surer!r}")
        if not 0.0 < self.recheck_threshold <= 1.0:
            raise InputError(f"recheck_threshold must be in (0, 1]; received {self.recheck_threshold!r}")
        if not self.recheck_growth >= 1.0:
            raise InputError(f"recheck_growth must be at least 1; received {self.recheck_growth!r}")
        if not 0.0 < self.confidence_threshold <= 1.0:
            raise InputError(
                f"confidence_threshold must be in (0, 1]; received {self.confidence_threshold!r}"
            )
        if not 0.0 <= self.outlier_rate < 0.5:
            raise InputError(
                "outlier_rate must be in [0, 0.5), the prior share of false contacts; "
                f"received {self.outlier_rate!r}"
            )
        if not 0.0 <= self.min_cos < 1.0:
            raise InputError(f"min_cos must be in [0, 1); received {self.min_cos!r}")

    @classmethod
    def build(cls, options: HypothesesOptions | None = None, **overrides: Any) -> HypothesesOptions:
        """Options from an optional base and keyword overrides, with a clear error."""
        return build_options(cls, options, overrides, "hypotheses")
