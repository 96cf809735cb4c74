"""Touch sessions: the loop a robot integrator closes, one contact at a time."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validation import MAX_COORDINATE, as_float_array, as_positive, check_finite, check_magnitude
from .errors import InputError, TableContactWarning
from .estimation.estimators import estimator_info, make_estimator
from .estimation.evidence import DEFAULT_NORMAL_NOISE, check_contact_on_ray, check_ray, valid_rays
from .estimation.hypotheses import HypothesesOptions, PoseBelief, as_registration, library_evidence
from .estimation.information import ContactNormals
from .estimation.library import LibraryBelief, library_belief
from .estimation.log import EvidenceLog
from .estimation.prior import PosePrior, RestingPrior, UnknownOrientationPrior
from .estimation.tiqf import RegistrationResult, TIQFOptions
from .files import pose_from_dict
from .frames import check_contact_units, check_contacts_in_box
from .geometry.pose import Pose
from .objects.model import ObjectModel
from .planning.planner import (
    DEFAULT_CRITERION,
    LibraryPlanner,
    NextBestTouch,
    Proposal,
    RandomTouch,
    make_planner,
)
from .spec import DEFAULT_NOISE, SessionSpec

__all__ = ["LibrarySession", "TouchSession", "check_contact_units", "open_session"]

FloatArray = NDArray[np.float64]
FORMAT = "activetouch-session"
#: Version 4 (0.5.0) saves the twins; version 3 (0.4.0)
#: the outlier model and the anneal; version 2 holds the spec; version 1 files (the fields
#: flat) still load.
VERSION = 4
#: Options that came with versions 3 and 4 and change estimates or proposals, with the
#: values that reproduce a file saved before them: it reloads with the estimate (and the
#: proposal) it was saved with.
_BEFORE_VERSION_3 = {"outlier_rate": 0.0, "anneal_iterations": 0}
_BEFORE_VERSION_4 = {"max_twins": 0}


class TouchSession:
    """State of one object being touched: contacts, estimate, next proposal.

    Every keyword is a field of the session contract, :class:`~activetouch.spec.SessionSpec`
    (documented there); :meth:`from_spec` builds a session from one, and
    :attr:`spec` gives it back. The command line and the service build their
    sessions the same way.

    Parameters
    ----------
    model : ObjectModel
        The object.
    initial_pose : Pose or None
        A rough pose (from vision, say), world frame; ``None`` with an
        unknown-orientation ``prior`` (:meth:`PosePrior.unknown_orientation`), for
        global localization.
    estimator : {"hypotheses", "tiqf"}
        ``"hypotheses"`` (default): the bank of hypotheses with the ray likelihood,
        the prior and missed rays (:mod:`activetouch.estimation.hypotheses`); ``"tiqf"``: the
        paper's registration from the initial pose.
    prior : PosePrior, optional
        Uncertainty of ``initial_pose`` for the ``hypotheses`` estimator (its pose
        must be ``initial_pose``); default the paper's uniform ±30 deg / ±50 mm
        (:meth:`PosePrior.uniform`). An unknown-orientation prior needs no
        initial pose, and the ``hypotheses`` estimator.
    hypotheses_options : HypothesesOptions, optional
        Options of the ``hypotheses`` estimator.
    criterion : str
        Planner criterion (default ``"dopt"``; ``"kl"``, ..., ``"mi"`` or ``"random"``).
        With the ``hypotheses`` estimator it scores the 6-D belief, with ``tiqf`` the
        paper's 4x4 quaternion belief (``planner_options={"belief": ...}`` overrides).
    n_candidates : int
        Candidate rays per proposal.
    seed : int
        Seed of the proposals: the proposal after ``n`` contacts and ``k``
        reported misses uses the stream ``(seed, n, k)``, so a reloaded session
        proposes exactly the same ray, and a miss (:meth:`add_miss`) changes it.
        Also the seed of the ``hypotheses`` estimator's draws.
    default_noise : float
        Standard deviation (m) of a contact added without one (default 5 mm).
    check_units : bool
        Reject contacts far from the mesh at the initial pose (see
        :func:`check_contact_units`).
    tiqf_options : TIQFOptions, optional
        Options of the ``tiqf`` estimator and of the TIQF belief.
    planner_options : dict, optional
        Extra :class:`~activetouch.planning.planner.NextBestTouch` keyword arguments
        (``forbidden_directions``, ``workspace``, ``max_incidence_deg`` ...). With a
        sensor that measures normals, ``{"normal_noise": s}`` (radians) makes the
        planner weigh each candidate's normal too (a rank-3 touch); the contacts'
        normals already given count in any case.
    tolerance : (float, float), optional
        The tolerance of the estimate's :attr:`~activetouch.estimation.hypotheses.PoseBelief.confidence`,
        (rotation radians, frame-origin metres); default the success test, 5 degrees and 5 mm.
        A shorthand for ``hypotheses_options``' ``tolerance_rotation`` and ``tolerance_translation``.
    probe_radius : float
        The fingertip's radius, metres (default 0, an ideal point probe). Above 0 a
        contact is the **ball's centre at first contact**, on its ray (what forward
        kinematics gives), and the estimator, the planner and the test of fit model
        the swept ball exactly. Needs the ``hypotheses`` estimator.
    evidence : EvidenceLog, optional
        Evidence to start from (values already validated), taken in its order as
        if it came one event at a time; :meth:`load` uses it.
    source : dict, optional
        How to reload the model (``{"mesh": path, "scale_to": value}``); stored by
        :meth:`save`. Default: the model's own :attr:`~ObjectModel.source` (path,
        scale and the file's sha256), so :meth:`load` needs no model argument.
    """

    def __init__(
        self,
        model: ObjectModel,
        initial_pose: Pose | None,
        *,
        estimator: str = "hypotheses",
        prior: PosePrior | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        criterion: str = DEFAULT_CRITERION,
        n_candidates: int = 100,
        seed: int = 0,
        default_noise: float = DEFAULT_NOISE,
        check_units: bool = True,
        tiqf_options: TIQFOptions | None = None,
        planner_options: dict[str, Any] | None = None,
        source: dict[str, Any] | None = None,
        evidence: EvidenceLog | None = None,
        tolerance: tuple[float, float] | None = None,
        probe_radius: float = 0.0,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        options = hypotheses_options if hypotheses_options is not None else HypothesesOptions()
        if tolerance is not None:
            try:
                rotation, translation = tolerance
            except (TypeError, ValueError):
                raise InputError("tolerance must be (radians, metres)") from None
            options = HypothesesOptions.build(
                options,
                tolerance_rotation=as_positive(rotation, "tolerance rotation (radians)"),
                tolerance_translation=as_positive(translation, "tolerance translation (metres)"),
            )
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
            planner_options=planner_options or {},
            probe_radius=probe_radius,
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
        initial_pose, prior = spec.initial_pose, spec.prior
        info = estimator_info(spec.estimator)
        if prior is not None and not prior.orientation_known:
            initial_pose = prior.pose  # a placeholder: make_estimator refuses one that needs a real pose
        assert initial_pose is not None  # the spec refuses a missing pose with a known orientation
        if prior is None:
            prior = PosePrior.uniform(initial_pose, np.radians(30.0), 0.05)
        elif prior.orientation_known and not (
            np.allclose(prior.pose.quaternion, initial_pose.quaternion)
            and np.allclose(prior.pose.translation, initial_pose.translation)
        ):
            raise InputError("the prior's pose must be the session's initial_pose")
        if isinstance(prior, RestingPrior):
            prior = prior.bound(model)  # its stable poses are the model's
        self._spec = spec
        self.model = model
        self.initial_pose = initial_pose
        self.prior = prior
        self.estimator = spec.estimator
        self.hypotheses_options = spec.hypotheses_options
        self.tiqf_options = spec.tiqf_options
        self.criterion = spec.criterion
        self.n_candidates = spec.n_candidates
        self.seed = spec.seed
        self.default_noise = spec.default_noise
        self.check_units = spec.check_units
        self.probe_radius = spec.probe_radius
        self.planner_options = dict(spec.planner_options)
        # The criterion scores the 6-D belief with the hypotheses estimator, the paper's
        # TIQF 4x4 belief with tiqf, unless planner_options say otherwise.
        planning: dict[str, Any] = {
            "belief": info.belief,
            "noise": self.default_noise,
            "hypotheses_options": self.hypotheses_options,
        }
        if isinstance(prior, RestingPrior):
            planning["support_plane"] = prior.plane  # no ray through the table
        planning.update(self.planner_options)
        self.planner: NextBestTouch | RandomTouch = make_planner(
            model, spec.criterion, spec.n_candidates, tiqf_options=self.tiqf_options, **planning
        )
        self._log = EvidenceLog()
        self._estimator = make_estimator(
            spec.estimator,
            model,
            self.prior,
            tiqf_options=self.tiqf_options,
            hypotheses_options=self.hypotheses_options,
            default_noise=self.default_noise,
            seed=self.seed,
        )
        self._estimate: PoseBelief | RegistrationResult | None = None
        self._planning: RegistrationResult | None = None
        if evidence is not None:
            self._replay(evidence)

    @property
    def contacts(self) -> FloatArray:
        """Contacts so far, world frame, metres, shape (n, 3)."""
        return self._log.contacts

    @property
    def noise(self) -> FloatArray | None:
        """Per-contact standard deviations (m), or ``None`` when no contact gave one."""
        return self._log.noise(self.default_noise)

    @property
    def evidence(self) -> EvidenceLog:
        """The session's evidence in the order it came (read it; add through the session)."""
        return self._log

    @property
    def estimate(self) -> PoseBelief | RegistrationResult | None:
        """The latest estimate (``None`` before three usable contacts).

        A :class:`~activetouch.estimation.hypotheses.PoseBelief` (6x6 covariance, hypotheses,
        ambiguity) with the ``hypotheses`` estimator, a
        :class:`~activetouch.estimation.tiqf.RegistrationResult` (4x4 quaternion covariance)
        with ``tiqf``.
        """
        return self._estimate

    def summary(self) -> dict[str, Any]:
        """The session's state as JSON: ``contacts`` and ``misses`` (counts) and ``estimate``.

        ``estimate`` is ``None`` before three usable contacts, otherwise the estimate's
        own ``to_dict()`` (:meth:`PoseBelief.to_dict
        <activetouch.estimation.hypotheses.PoseBelief.to_dict>` or
        :meth:`RegistrationResult.to_dict
        <activetouch.estimation.tiqf.RegistrationResult.to_dict>`). ``activetouch
        estimate --json`` and the service's ``/estimate`` print exactly this.
        """
        estimate = self.estimate
        return {
            "contacts": len(self.contacts),
            "misses": self.misses,
            "estimate": None if estimate is None else estimate.to_dict(),
        }

    @property
    def pose(self) -> Pose:
        """Current pose estimate, or the initial pose before the first estimate."""
        estimate = self.estimate
        return estimate.pose if estimate is not None else self.initial_pose

    def add_contact(
        self,
        point: Any,
        noise: float | None = None,
        *,
        origin: Any = None,
        direction: Any = None,
        normal: Any = None,
        normal_noise: float | None = None,
    ) -> PoseBelief | RegistrationResult | None:
        """Add one contact (3,), metres, optionally with its s.d. and executed ray; re-estimate.

        Parameters
        ----------
        point : array-like, shape (3,)
            The contact, world frame, metres.
        noise : float, optional
            Its standard deviation, metres (default ``default_noise``).
        origin, direction : array-like, shape (3,), optional
            The ray the robot executed (unit direction). The ``hypotheses``
            estimator then uses the exact ray likelihood; without it the contact is
            scored point-to-plane.
        normal : array-like, shape (3,), optional
            The measured contact normal (an F/T fingertip, a tactile skin): unit,
            world frame, pointing **out of the object, towards the probe**. The
            ``hypotheses`` estimator scores it with a von Mises-Fisher term
            (``docs/estimators.md``); a contact without one scores as before.
        normal_noise : float, optional
            Its standard deviation, radians (default :data:`DEFAULT_NORMAL_NOISE`, 10°).

        Returns the new estimate, or ``None`` while fewer than three (non-collinear)
        contacts are known.
        """
        p, sigma, o, d = self._checked_contact(point, noise, origin, direction)
        n, n_sd = self._checked_normal(normal, normal_noise, d)
        if self._on_table(p[None], [sigma])[0]:
            if o is None or d is None:
                raise InputError(
                    "the contact is on the table the object rests on, not on the object; give its ray "
                    "to record it as a miss of the object, or leave it out"
                )
            self._warn_table(1)
            return self.add_miss(o, d)
        if self.check_units:
            self._check_units(p[None], "the contact")
        self._log.add_contact(p, sigma, o, d, n, n_sd)
        self._update()
        return self.estimate

    def _on_table(self, points: FloatArray, sd: list[Any]) -> NDArray[np.bool_]:
        """Which contacts lie on the support plane (a resting prior's), not on the object."""
        if not isinstance(self.prior, RestingPrior):
            return np.zeros(len(points), dtype=bool)
        noise = np.array([self.default_noise if v is None else v for v in sd], dtype=np.float64)
        return self.prior.plane.touches(points, self.probe_radius, noise)

    @staticmethod
    def _warn_table(count: int) -> None:
        import warnings

        many = count > 1
        warnings.warn(
            f"{count} contact{'s' if many else ''} on the table, not the object: recorded as "
            f"{'misses' if many else 'a miss'} of the object along {'their rays' if many else 'its ray'}",
            TableContactWarning,
            stacklevel=3,
        )

    def add_contacts(
        self,
        points: Any,
        noise: Any = None,
        *,
        origins: Any = None,
        directions: Any = None,
        normals: Any = None,
        normal_noise: Any = None,
    ) -> PoseBelief | RegistrationResult | None:
        """Add many contacts at once (a tactile array, a sliding finger, a file) with one update.

        Parameters
        ----------
        points : array-like, shape (n, 3)
            The contacts, world frame, metres, in the order they came.
        noise : float or sequence of shape (n,), optional
            Their standard deviations, metres; ``None`` (for all, or per contact)
            means ``default_noise``.
        origins, directions : array-like, shape (n, 3), optional
            The executed rays; a row of NaN marks a contact without its ray.
        normals : array-like, shape (n, 3), optional
            Measured outward normals (see :meth:`add_contact`); a row of NaN marks a
            contact without one.
        normal_noise : float or array-like, shape (n,), optional
            Their standard deviations, radians (default 10°).

        One update of the estimator for the whole batch, so the cost grows with the
        contacts once, not once per contact; the bank's estimate can differ slightly
        from that of the same contacts added one by one (its refinement is
        incremental). A saved session replays the batch as one update.
        """
        try:
            given = list(points)
        except TypeError:
            raise InputError(
                f"contacts must be a sequence of (3,) points; received {type(points).__name__}"
            ) from None
        n = len(given)
        if noise is None:
            sd: list[Any] = [None] * n
        elif isinstance(noise, (list, tuple)) and any(v is None for v in noise):
            if len(noise) != n:
                raise InputError(f"noise must give one value per contact ({n}); received {len(noise)}")
            sd = list(noise)  # None where a contact came without its own
        else:
            sd = np.broadcast_to(as_float_array(noise, "noise"), (n,)).tolist()
        if (origins is None) != (directions is None):
            raise InputError("give both origins and directions of the contacts' rays, or neither")
        rays = np.full((n, 6), np.nan)
        if origins is not None:
            o, d = as_float_array(origins, "origins"), as_float_array(directions, "directions")
            if o.shape != (n, 3) or d.shape != (n, 3):
                raise InputError(
                    f"origins and directions must have shape ({n}, 3); received {o.shape} and {d.shape}"
                )
            rays = np.hstack([o, d])
        measured = np.full((n, 3), np.nan)
        if normals is not None:
            measured = as_float_array(normals, "normals")
            if measured.shape != (n, 3):
                raise InputError(f"normals must have shape ({n}, 3); received {measured.shape}")
        normal_sd = (
            [None] * n
            if normal_noise is None
            else np.broadcast_to(as_float_array(normal_noise, "normal_noise"), (n,)).tolist()
        )
        rows: list[tuple[Any, ...]] = []
        bulk = self._bulk_checked(given, sd, rays, measured, normal_sd)
        if bulk is not None:
            rows, n_checked = bulk, n
        else:
            n_checked = 0
        for k in range(n_checked, n):
            known = not np.all(np.isnan(rays[k]))
            ray = (rays[k, :3], rays[k, 3:]) if known else (None, None)
            try:
                checked = self._checked_contact(given[k], sd[k], *ray)
                has_normal = not np.all(np.isnan(measured[k]))
                given_sd = normal_sd[k]
                if given_sd is not None and (not has_normal or math.isnan(given_sd)):
                    given_sd = None  # no normal on this row, or its s.d. left to the default
                normal = self._checked_normal(measured[k] if has_normal else None, given_sd, checked[3])
                rows.append((*checked, *normal))
            except InputError as exc:
                raise InputError(f"contact {k + 1} of {n}: {exc}") from None
        table = self._on_table(np.array([row[0] for row in rows]).reshape(-1, 3), [row[1] for row in rows])
        if np.any(table):
            if any(rows[k][2] is None for k in np.flatnonzero(table)):
                raise InputError(
                    f"contact {int(np.flatnonzero(table)[0]) + 1} of {n} is on the table the object rests "
                    "on, not on the object; give its ray to record it as a miss, or leave it out"
                )
            self._warn_table(int(np.count_nonzero(table)))
        if self.check_units and not np.all(table):
            self._check_units(
                np.array([row[0] for k, row in enumerate(rows) if not table[k]]), "the contacts"
            )
        for k, row in enumerate(rows):
            if table[k]:
                self._log.add_miss(row[2], row[3])
            else:
                self._log.add_contact(*row)
        if n:
            self._update()
        return self.estimate

    def _bulk_checked(
        self,
        given: list[Any],
        sd: list[Any],
        rays: FloatArray,
        measured: FloatArray,
        normal_sd: list[Any],
    ) -> list[tuple[Any, ...]] | None:
        """A batch's rows checked all at once, as the one-by-one checks would pass them; ``None``
        if any might fail (the rows are then checked one by one, and the first bad one named)."""
        if not bool(np.isnan(measured).all()) or any(v is not None for v in normal_sd):
            return None  # normals: checked row by row
        try:
            points = np.asarray(given, dtype=np.float64)
            sigma = np.array([self.default_noise if v is None else float(v) for v in sd])
        except (TypeError, ValueError):
            return None
        if points.shape != (len(given), 3) or not np.all(np.isfinite(points)) or np.any(sigma <= 0):
            return None
        if points.size and float(np.max(np.abs(points))) > MAX_COORDINATE:
            return None
        if not np.all(np.isfinite(sigma)) or not valid_rays(points, rays[:, :3], rays[:, 3:], sigma):
            return None
        rows: list[tuple[Any, ...]] = []
        for k in range(len(points)):
            noise = None if sd[k] is None else float(sd[k])
            if np.isnan(rays[k]).all():
                rows.append((points[k], noise, None, None, None, None))
            else:
                d = rays[k, 3:] / np.linalg.norm(rays[k, 3:])
                rows.append((points[k], noise, rays[k, :3].copy(), d, None, None))
        return rows

    def _checked_contact(
        self, point: Any, noise: Any, origin: Any, direction: Any
    ) -> tuple[FloatArray, float | None, FloatArray | None, FloatArray | None]:
        """One contact validated at the boundary: the point, its s.d. and its ray (or ``None``)."""
        p = as_float_array(point, "contact")
        if p.shape != (3,):
            raise InputError(f"a contact must have shape (3,); received shape {p.shape}")
        check_finite(p, "contact")
        check_magnitude(p, "the contact")
        sigma = None if noise is None else as_positive(noise, "noise")
        if origin is None and direction is None:
            return p, sigma, None, None
        if origin is None or direction is None:
            raise InputError("give both origin and direction of the contact's ray, or neither")
        o, d = check_ray(origin, direction, "the contact's ray")
        check_contact_on_ray(p, o, d, sigma if sigma is not None else self.default_noise)
        return p, sigma, o, d

    def _checked_normal(
        self, normal: Any, normal_noise: Any, direction: FloatArray | None
    ) -> tuple[FloatArray | None, float | None]:
        """A measured normal checked at the boundary (unit, outward) and its s.d.; ``(None, None)``: none."""
        if normal is None:
            if normal_noise is not None:
                raise InputError("normal_noise was given without a normal")
            return None, None
        sd = DEFAULT_NORMAL_NOISE if normal_noise is None else as_positive(normal_noise, "normal_noise")
        if sd > math.pi:
            raise InputError(f"normal_noise must be at most pi radians; received {normal_noise!r} (degrees?)")
        n = as_float_array(normal, "normal")
        if n.shape != (3,):
            raise InputError(f"a normal must have shape (3,); received shape {n.shape}")
        check_finite(n, "normal")
        length = float(np.linalg.norm(n))
        if abs(length - 1.0) > 1e-3:
            raise InputError(f"the normal must be a unit vector; received norm {length:.6g} (normalise it)")
        n = n / length
        if direction is not None and float(n @ direction) > 0.0:
            raise InputError(
                "the normal points along the contact's ray: a normal points out of the object, towards the "
                "probe (flip its sign)"
            )
        if not estimator_info(self.estimator).modes:
            raise InputError(f"normals need the hypotheses estimator; this session's is {self.estimator!r}")
        return n, sd

    def add_miss(self, origin: Any, direction: Any) -> PoseBelief | RegistrationResult | None:
        """Report that the ray ``(origin, direction)`` touched nothing; re-estimate.

        The ``hypotheses`` estimator takes it as evidence against every pose at
        which that ray would hit; with either estimator the next proposal differs.
        """
        o, d = check_ray(origin, direction, "the missed ray")
        self._log.add_miss(o, d)
        if self._estimator.uses_misses:
            self._update()
        return self.estimate

    def add_misses(self, origins: Any, directions: Any) -> PoseBelief | RegistrationResult | None:
        """Report many rays (n, 3) that touched nothing, with one update."""
        o, d = as_float_array(origins, "miss origins"), as_float_array(directions, "miss directions")
        if o.ndim != 2 or o.shape[1:] != (3,) or o.shape != d.shape:
            raise InputError(
                f"miss origins and directions must have one shape (n, 3); received {o.shape} and {d.shape}"
            )
        rays = []
        for k in range(len(o)):
            try:
                rays.append(check_ray(o[k], d[k], "the missed ray"))
            except InputError as exc:
                raise InputError(f"miss {k + 1} of {len(o)}: {exc}") from None
        for ray in rays:
            self._log.add_miss(*ray)
        if rays and self._estimator.uses_misses:
            self._update()
        return self.estimate

    @property
    def misses(self) -> int:
        """Rays reported as missing the object."""
        return self._log.misses

    def retract(self, index: int, kind: str = "contact") -> PoseBelief | RegistrationResult | None:
        """Take back a contact (or, with ``kind="miss"``, a missed ray), as if it had never come.

        Parameters
        ----------
        index : int
            Its position among the session's contacts (or misses), 0-based, in the
            order they came: after a retraction the later ones move up by one.
        kind : {"contact", "miss"}

        Returns
        -------
        The estimate of the session without it, bit for bit the same as a session
        that never received it: the evidence is replayed without it, with the same
        updates (the bank is incremental, so re-estimating from the rest at once
        would settle elsewhere where the likelihood has several basins).
        """
        if kind not in ("contact", "miss"):
            raise InputError(f"kind must be 'contact' or 'miss'; received {kind!r}")
        count = len(self.contacts) if kind == "contact" else self.misses
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < count:
            held = f"{count} {'contacts' if kind == 'contact' else 'misses'}"
            raise InputError(
                f"no {kind} {index!r} to retract: the session holds {held}"
                + (f", numbered 0 to {count - 1}" if count else "")
            )
        self._start(self.model, self.spec, self._log.without(kind, int(index)))
        return self.estimate

    def _replay(self, evidence: EvidenceLog) -> None:
        """Take the evidence of a log in its order, updating where the log says it was updated."""
        # The bank is incremental: replaying the evidence in its order, with its updates where
        # they came, reproduces it exactly. TIQF registers all contacts at once, so it needs only
        # the last update.
        marks = set(evidence.updates)
        for count, (kind, values) in enumerate(evidence.events(), start=1):
            if kind == "c":
                self._log.add_contact(*values)
            else:
                self._log.add_miss(*values)
            if (self._estimator.uses_misses and count in marks) or count == len(evidence):
                self._update()

    def _check_units(self, points: FloatArray, what: str) -> None:
        if isinstance(self.prior, UnknownOrientationPrior):
            check_contacts_in_box(self.model, self.prior, points, what=what)
        else:
            check_contact_units(self.model, self.initial_pose, points, what=what)

    def _update(self) -> None:
        self._estimate = self._estimator.update(self._log)
        self._log.mark_update()
        self._planning = None

    def propose(self) -> Proposal:
        """The next touch: the planner's choice, or a random ray before the first estimate.

        Before the first estimate the ray is aimed at a pose drawn from the prior
        (:meth:`~activetouch.planning.candidates.CandidateSampler.aim`); its
        ``predicted_contact`` is where it touches the object at that draw.
        """
        rng = np.random.default_rng([self.seed, len(self.contacts), self._log.misses])
        estimate = self.estimate
        if estimate is None:
            # No estimate yet: a random ray aimed where the prior lets the object be.
            cands = self.planner.sampler.aim(self.prior, rng)
            return Proposal(
                cands.origins[0], cands.directions[0], cands.contacts[0], 0.0, 0, "random", cands, np.zeros(1)
            )
        if isinstance(estimate, PoseBelief) and self.planner.kind.registration:
            if self._planning is None:
                self._planning = as_registration(self.model, estimate, self.contacts, self.tiqf_options)
            estimate = self._planning
        normals = self._log.normals
        measured = None if normals is None else ContactNormals(normals, self._log.normal_noise)  # type: ignore[arg-type]
        return self.planner.propose(estimate, self.contacts, rng, prior=self.prior, normals=measured)

    # persistence ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready state: the spec, the model's identity and the evidence (the estimate is
        recomputed on load, identically)."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "spec": self.spec.to_dict(),
            "model": {**self.source, "name": self.model.name, "faces": len(self.model.faces)},
            **self._log.to_dict(),
        }

    def save(self, path: str | Path) -> Path:
        """Write the session to a JSON file (atomically)."""
        return _write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path, model: ObjectModel | None = None) -> TouchSession:
        """Read a session saved by :meth:`save`; the model is reloaded from its source if not given."""
        file = Path(path)
        data = _read_session_file(file)
        if "models" in data:
            raise InputError(f"{file}: a session over a library of objects; load it with LibrarySession.load")
        try:
            return cls._from_dict(data, file, model)
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"{file}: a damaged session file ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _from_dict(cls, data: dict[str, Any], file: Path, model: ObjectModel | None) -> TouchSession:
        source = {k: v for k, v in data["model"].items() if k in ("mesh", "scale_to", "sha256")}
        if "spec" in data:
            fields = dict(data["spec"])
            version = data.get("version", 2)
            if version < 4:
                earlier = {**_BEFORE_VERSION_3} if version < 3 else {}
                fields["hypotheses_options"] = {
                    **earlier,
                    **_BEFORE_VERSION_4,
                    **(fields.get("hypotheses_options") or {}),
                }
            spec = SessionSpec.from_dict(fields)
        else:
            spec = _spec_of_version_1(data, file)
        if model is None:
            if "mesh" not in source:
                raise InputError(f"{file}: the session does not say which mesh it used; pass the model")
            model = ObjectModel.load(source["mesh"], scale_to=source.get("scale_to"))
        saved_hash, current_hash = source.get("sha256"), model.source.get("sha256")
        if saved_hash and current_hash and saved_hash != current_hash:
            raise InputError(
                f"{file}: the mesh {model.source.get('mesh')} changed since the session was saved "
                f"(sha256 {current_hash[:12]}..., saved {saved_hash[:12]}...); "
                "restore it, or start a new session"
            )
        if len(model.faces) != data["model"]["faces"]:
            raise InputError(
                f"{file}: the session used a mesh with {data['model']['faces']} faces, "
                f"this one has {len(model.faces)}"
            )
        session = cls.__new__(cls)
        session.source = source
        cls._start(session, model, spec, EvidenceLog.from_dict(data, str(file)))
        return session


