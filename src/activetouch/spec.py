"""The session contract: one serialisable description of a touch session.

A :class:`SessionSpec` says everything that determines a session's estimates and
proposals, other than the evidence: the mesh and its scale, the initial pose and
prior, the estimator and its options, the criterion, the candidates, the seed, the
noise assumed for contacts given without one, the tolerance of the confidence
(``hypotheses_options.tolerance_rotation`` / ``tolerance_translation``) and the
fingertip's radius (``probe_radius``).

Python (:meth:`TouchSession.from_spec <activetouch.session.TouchSession.from_spec>`),
the command line (``activetouch estimate`` / ``next-touch``), session files and the
service (``POST /v1/sessions`` takes :meth:`SessionSpec.to_dict`'s JSON) all build a
session from one, so a new session option is added here once. Units are metres and
radians; quaternions are ``w, x, y, z``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ._validation import as_noise, as_positive, as_positive_int, check_probe_radius, check_seed
from .errors import InputError
from .estimation.bank_options import HypothesesOptions
from .estimation.estimators import ESTIMATORS, estimator_info
from .estimation.prior import PosePrior, Prior
from .estimation.tiqf import TIQFOptions
from .geometry.pose import Pose
from .planning.options import PlannerOptions
from .planning.planner import DEFAULT_CRITERION, policy_names

__all__ = ["SPEC_FIELDS", "SessionSpec", "prior_from_dict"]

#: The noise (s.d., metres) assumed for a contact given without one, unless the session says otherwise.
DEFAULT_NOISE = 0.005


@dataclass(frozen=True)
class SessionSpec:
    """Everything that determines a touch session but its evidence.

    Attributes
    ----------
    mesh : str
        An object name (``"bunny"``, ``"potato"``, ...) or a mesh file; for a
        library of objects (:class:`~activetouch.session.LibrarySession`, which of
        them is touched), several separated by commas (JSON may give a list).
    scale_to : float or None
        Longest side of the mesh after rescaling, metres.
    initial_pose : Pose or None
        A rough pose, world frame; ``None`` with an unknown-orientation prior.
    prior : Prior or None
        The pose's prior; ``None``: the paper's uniform ±30° / ±50 mm about
        ``initial_pose`` (moment-matched, :meth:`PosePrior.uniform`).
    estimator : str
        ``"hypotheses"`` (default) or ``"tiqf"``.
    criterion : str
        A criterion name, ``"mi"`` or ``"random"`` (default ``"dopt"``).
    n_candidates : int
        Candidate rays weighed per proposal.
    seed : int
        Seed of the proposals and of the estimator's draws.
    probe_radius : float
        The fingertip's radius, metres; 0 (default) is the ideal point probe. Above
        0 every contact is the ball's centre at first contact along its ray, and the
        estimator and the planner model the ball (the one place the radius is kept).
    default_noise : float
        Standard deviation (m) of a contact given without one.
    check_units : bool
        Refuse contacts far from the mesh at the initial pose.
    hypotheses_options : HypothesesOptions
        Options of the ``hypotheses`` estimator, among them the tolerance of the
        confidence (``tolerance_rotation``, radians; ``tolerance_translation``, m).
    tiqf_options : TIQFOptions
        Options of the ``tiqf`` estimator (and of the TIQF belief the paper's
        criteria score with it).
    planner_options : PlannerOptions
        The planner's choices (:class:`~activetouch.planning.PlannerOptions`): what
        it scores, how it weighs the candidates, and where they may come from
        (``planner_options.sampler``: a workspace, forbidden directions, an incidence
        limit). A mapping of its fields is taken too, the sampler's flat or nested.
    symmetry : str or mapping or None
        The part's symmetry group, declared: ``None`` or ``"detect"`` (detect it from
        the mesh), ``"none"``, a short form such as ``"revolution:z"`` or
        ``"cylinder:z"`` (:data:`~activetouch.objects.declared_symmetry.SHORT_FORMS`), or a BOP
        ``models_info.json`` entry (``symmetries_discrete`` / ``symmetries_continuous``,
        millimetres). Checked against the mesh when the session starts; one mesh only.
    """

    mesh: str
    scale_to: float | None = None
    initial_pose: Pose | None = None
    prior: Prior | None = None
    estimator: str = "hypotheses"
    criterion: str = DEFAULT_CRITERION
    n_candidates: int = 100
    seed: int = 0
    default_noise: float = DEFAULT_NOISE
    check_units: bool = True
    hypotheses_options: HypothesesOptions = field(default_factory=HypothesesOptions)
    tiqf_options: TIQFOptions = field(default_factory=TIQFOptions)
    planner_options: PlannerOptions = field(default_factory=PlannerOptions)
    probe_radius: float = 0.0
    symmetry: str | Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.mesh, (list, tuple)) and all(isinstance(m, str) for m in self.mesh):
            object.__setattr__(self, "mesh", ",".join(self.mesh))  # a library, as JSON gives it
        if not isinstance(self.mesh, str) or not self.mesh:
            raise InputError("mesh must be an object name or a mesh file (several, for a library)")
        names = self.meshes
        if not all(names):
            raise InputError(f"mesh names an empty object: {self.mesh!r}")
        if len(set(names)) != len(names):
            raise InputError(f"mesh names an object twice: {self.mesh!r}")
        if self.scale_to is not None:
            object.__setattr__(self, "scale_to", as_positive(self.scale_to, "scale_to"))
        if self.estimator not in ESTIMATORS:
            raise InputError(f"estimator must be one of {', '.join(ESTIMATORS)}; received {self.estimator!r}")
        if self.criterion not in policy_names():
            raise InputError(f"unknown criterion {self.criterion!r}; known: {', '.join(policy_names())}")
        if self.initial_pose is not None and not isinstance(self.initial_pose, Pose):
            raise InputError(
                f"initial_pose must be an activetouch.Pose; received {type(self.initial_pose).__name__}"
            )
        if self.prior is not None and not isinstance(self.prior, Prior):
            raise InputError(f"prior must be an activetouch.PosePrior; received {type(self.prior).__name__}")
        unknown_orientation = self.prior is not None and not self.prior.orientation_known
        if unknown_orientation and self.initial_pose is not None:
            raise InputError("an unknown-orientation prior has no initial pose: leave initial_pose out")
        if not unknown_orientation and self.initial_pose is None:
            raise InputError(
                "initial_pose is needed ({translation: [x, y, z], quaternion: [w, x, y, z]}), unless the "
                "prior's orientation is unknown ({orientation: 'unknown', centre: [x, y, z], half_extent: h})"
            )
        object.__setattr__(self, "n_candidates", as_positive_int(self.n_candidates, "n_candidates"))
        object.__setattr__(self, "seed", check_seed(self.seed))
        object.__setattr__(self, "default_noise", as_noise(self.default_noise, "default_noise"))
        if not isinstance(self.check_units, bool):
            raise InputError(f"check_units must be true or false; received {self.check_units!r}")
        if not isinstance(self.hypotheses_options, HypothesesOptions):
            raise InputError("hypotheses_options must be an activetouch.HypothesesOptions")
        radius = check_probe_radius(self.probe_radius)
        object.__setattr__(self, "probe_radius", radius)
        if radius and not estimator_info(self.estimator).modes:
            raise InputError(
                f"probe_radius needs the hypotheses estimator (the {self.estimator!r} estimator models a "
                "point probe); or give the ball's front as the contact with probe_radius 0"
            )
        if not isinstance(self.tiqf_options, TIQFOptions):
            raise InputError("tiqf_options must be an activetouch.TIQFOptions")
        if isinstance(self.planner_options, Mapping):
            object.__setattr__(
                self, "planner_options", _options(PlannerOptions, self.planner_options, "planner_options")
            )
        if not isinstance(self.planner_options, PlannerOptions):
            raise InputError(
                "planner_options must be an activetouch.PlannerOptions (or a mapping of its fields)"
            )
        if self.symmetry == "detect":
            object.__setattr__(self, "symmetry", None)
        if self.symmetry is not None:
            if not isinstance(self.symmetry, (str, Mapping)):
                raise InputError(
                    "symmetry must be 'detect', 'none', a short form such as 'revolution:z', or a BOP "
                    f"models_info entry; received {type(self.symmetry).__name__}"
                )
            if len(names) > 1:
                raise InputError("a declared symmetry is for one mesh; a library's objects are detected")
            if isinstance(self.symmetry, Mapping):
                object.__setattr__(self, "symmetry", dict(self.symmetry))

    @property
    def meshes(self) -> tuple[str, ...]:
        """The meshes ``mesh`` names: one, or a library's, separated by commas."""
        return tuple(part.strip() for part in self.mesh.split(","))

    @property
    def tolerance(self) -> tuple[float, float]:
        """The tolerance of the confidence: (radians, metres at the frame origin)."""
        opts = self.hypotheses_options
        return opts.tolerance_rotation, opts.tolerance_translation

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` gives the same spec back."""
        return {
            "mesh": self.mesh,
            "scale_to": self.scale_to,
            "initial_pose": None if self.initial_pose is None else self.initial_pose.to_dict(),
            "prior": None if self.prior is None else self.prior.to_dict(),
            "estimator": self.estimator,
            "criterion": self.criterion,
            "n_candidates": self.n_candidates,
            "seed": self.seed,
            "default_noise": self.default_noise,
            "check_units": self.check_units,
            "hypotheses_options": _fields(self.hypotheses_options),
            "tiqf_options": _fields(self.tiqf_options),
            "planner_options": self.planner_options.to_dict(),
            "probe_radius": self.probe_radius,
            "symmetry": self.symmetry,
        }

    @classmethod
    def from_dict(cls, data: Any) -> SessionSpec:
        """A spec from parsed JSON, every field but ``mesh`` optional.

        ``prior`` may be the full form of :meth:`PosePrior.to_dict`, or short:
        ``{rotation_sd, translation_sd}`` (radians, metres; a Gaussian about
        ``initial_pose``), ``{covariance}`` (6x6), ``{orientation: "unknown",
        centre, half_extent | translation_sd}``, or ``{orientation: "resting", plane:
        {normal, offset}, centre, half_extent[, tilt_sd, height_sd]}`` (the object on a
        table, :meth:`PosePrior.resting_on`). Options are partial: the fields
        given override the defaults. Raises :class:`InputError` naming the first
        problem.
        """
        if not isinstance(data, Mapping):
            raise InputError("a session spec must be a JSON object")
        unknown = sorted(set(data) - set(SPEC_FIELDS))
        if unknown:
            raise InputError(
                f"unknown session field(s) {', '.join(unknown)}; known: {', '.join(SPEC_FIELDS)}"
            )
        if "mesh" not in data:
            raise InputError("a session spec needs mesh: an object name or a mesh file")
        values = dict(data)
        _lift_probe_radius(values)
        initial = values.get("initial_pose")
        values["initial_pose"] = None if initial is None else Pose.from_dict(initial, "initial_pose")
        values["prior"] = prior_from_dict(values.get("prior"), values["initial_pose"])
        values["hypotheses_options"] = _options(
            HypothesesOptions, values.get("hypotheses_options"), "hypotheses_options"
        )
        values["tiqf_options"] = _options(TIQFOptions, values.get("tiqf_options"), "tiqf_options")
        values["planner_options"] = _options(PlannerOptions, values.get("planner_options"), "planner_options")
        try:
            return cls(**values)
        except TypeError as exc:
            raise InputError(f"a session spec: {exc}") from None


def _lift_probe_radius(values: dict[str, Any]) -> None:
    """Files of 0.8 and before could keep the radius among the hypotheses options: lift it out."""
    options = values.get("hypotheses_options")
    if not isinstance(options, Mapping) or "probe_radius" not in options:
        return
    options = dict(options)
    inner = options.pop("probe_radius")
    outer = values.get("probe_radius", 0.0)
    if outer and inner and outer != inner:
        raise InputError(
            f"probe_radius is {outer!r} m but hypotheses_options.probe_radius is {inner!r} m: give one, "
            "as probe_radius"
        )
    values["hypotheses_options"] = options
    values["probe_radius"] = outer or inner


#: The fields of a session spec, in order: the keys of its JSON form.
SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(SessionSpec))


def prior_from_dict(value: Any, initial: Pose | None) -> Prior | None:
    """A prior from its JSON form (full or short, see :meth:`SessionSpec.from_dict`); ``None`` stays."""
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise InputError(
            "prior must be {rotation_sd, translation_sd}, {covariance}, "
            "{orientation: 'unknown', centre, half_extent | translation_sd}, or "
            "{orientation: 'resting', plane: {normal, offset}, centre, half_extent}"
        )
    if value.get("orientation") in ("unknown", "resting") or "quaternion" in value:
        return PosePrior.from_dict(dict(value))
    if initial is None:
        # The values first: a wrong one is what to fix, before the pose it is stated about.
        for key in ("rotation_sd", "translation_sd"):
            if key in value:
                as_positive(value[key], f"prior {key}")
        raise InputError("a Gaussian prior is stated about initial_pose: give initial_pose")
    if "covariance" in value:
        return PosePrior(initial, covariance=value["covariance"])
    unknown = sorted(set(value) - {"rotation_sd", "translation_sd"})
    if unknown:
        raise InputError(f"unknown prior field(s) {', '.join(unknown)}")
    return PosePrior(initial, value.get("rotation_sd"), value.get("translation_sd"))


def _fields(options: Any) -> dict[str, Any]:
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}


def _options(cls: Any, value: Any, what: str) -> Any:
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if not isinstance(value, Mapping):
        raise InputError(f"{what} must be an object of option names and values")
    try:
        return cls.build(None, **dict(value))
    except TypeError as exc:  # a value of the wrong type inside the options' own checks
        raise InputError(f"{what}: {exc}") from None
