"""Which object: the belief over (object, pose) from one tracker per library object, and its touch."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..estimation.belief import PoseBelief
from ..estimation.hypotheses import library_evidence
from ..estimation.library import LibraryBelief, library_belief
from ..estimation.log import EvidenceLog
from ..planning.library import LibraryPlanner
from ..planning.models import TIQFModel
from ..planning.proposal import Proposal
from .tracker import Tracker

__all__ = ["RULED_OUT", "LibraryTracker"]

#: An object whose probability is below this is all but ruled out: its bank waits for the
#: contacts to grow. One in a million: it can still come back, as every bank's modes are
#: refitted to it at every update.
RULED_OUT = 1e-6


class LibraryTracker:
    """The trackers of a library's objects, which take the same touches, and the belief over them.

    Each object's evidence is over its bank's modes and every other bank's, refitted to
    it (:func:`~activetouch.estimation.hypotheses.library_evidence`), computed once per
    update of the trackers; ``mi`` proposes the touch that tells objects and their
    modes apart (:class:`~activetouch.planning.planner.LibraryPlanner`).

    Parameters
    ----------
    trackers : sequence of Tracker
        One per object, in the library's order, with the ``hypotheses`` estimator and
        the same evidence (one shared log, or equal copies of it).
    names : sequence of str
        The objects' names.
    """

    def __init__(self, trackers: Sequence[Tracker], names: Sequence[str]) -> None:
        self.trackers = tuple(trackers)
        self.names = tuple(names)
        self._belief: tuple[tuple[object, ...], LibraryBelief] | None = None

    def update(self) -> LibraryBelief | None:
        """Update every tracker once on the shared log (marked once), and return the belief."""
        first = self.trackers[0]
        self.rule_out()
        for tracker in self.trackers:
            tracker.refresh()
        first.log.mark_update()
        return self.belief

    def rule_out(self) -> None:
        """Mark the objects that the belief of the trackers' estimates all but rules out
        (probability below :data:`RULED_OUT`): their banks wait for the contacts to grow
        (:meth:`Tracker.refresh`). Before an estimate, none."""
        belief = self.belief
        for k, tracker in enumerate(self.trackers):
            tracker.ruled_out = belief is not None and bool(belief.probabilities[k] < RULED_OUT)

    def replay(self, evidence: EvidenceLog) -> LibraryBelief | None:
        """Take a library's evidence in its order into every tracker's own log, updating all of
        them where it was updated, each object ruled out as it was then: a saved or retracted
        library session is the one that took its evidence live."""
        marks = set(evidence.updates)
        for count, (kind, values) in enumerate(evidence.events(), start=1):
            for tracker in self.trackers:
                (tracker.log.add_contact if kind == "c" else tracker.log.add_miss)(*values)
            if count in marks or count == len(evidence):
                self.rule_out()
                for tracker in self.trackers:
                    tracker.update()
                # The belief on the evidence of this update, as a live library answers with it:
                # the next update rules out by it, not by a belief on the evidence since.
                _ = self.belief
        return self.belief

    @property
    def belief(self) -> LibraryBelief | None:
        """The belief over (object, pose); ``None`` while any object has no estimate."""
        beliefs = [t.estimate for t in self.trackers]
        if any(b is None for b in beliefs):
            return None
        # A new estimate is a new object: the belief is the one of the trackers' last updates
        # (the cached belief holds them, so their ids stay theirs), whatever came after them.
        key = tuple(id(b) for b in beliefs)
        log = self.trackers[0].log
        if self._belief is not None and self._belief[0] == key:
            return self._belief[1]
        assert all(isinstance(b, PoseBelief) for b in beliefs)  # the library needs the bank
        first = self.trackers[0]
        options = first.hypotheses_options
        log_z = library_evidence(
            [t.model for t in self.trackers],
            beliefs,  # type: ignore[arg-type]
            first.prior,
            log.touches(first.default_noise),
            options,
            first.probe_radius,
        )
        belief = library_belief(
            self.names,
            tuple(beliefs),  # type: ignore[arg-type]
            confidence_threshold=options.confidence_threshold,
            log_evidence=log_z,
        )
        self._belief = (key, belief)
        return belief

    def done(self, threshold: float | None = None) -> bool:
        """Whether a robot may stop: the object *and* its pose are right with at least
        ``threshold`` (default the estimators' ``confidence_threshold``)."""
        belief = self.belief
        if belief is None:
            return False
        return belief.confidence >= (belief.confidence_threshold if threshold is None else threshold)

    def propose(self, rng: np.random.Generator) -> Proposal:
        """The next touch on the belief over (object, pose); a random ray before the first estimate."""
        belief = self.belief
        first = self.trackers[0]
        if belief is None:
            return first.propose(rng)
        if isinstance(first.planner.scoring, TIQFModel):
            raise InputError("a library session plans on the 6-D belief or the mixture; not the TIQF belief")
        planner = LibraryPlanner([t.planner for t in self.trackers])
        return planner.propose(belief, first.log.contacts, rng, prior=first.prior, normals=first.normals())
