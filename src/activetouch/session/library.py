"""A session over a library of objects: which one is being touched, and its pose."""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import check_threshold
from ..errors import InputError
from ..estimation.library import LibraryBelief
from ..estimation.log import EvidenceLog
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from ..planning.proposal import Proposal
from ..spec import SessionSpec
from ..tracking.library import LibraryTracker
from . import checks
from .file import FORMAT, VERSION, read_session_file, upgraded_spec, write_json
from .touch import TouchSession

__all__ = ["LibrarySession"]

FloatArray = NDArray[np.float64]


class LibrarySession:
    """A session over a library of objects: which one is being touched, and its pose.

    The same touches go to one :class:`TouchSession` per model; the estimate is the
    belief over (object, pose), a :class:`~activetouch.estimation.library.LibraryBelief`
    (the posterior of each object from its bank's evidence, the most probable one's
    pose, a confidence that includes the object), and ``mi`` proposes the touch that
    tells objects and their modes apart
    (:class:`~activetouch.planning.planner.LibraryPlanner`).

    Parameters
    ----------
    models : sequence of ObjectModel
        Two or more objects, with distinct names.
    initial_pose : Pose or None
        As for :class:`TouchSession`: ``None`` with an unknown-orientation prior.
    **keywords
        Every other :class:`TouchSession` keyword (``prior``, ``criterion``, ``seed``,
        ``default_noise``, ...), shared by the library. The ``hypotheses`` estimator only.
    """

    def __init__(self, models: Any, initial_pose: Pose | None, **keywords: Any) -> None:
        models = list(models) if isinstance(models, (list, tuple)) else None
        if not models or len(models) < 2 or not all(isinstance(m, ObjectModel) for m in models):
            raise InputError("a library session needs two or more activetouch.ObjectModel objects")
        _check_library([m.name for m in models], keywords.get("estimator", "hypotheses"))
        self.sessions = tuple(TouchSession(m, initial_pose, **keywords) for m in models)

    @classmethod
    def from_spec(cls, spec: SessionSpec, models: Any = None) -> LibrarySession:
        """A library session from its contract, ``spec.mesh`` naming the meshes separated by commas."""
        if not isinstance(spec, SessionSpec):
            raise InputError(f"spec must be an activetouch.SessionSpec; received {type(spec).__name__}")
        names = spec.meshes
        if len(names) < 2:
            raise InputError(f"a library session needs two or more meshes; the spec names {spec.mesh!r}")
        if models is None:
            models = [ObjectModel.load(name, scale_to=spec.scale_to) for name in names]
        if len(models) != len(names):
            raise InputError(f"the spec names {len(names)} meshes; received {len(models)} models")
        _check_library([m.name for m in models], spec.estimator)
        session = cls.__new__(cls)
        session.sessions = tuple(
            TouchSession.from_spec(replace(spec, mesh=name), model)
            for name, model in zip(names, models, strict=True)
        )
        return session

    @property
    def spec(self) -> SessionSpec:
        """The library's contract: the first object's with every mesh named."""
        return replace(self.sessions[0].spec, mesh=",".join(s.spec.mesh for s in self.sessions))

    @property
    def names(self) -> tuple[str, ...]:
        """The objects' names, in the library's order."""
        return tuple(s.model.name for s in self.sessions)

    @property
    def contacts(self) -> FloatArray:
        """Contacts so far, world frame, metres, shape (n, 3)."""
        return self.sessions[0].contacts

    @property
    def misses(self) -> int:
        """How many rays were reported as missing the object: ``len(missed_rays)``."""
        return self.sessions[0].misses

    @property
    def missed_rays(self) -> FloatArray:
        """The rays reported as missing the object, world frame: origin then unit direction, shape (k, 6)."""
        return self.sessions[0].missed_rays

    @property
    def estimate(self) -> LibraryBelief | None:
        """The belief over (object, pose), ``None`` before three usable contacts.

        Each object's evidence is over its bank's modes and every other bank's, refitted
        to it (:func:`~activetouch.estimation.hypotheses.library_evidence`); computed once
        per update (:class:`~activetouch.tracking.LibraryTracker`).
        """
        return self._tracker().belief

    def _tracker(self) -> LibraryTracker:
        """The library's tracker over its sessions' trackers (rebuilt when a session is)."""
        trackers = tuple(s.tracker for s in self.sessions)
        cached = getattr(self, "_library", None)
        if cached is None or cached.trackers != trackers:
            self._library = LibraryTracker(trackers, self.names)
        return self._library

    @property
    def model(self) -> ObjectModel:
        """The most probable object's model (the first object's before an estimate)."""
        estimate = self.estimate
        return self.sessions[0 if estimate is None else estimate.best].model

    @property
    def pose(self) -> Pose:
        """The most probable object's pose, or the initial pose before the first estimate."""
        estimate = self.estimate
        return estimate.pose if estimate is not None else self.sessions[0].pose

    def summary(self) -> dict[str, Any]:
        """``contacts``, ``misses``, ``estimate`` (:meth:`LibraryBelief.to_dict`, or ``None``),
        and ``done`` (:meth:`done`) at ``stop_at``."""
        estimate = self.estimate
        return {
            "contacts": len(self.contacts),
            "misses": self.misses,
            "estimate": None if estimate is None else estimate.to_dict(),
            "stop_at": self.sessions[0].tracker.hypotheses_options.confidence_threshold,
            "done": self._tracker().done(),
        }

    def done(self, threshold: float | None = None) -> bool:
        """Whether the robot may stop: the most probable object *and* its pose are right
        with at least ``threshold`` (default ``hypotheses_options.confidence_threshold``)."""
        return self._tracker().done(None if threshold is None else check_threshold(threshold))

    def _each(self, method: str, *args: Any, **kwargs: Any) -> LibraryBelief | None:
        """Call ``method`` on every object's session; the first validates, and a later refusal
        (a contact far from that object's mesh) leaves every session as it was."""
        # Every session holds the same evidence: the first's, copied, is the library's (to_dict shares lists).
        before = copy.deepcopy(self.sessions[0].evidence.to_dict())
        self._tracker().rule_out()  # as a simulated identification does, at the same updates
        for k, session in enumerate(self.sessions):
            try:
                getattr(session, method)(*args, **kwargs)
            except InputError:
                # The sessions that took it take it back: the library as it was, replayed in step.
                if k:
                    self._replay(EvidenceLog.from_dict(before, "the library"))
                raise
        return self.estimate

    def add_contact(self, point: Any, noise: float | None = None, **keywords: Any) -> LibraryBelief | None:
        """:meth:`TouchSession.add_contact` for every object."""
        return self._each("add_contact", point, noise, **keywords)

    def add_contacts(self, points: Any, noise: Any = None, **keywords: Any) -> LibraryBelief | None:
        """:meth:`TouchSession.add_contacts` for every object."""
        return self._each("add_contacts", points, noise, **keywords)

    def add_miss(self, origin: Any, direction: Any) -> LibraryBelief | None:
        """:meth:`TouchSession.add_miss` for every object."""
        return self._each("add_miss", origin, direction)

    def add_misses(self, origins: Any, directions: Any) -> LibraryBelief | None:
        """:meth:`TouchSession.add_misses` for every object."""
        return self._each("add_misses", origins, directions)

    def retract(self, index: int, kind: str = "contact") -> LibraryBelief | None:
        """:meth:`TouchSession.retract` for every object: the library replays the rest in step."""
        first = self.sessions[0]
        index = checks.checked_retraction(index, kind, len(first.contacts), first.misses)
        return self._replay(first.evidence.without(kind, index))

    def _replay(self, evidence: EvidenceLog) -> LibraryBelief | None:
        """Every object's session anew, taking ``evidence`` in step (:meth:`LibraryTracker.replay`)."""
        self.sessions = tuple(TouchSession.from_spec(s.spec, s.model) for s in self.sessions)
        return self._tracker().replay(evidence)

    def propose(self) -> Proposal:
        """The next touch on the belief over (object, pose); a random ray before the first estimate."""
        first = self.sessions[0]
        return self._tracker().propose(np.random.default_rng([first.seed, len(self.contacts), self.misses]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready state: the library's spec, each model's identity and the evidence."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "spec": self.spec.to_dict(),
            "models": [
                {**s.source, "name": s.model.name, "faces": len(s.model.faces)} for s in self.sessions
            ],
            **self.sessions[0].evidence.to_dict(),
        }

    def save(self, path: str | Path) -> Path:
        """Write the library session to a JSON file (atomically)."""
        return write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path, models: Any = None) -> LibrarySession:
        """Read a library session saved by :meth:`save` (models reloaded from their sources if not given)."""
        file = Path(path)
        data = read_session_file(file)
        if "models" not in data:
            raise InputError(f"{file}: a session of one object; load it with TouchSession.load")
        spec = SessionSpec.from_dict(upgraded_spec(data))
        sources = data["models"]
        if models is None:
            models = [ObjectModel.load(s["mesh"], scale_to=s.get("scale_to")) for s in sources]
        session = cls.from_spec(spec, models)
        cls._replay(session, EvidenceLog.from_dict(data, str(file)))
        return session


def _check_library(names: list[str], estimator: str) -> None:
    """A library's objects need distinct names, and the estimator whose evidence compares."""
    if estimator != "hypotheses":
        raise InputError("a library session needs the hypotheses estimator: it compares the banks' evidence")
    if len(set(names)) != len(names):
        raise InputError(f"the objects of a library need distinct names; received {', '.join(names)}")
