"""The tracker: where the evidence, the estimator and the planner of one object meet.

A robot's session (:class:`~activetouch.session.TouchSession`), a simulated episode
(:mod:`activetouch.experiment.episode`) and identification over a library
(:mod:`.library`) all drive a :class:`Tracker`, so the simulation runs the robot's
code path by construction: the same log, the same estimator adapter, the same
planner (whose belief model turns the estimate into what it scores), the same proposal.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..estimation.bank_options import HypothesesOptions
from ..estimation.belief import PoseBelief
from ..estimation.estimators import estimator_info, make_estimator
from ..estimation.information import ContactNormals
from ..estimation.log import EvidenceLog
from ..estimation.prior import Prior
from ..estimation.registration import RegistrationResult
from ..estimation.tiqf import TIQFOptions
from ..objects.model import ObjectModel
from ..planning.options import PlannerOptions
from ..planning.planner import NextBestTouch, RandomTouch, make_planner
from ..planning.proposal import Proposal

__all__ = ["Estimate", "Tracker"]

FloatArray = NDArray[np.float64]
#: What an estimator gives: the bank's belief, TIQF's registration, or nothing yet.
Estimate = PoseBelief | RegistrationResult | None


class Tracker:
    """One object's evidence log, its estimator and its planner, and the estimate between them.

    Parameters
    ----------
    model : ObjectModel
    prior : Prior
        The prior the estimator starts from and the planner plans with (a resting prior
        already bound to ``model``).
    estimator : {"hypotheses", "tiqf"}
    policy : str
        The planner's policy: a criterion, ``"mi"`` or ``"random"``.
    n_candidates : int
        Candidate rays per proposal.
    tiqf_options, hypotheses_options : TIQFOptions, HypothesesOptions
        The estimators' options; the planner's look-ahead shares them.
    default_noise : float
        The s.d. (m) of a contact logged without one, and the look-ahead's.
    seed : int
        The seed of the estimator's draws.
    probe_radius : float
        The fingertip's radius (m), the estimator's and the planner's; 0 is the point probe.
    planner_options : PlannerOptions, optional
        The planner's choices; its ``belief="auto"`` is the estimator's. What the planner
        is given besides (the noise, the estimator's options, the radius, and the
        prior's table, through which no ray is proposed) is the tracker's.
    log : EvidenceLog, optional
        The log to add to; a new one by default. Trackers of a library share one.
    """

    def __init__(
        self,
        model: ObjectModel,
        prior: Prior,
        *,
        estimator: str,
        policy: str,
        n_candidates: int,
        tiqf_options: TIQFOptions,
        hypotheses_options: HypothesesOptions,
        default_noise: float,
        seed: int,
        probe_radius: float = 0.0,
        planner_options: PlannerOptions | None = None,
        log: EvidenceLog | None = None,
    ) -> None:
        self.model = model
        self.prior = prior
        self.tiqf_options = tiqf_options
        self.hypotheses_options = hypotheses_options
        self.default_noise = default_noise
        self.seed = seed
        self.probe_radius = probe_radius
        self.info = estimator_info(estimator)
        self.log = log if log is not None else EvidenceLog()
        self.estimator = make_estimator(
            estimator,
            model,
            prior,
            tiqf_options=tiqf_options,
            hypotheses_options=hypotheses_options,
            default_noise=default_noise,
            seed=seed,
            probe_radius=probe_radius,
        )
        # The planner looks ahead with the estimator's likelihood, up to the same symmetry.
        self._planning: dict[str, Any] = {
            "options": (planner_options or PlannerOptions()).resolved(self.info.belief),
            "noise": default_noise,
            "tiqf_options": tiqf_options,
            "hypotheses_options": hypotheses_options,
            "probe_radius": probe_radius,
            "support_plane": prior.support_plane,
        }
        self._n_candidates = n_candidates
        self.planner: NextBestTouch | RandomTouch = make_planner(
            model, policy, n_candidates, **self._planning
        )
        self._fallback: NextBestTouch | RandomTouch | None = None
        self.estimate: Estimate = None
        #: Set by a library whose other objects explain the touches far better: the bank is
        #: left as it is until the contacts grow (:meth:`refresh`).
        self.ruled_out = False
        #: The contacts at the bank's last update.
        self._updated_at = 0

    @property
    def belief(self) -> PoseBelief | None:
        """The estimate where it is the bank's belief (with modes and a confidence), else ``None``."""
        return self.estimate if isinstance(self.estimate, PoseBelief) else None

    @property
    def fallback(self) -> NextBestTouch | RandomTouch:
        """A random planner with the same candidates, for when the policy's rays keep missing."""
        if self._fallback is None:
            self._fallback = make_planner(self.model, "random", self._n_candidates, **self._planning)
        return self._fallback

    def done(self, threshold: float | None = None) -> bool:
        """Whether a robot may stop and act: the estimate's confidence reaches ``threshold``.

        ``threshold`` defaults to the estimator's ``confidence_threshold`` (0.9). Nothing
        is done before the first estimate; TIQF has no confidence to stop on (the
        session refuses to ask).
        """
        belief = self.belief
        limit = self.hypotheses_options.confidence_threshold if threshold is None else threshold
        return belief is not None and belief.confidence >= limit

    def update(self) -> Estimate:
        """Estimate from all the evidence in the log (:meth:`refresh`), and mark the update in it."""
        self.refresh()
        self.log.mark_update()
        return self.estimate

    def refresh(self) -> Estimate:
        """Estimate from all the evidence in the log, unless the object is all but ruled out.

        A library's object that others explain far better (:attr:`ruled_out`) keeps its
        estimate until the contacts have grown ``recheck_growth``-fold since its bank last
        updated (``hold_ruled_out``); it then updates, renewing its search. Its evidence in
        the library is still computed at every update, over every bank's modes refitted to
        it (:func:`~activetouch.estimation.hypotheses.library_evidence`), so it can come back.
        """
        contacts = len(self.log.contacts)
        opts = self.hypotheses_options
        held = opts.hold_ruled_out and self.ruled_out and self.estimate is not None
        if held and contacts < opts.recheck_growth * self._updated_at:
            return self.estimate
        self.estimate = self.estimator.update(self.log, ruled_out=self.ruled_out)
        self._updated_at = contacts
        return self.estimate

    def add_contact(self, *values: Any) -> Estimate:
        """Log one contact (:meth:`EvidenceLog.add_contact`'s values, checked already) and update."""
        self.log.add_contact(*values)
        return self.update()

    def add_miss(self, origin: FloatArray, direction: FloatArray) -> Estimate:
        """Log a missed ray; update where the estimator learns from misses."""
        self.log.add_miss(origin, direction)
        return self.update() if self.estimator.uses_misses else self.estimate

    def replay(self, evidence: EvidenceLog) -> Estimate:
        """Take the evidence of a log in its order, updating where that log was updated.

        The bank is incremental: replaying the evidence in its order, with its updates
        where they came, reproduces it exactly. TIQF registers all contacts at once, so
        it needs only the last update.
        """
        marks = set(evidence.updates)
        for count, (kind, values) in enumerate(evidence.events(), start=1):
            if kind == "c":
                self.log.add_contact(*values)
            else:
                self.log.add_miss(*values)
            if (self.estimator.uses_misses and count in marks) or count == len(evidence):
                self.update()
        return self.estimate

    def normals(self) -> ContactNormals | None:
        """The contacts' measured normals for the planner (``None`` without normals)."""
        normals, sd = self.log.normals, self.log.normal_noise
        return None if normals is None or sd is None else ContactNormals(normals, sd)

    def propose(
        self, rng: np.random.Generator, *, fallback: bool = False, compare: tuple[str, ...] = ()
    ) -> Proposal:
        """The next touch on the estimate: the policy's (or, with ``fallback``, a random one).

        ``compare`` names criteria whose choices among the same candidates are recorded
        (:attr:`Proposal.choices`). Before the first estimate, a random ray aimed where
        the prior lets the object be.
        """
        if self.estimate is None:
            cands = self.planner.sampler.aim(self.prior, rng)
            return Proposal(
                cands.origins[0], cands.directions[0], cands.contacts[0], 0.0, 0, "random", cands, np.zeros(1)
            )
        planner = self.fallback if fallback else self.planner
        return planner.propose(
            self.estimate,
            self.log.contacts,
            rng,
            prior=self.prior,
            compare=compare,
            normals=self.normals(),
        )