def _write_json(file: Path, data: dict[str, Any]) -> Path:
    """Write a session file atomically (a temporary file, then a rename)."""
    if file.is_dir():
        raise InputError(f"cannot save the session to {str(file)!r}: it is a folder; give a file name")
    tmp = file.with_name(file.name + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        tmp.replace(file)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(f"cannot save the session to {str(file)!r}: {exc.strerror}") from None
    return file


def _read_session_file(file: Path) -> dict[str, Any]:
    """A session file's JSON, refusing what is not one."""
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{file}: no such session file") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{file}: not a readable session file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{file}: not an activetouch session (no 'format': '{FORMAT}')")
    return data


def open_session(spec: SessionSpec, models: Any = None) -> TouchSession | LibrarySession:
    """The session a contract describes: a :class:`LibrarySession` where ``spec.mesh`` names
    several meshes (``"a.stl,b.stl"``), else a :class:`TouchSession` (``models``: the loaded
    model, or a list of them, if at hand)."""
    if len(spec.meshes) > 1:
        return LibrarySession.from_spec(spec, models)
    if isinstance(models, (list, tuple)):
        models = models[0] if models else None
    return TouchSession.from_spec(spec, models)


def _spec_of_version_1(data: dict[str, Any], file: Path) -> SessionSpec:
    """The spec of a session file written before the contract (version 1, or none)."""
    initial = None if data["initial_pose"] is None else pose_from_dict(data["initial_pose"], str(file))
    return SessionSpec(
        mesh=str(data["model"].get("mesh") or data["model"].get("name")),
        scale_to=data["model"].get("scale_to"),
        initial_pose=initial,
        prior=PosePrior.from_dict(data["prior"]) if "prior" in data else None,
        # Files from before the hypotheses estimator had TIQF only.
        estimator=data.get("estimator", "tiqf"),
        criterion=data["criterion"],
        n_candidates=data["n_candidates"],
        seed=data["seed"],
        default_noise=data["default_noise"],
        check_units=data["check_units"],
        hypotheses_options=HypothesesOptions(
            **{
                **_BEFORE_VERSION_3,
                **_BEFORE_VERSION_4,
                **_known(HypothesesOptions, data.get("hypotheses_options", {})),
            }
        ),
        tiqf_options=TIQFOptions(**_renamed(data["options"], {"covariance": "covariance_mode"})),
        planner_options=data["planner_options"],
    )


