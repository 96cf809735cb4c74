"""The touch session: the loop a robot integrator closes, one contact at a time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import check_threshold
from ..errors import InputError
from ..estimation.bank_options import HypothesesOptions
from ..estimation.hypotheses import PoseBelief
from ..estimation.log import EvidenceLog
from ..estimation.prior import Prior
from ..estimation.tiqf import RegistrationResult, TIQFOptions
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from ..planning.options import PlannerOptions
from ..planning.planner import DEFAULT_CRITERION
from ..planning.proposal import Proposal
from ..spec import DEFAULT_NOISE, SessionSpec
from ..tracking.tracker import Tracker
from . import checks
from .file import FORMAT, VERSION, read_one_object, read_session_file, write_json
from .intake import EvidenceIntake

__all__ = ["TouchSession"]

FloatArray = NDArray[np.float64]


class TouchSession(EvidenceIntake):
    """State of one object being touched: contacts, estimate, next proposal.

    Every keyword but the last four is a field of the session contract,
    :class:`~activetouch.spec.SessionSpec`, and documented there; :meth:`from_spec`
    builds a session from one, and :attr:`spec` gives it back. The command line and
    the service build their sessions the same way. The evidence, the estimator and the
    planner meet in the session's :class:`~activetouch.tracking.Tracker`.

    Parameters
    ----------
    model : ObjectModel
        The object.
    initial_pose : Pose or None
        A rough pose (from vision, say), world frame; ``None`` with an
        unknown-orientation ``prior`` (:meth:`PosePrior.unknown_orientation`).
    tolerance : (float, float), optional
        The tolerance of the estimate's confidence, (rotation radians, frame-origin
        metres); default the success test, 5 degrees and 5 mm. A shorthand for
        ``hypotheses_options``' ``tolerance_rotation`` and ``tolerance_translation``.
    evidence : EvidenceLog, optional
        Evidence to start from (values already validated), taken in its order as
        if it came one event at a time; :meth:`load` uses it.
    source : dict, optional
        How to reload the model (``{"mesh": path, "scale_to": value}``); stored by
        :meth:`save`. Default: the model's own :attr:`~ObjectModel.source`.
    planner_options : PlannerOptions or dict, optional
        The planner's choices (:class:`~activetouch.planning.PlannerOptions`), or a
        dict of its fields, the sampler's flat among them (``{"workspace": (lo, hi),
        "max_incidence_deg": 70}``).
    """

    def __init__(
        self,
        model: ObjectModel,
        initial_pose: Pose | None,
        *,
        estimator: str = "hypotheses",
        prior: Prior | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        criterion: str = DEFAULT_CRITERION,
        n_candidates: int = 100,
        seed: int = 0,
        default_noise: float = DEFAULT_NOISE,
        check_units: bool = True,
        tiqf_options: TIQFOptions | None = None,
        planner_options: PlannerOptions | dict[str, Any] | None = None,
        source: dict[str, Any] | None = None,
        evidence: EvidenceLog | None = None,
        tolerance: tuple[float, float] | None = None,
        probe_radius: float = 0.0,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        options = checks.with_tolerance(hypotheses_options or HypothesesOptions(), tolerance)
        self.source = dict(source) if source else dict(model.source)
        spec = SessionSpec(
            mesh=str(self.source.get("mesh") or model.name),
            scale_to=self.source.get("scale_to"),
            initial_pose=initial_pose,
            prior=prior,
            estimator=estimator,
            criterion=criterion,
            n_candidates=n_candidates,
            seed=seed,
            default_noise=default_noise,
            check_units=check_units,
            hypotheses_options=options,
            tiqf_options=tiqf_options if tiqf_options is not None else TIQFOptions(),
            planner_options=PlannerOptions.build(None, **(planner_options or {}))
            if not isinstance(planner_options, PlannerOptions)
            else planner_options,
            probe_radius=probe_radius,
            symmetry=model.declared_symmetry,
        )
        self._start(model, spec, evidence)

    @classmethod
    def from_spec(
        cls, spec: SessionSpec, model: ObjectModel | None = None, *, evidence: EvidenceLog | None = None
    ) -> TouchSession:
        """A session from its contract; the model is loaded from ``spec.mesh`` unless given."""
        if not isinstance(spec, SessionSpec):
            raise InputError(f"spec must be an activetouch.SessionSpec; received {type(spec).__name__}")
        if len(spec.meshes) > 1:
            raise InputError(
                f"the spec names {len(spec.meshes)} meshes: a library session (LibrarySession.from_spec, "
                "or open_session)"
            )
        if model is None:
            model = ObjectModel.load(spec.mesh, scale_to=spec.scale_to)
        session = cls.__new__(cls)
        session.source = {**model.source, "mesh": model.source.get("mesh") or spec.mesh}
        cls._start(session, model, spec, evidence)
        return session

    @property
    def spec(self) -> SessionSpec:
        """The session's contract: everything that determines it but its evidence."""
        return self._spec

    def _start(self, model: ObjectModel, spec: SessionSpec, evidence: EvidenceLog | None) -> None:
        if spec.symmetry != model.declared_symmetry:
            # The spec's declaration, on a copy: a shared model (the service's) stays as it was.
            model = model.with_symmetry(spec.symmetry)
        initial_pose, prior = checks.session_prior(spec, model)
        self._spec = spec
        self.model = model
        self.initial_pose = initial_pose
        self.prior = prior
        self.tracker = Tracker(
            model,
            prior,
            estimator=spec.estimator,
            policy=spec.criterion,
            n_candidates=spec.n_candidates,
            tiqf_options=spec.tiqf_options,
            hypotheses_options=spec.hypotheses_options,
            default_noise=spec.default_noise,
            seed=spec.seed,
            probe_radius=spec.probe_radius,
            planner_options=spec.planner_options,
        )
        if evidence is not None:
            self.tracker.replay(evidence)

    # The spec's fields, read where the session is used.
    estimator = property(lambda self: self._spec.estimator)
    criterion = property(lambda self: self._spec.criterion)
    n_candidates = property(lambda self: self._spec.n_candidates)
    seed = property(lambda self: self._spec.seed)
    default_noise = property(lambda self: self._spec.default_noise)
    check_units = property(lambda self: self._spec.check_units)
    probe_radius = property(lambda self: self._spec.probe_radius)
    hypotheses_options = property(lambda self: self._spec.hypotheses_options)
    tiqf_options = property(lambda self: self._spec.tiqf_options)
    planner_options = property(lambda self: self._spec.planner_options)
    planner = property(lambda self: self.tracker.planner)

    @property
    def contacts(self) -> FloatArray:
        """Contacts so far, world frame, metres, shape (n, 3)."""
        return self.tracker.log.contacts

    @property
    def misses(self) -> int:
        """How many rays were reported as missing the object: ``len(missed_rays)``."""
        return self.tracker.log.misses

    @property
    def missed_rays(self) -> FloatArray:
        """The rays reported as missing the object, world frame: origin then unit direction, shape (k, 6)."""
        return self.tracker.log.missed_rays

    @property
    def noise(self) -> FloatArray | None:
        """Per-contact standard deviations (m), or ``None`` when no contact gave one."""
        return self.tracker.log.noise(self.default_noise)

    @property
    def evidence(self) -> EvidenceLog:
        """The session's evidence in the order it came (read it; add through the session)."""
        return self.tracker.log

    @property
    def estimate(self) -> PoseBelief | RegistrationResult | None:
        """The latest estimate (``None`` before three usable contacts).

        A :class:`~activetouch.estimation.hypotheses.PoseBelief` (6x6 covariance, hypotheses,
        ambiguity) with the ``hypotheses`` estimator, a
        :class:`~activetouch.estimation.tiqf.RegistrationResult` (4x4 quaternion covariance)
        with ``tiqf``.
        """
        return self.tracker.estimate

    def summary(self) -> dict[str, Any]:
        """The session's state as JSON: ``contacts`` and ``misses`` (counts), ``estimate``,
        and with the ``hypotheses`` estimator ``done`` (:meth:`done`) at ``stop_at``.

        ``estimate`` is ``None`` before three usable contacts, otherwise the estimate's
        own ``to_dict()`` (:meth:`PoseBelief.to_dict
        <activetouch.estimation.hypotheses.PoseBelief.to_dict>` or
        :meth:`RegistrationResult.to_dict
        <activetouch.estimation.tiqf.RegistrationResult.to_dict>`). ``activetouch
        estimate --json`` and the service's ``/estimate`` print exactly this.
        """
        estimate = self.estimate
        out: dict[str, Any] = {
            "contacts": len(self.contacts),
            "misses": self.misses,
            "estimate": None if estimate is None else estimate.to_dict(),
        }
        if self.tracker.info.modes:  # an estimator with a confidence to stop on
            out["stop_at"] = self.tracker.hypotheses_options.confidence_threshold
            out["done"] = self.tracker.done()
        return out

    def done(self, threshold: float | None = None) -> bool:
        """Whether the robot may stop touching and act on :attr:`pose`.

        True once the latest estimate's confidence (the posterior mass within the
        tolerance) reaches ``threshold``: by default ``hypotheses_options.
        confidence_threshold`` (0.9). Among sessions that stop this way, the share
        whose pose is within the tolerance should be at least the threshold; the
        measurements are in docs/stop.md.

        Raises
        ------
        InputError
            A threshold outside (0, 1], or the ``tiqf`` estimator (it has no confidence).
        """
        if not self.tracker.info.modes:
            raise InputError("the tiqf estimator has no confidence to stop on: use estimator='hypotheses'")
        return self.tracker.done(None if threshold is None else check_threshold(threshold))

    @property
    def pose(self) -> Pose:
        """Current pose estimate, or the initial pose before the first estimate."""
        estimate = self.estimate
        return estimate.pose if estimate is not None else self.initial_pose

    def _take_contacts(
        self, rows: list[checks.Contact], *, single: bool
    ) -> PoseBelief | RegistrationResult | None:
        """Log checked contacts with one update; those on a resting prior's table as misses."""
        table = checks.on_table(rows, self.prior, self.default_noise, self.probe_radius, single=single)
        if self.check_units and not np.all(table):
            points = np.array([row[0] for k, row in enumerate(rows) if not table[k]])
            what = "the contact" if single else "the contacts"
            checks.check_units(self.model, self.prior, self.initial_pose, points, what)
        log = self.tracker.log
        for k, row in enumerate(rows):
            if table[k]:
                log.add_miss(row[2], row[3])
            else:
                log.add_contact(*row)
        if rows:
            self.tracker.update()
        return self.estimate

    def _take_misses(self, rays: list[tuple[Any, Any]]) -> PoseBelief | RegistrationResult | None:
        for ray in rays:
            self.tracker.log.add_miss(*ray)
        if rays and self.tracker.estimator.uses_misses:
            self.tracker.update()
        return self.estimate

    def _take_retraction(self, kind: str, index: int) -> PoseBelief | RegistrationResult | None:
        self._start(self.model, self.spec, self.tracker.log.without(kind, index))
        return self.estimate

    def propose(self) -> Proposal:
        """The next touch: the planner's choice, or a random ray before the first estimate.

        Before the first estimate the ray is aimed at a pose drawn from the prior
        (:meth:`~activetouch.planning.candidates.CandidateSampler.aim`); its
        ``predicted_contact`` is where it touches the object at that draw.
        """
        return self.tracker.propose(np.random.default_rng([self.seed, len(self.contacts), self.misses]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready state: the spec, the model's identity and the evidence (the estimate is
        recomputed on load, identically)."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "spec": self.spec.to_dict(),
            "model": {**self.source, "name": self.model.name, "faces": len(self.model.faces)},
            **self.tracker.log.to_dict(),
        }

    def save(self, path: str | Path) -> Path:
        """Write the session to a JSON file (atomically)."""
        return write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path, model: ObjectModel | None = None) -> TouchSession:
        """Read a session saved by :meth:`save`; the model is reloaded from its source if not given."""
        file = Path(path)
        data = read_session_file(file)
        if "models" in data:
            raise InputError(f"{file}: a session over a library of objects; load it with LibrarySession.load")
        try:
            spec, model, source, evidence = read_one_object(data, file, model)
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"{file}: a damaged session file ({type(exc).__name__}: {exc})") from None
        session = cls.__new__(cls)
        session.source = source
        cls._start(session, model, spec, evidence)
        return session