def _renamed(fields: dict[str, Any], renames: dict[str, str]) -> dict[str, Any]:
    """Option fields of a file saved before a field was renamed, under their current names."""
    return {renames.get(k, k): v for k, v in fields.items()}


def _known(cls: Any, fields: dict[str, Any]) -> dict[str, Any]:
    """The fields of a saved options record that ``cls`` still has (removed ones are dropped)."""
    names = set(cls.__dataclass_fields__)
    return {k: v for k, v in fields.items() if k in names}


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
        """Rays reported as missing the object."""
        return self.sessions[0].misses

    @property
    def estimate(self) -> LibraryBelief | None:
        """The belief over (object, pose), ``None`` before three usable contacts.

        Each object's evidence is over its bank's modes and every other bank's, refitted
        to it (:func:`~activetouch.estimation.hypotheses.library_evidence`); computed once
        per update.
        """
        beliefs = [s.estimate for s in self.sessions]
        if any(b is None for b in beliefs):
            return None
        first = self.sessions[0]
        key = (len(first.evidence), tuple(first.evidence.updates), tuple(id(b) for b in beliefs))
        cached = getattr(self, "_belief", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        assert all(isinstance(b, PoseBelief) for b in beliefs)
        options = first.hypotheses_options
        log_z = library_evidence(
            [s.model for s in self.sessions],
            beliefs,  # type: ignore[arg-type]
            first.prior,
            first.evidence.touches(first.default_noise),
            options,
        )
        belief = library_belief(
            self.names,
            tuple(beliefs),  # type: ignore[arg-type]
            confidence_threshold=options.confidence_threshold,
            log_evidence=log_z,
        )
        self._belief = (key, belief)
        return belief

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
        """``contacts``, ``misses`` and ``estimate`` (:meth:`LibraryBelief.to_dict`, or ``None``)."""
        estimate = self.estimate
        return {
            "contacts": len(self.contacts),
            "misses": self.misses,
            "estimate": None if estimate is None else estimate.to_dict(),
        }

    def _each(self, method: str, *args: Any, **kwargs: Any) -> LibraryBelief | None:
        """Call ``method`` on every object's session; the first validates, and a later refusal
        (a contact far from that object's mesh) leaves every session as it was."""
        before = [copy.deepcopy(s.evidence.to_dict()) for s in self.sessions]  # to_dict shares its lists
        for k, session in enumerate(self.sessions):
            try:
                getattr(session, method)(*args, **kwargs)
            except InputError:
                self.sessions = tuple(
                    TouchSession.from_spec(
                        s.spec, s.model, evidence=EvidenceLog.from_dict(saved, "the library")
                    )
                    if j < k
                    else s
                    for j, (s, saved) in enumerate(zip(self.sessions, before, strict=True))
                )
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
        """:meth:`TouchSession.retract` for every object."""
        return self._each("retract", index, kind)

    def propose(self) -> Proposal:
        """The next touch on the belief over (object, pose); a random ray before the first estimate."""
        estimate = self.estimate
        first = self.sessions[0]
        if estimate is None:
            return first.propose()
        rng = np.random.default_rng([first.seed, len(self.contacts), self.misses])
        planners = [s.planner for s in self.sessions]
        if first.planner.kind.registration:
            raise InputError("a library session plans on the 6-D belief or the mixture; not the TIQF belief")
        log = first.evidence
        measured = None if log.normals is None else ContactNormals(log.normals, log.normal_noise)  # type: ignore[arg-type]
        return LibraryPlanner(planners).propose(
            estimate, self.contacts, rng, prior=first.prior, normals=measured
        )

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
        return _write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path, models: Any = None) -> LibrarySession:
        """Read a library session saved by :meth:`save` (models reloaded from their sources if not given)."""
        file = Path(path)
        data = _read_session_file(file)
        if "models" not in data:
            raise InputError(f"{file}: a session of one object; load it with TouchSession.load")
        spec = SessionSpec.from_dict(data["spec"])
        sources = data["models"]
        if models is None:
            models = [ObjectModel.load(s["mesh"], scale_to=s.get("scale_to")) for s in sources]
        session = cls.from_spec(spec, models)
        evidence = EvidenceLog.from_dict(data, str(file))
        session.sessions = tuple(
            TouchSession.from_spec(s.spec, s.model, evidence=evidence) for s in session.sessions
        )
        return session


def _with_evidence(session: TouchSession, evidence: EvidenceLog) -> TouchSession:
    """The session with its spec and model, from ``evidence`` instead of its own."""
    return TouchSession.from_spec(session.spec, session.model, evidence=evidence)


def _check_library(names: list[str], estimator: str) -> None:
    """A library's objects need distinct names, and the estimator whose evidence compares."""
    if estimator != "hypotheses":
        raise InputError("a library session needs the hypotheses estimator: it compares the banks' evidence")
    if len(set(names)) != len(names):
        raise InputError(f"the objects of a library need distinct names; received {', '.join(names)}")
