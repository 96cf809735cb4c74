"""The configuration of a simulated sweep: everything that determines its results."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import check_probe_radius, check_threshold
from ..errors import InputError
from ..estimation.bank_options import HypothesesOptions
from ..estimation.estimators import ESTIMATORS, estimator_info
from ..estimation.tiqf import TIQFOptions
from ..planning.options import PlannerOptions
from ..sensors.factory import SENSORS

__all__ = ["DEFAULT_ESTIMATORS", "DEFAULT_POLICIES", "ExperimentConfig", "object_name"]

DEFAULT_POLICIES = ("kl", "renyi", "fisher", "bhattacharyya", "wasserstein", "random")
DEFAULT_ESTIMATORS = ESTIMATORS

#: The sweep's options, each a typed group with the same name as in a session spec.
_OPTIONS: dict[str, Any] = {
    "tiqf_options": TIQFOptions,
    "hypotheses_options": HypothesesOptions,
    "planner_options": PlannerOptions,
}


def object_name(spec: str) -> str:
    """The name an object spec gets in results: a named object's name, or the file stem."""
    from ..objects import shapes
    from ..objects.data import NAMED_MESHES
    from ..objects.model import FULL_BUNNY_NAME, SHIPPED_BUNNY_NAME

    if spec in (SHIPPED_BUNNY_NAME, FULL_BUNNY_NAME, *NAMED_MESHES) or spec in shapes.BUILTIN:
        return spec
    return Path(spec).stem


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything that determines a sweep's results (not how it is executed).

    Attributes
    ----------
    object : str
        ``"bunny"``, a built-in object, or a mesh path (the one-object form).
    objects : tuple of str
        Several objects in one sweep (overrides ``object``); run ``r`` of an object
        is paired across its estimators and policies, and uses the same seeds on
        every object.
    scale_to : float or None
        Longest side of the mesh after rescaling, metres.
    policies : tuple of str
        Criteria and/or ``"random"``.
    estimators : tuple of str
        ``"tiqf"`` (the paper's registration, from the initial pose) and/or
        ``"hypotheses"`` (:mod:`activetouch.estimation.hypotheses`, with the moment-matched
        Gaussian of the initial error as its prior). What the criteria score with
        each is ``belief``'s to say (by default the 6-D belief with ``"hypotheses"``).
    runs, touches, candidates : int
        Runs per policy, touches per episode, valid candidates per decision.
    noise : float
        Contact noise standard deviation, metres.
    init_rotation_deg, init_translation_m : float
        Bounds of the initial pose error. ``init_rotation_deg=180`` is global
        localization: the orientation is uniform on SO(3) and unknown to the
        estimator, whose prior is
        :meth:`~activetouch.estimation.prior.PosePrior.unknown_orientation` with the
        model's centroid uniform in ``± init_translation_m`` per axis around the
        box centre (the true centroid plus a uniform offset of the same bound).
        Needs ``estimators=("hypotheses",)``.
    seed : int
        Base seed of every random stream.
    random_touches : int
        Random touches before the policy takes over (TIQF needs 3 points).
    max_misses : int
        Planned rays that may miss in a row before that touch is taken by the
        random policy instead (recorded in the ``fallback`` column); the
        criteria favour rays grazing the estimated silhouette, which keep missing
        the real object while the estimate is far off.
    metric_points : int
        ADD and ADI average over this many vertices (a fixed seeded subset; the
        nearest-point search of ADI still uses every vertex); 0 for all.
    tiqf_options : TIQFOptions
        The ``tiqf`` estimator's options (and its look-ahead's), as in a session.
    hypotheses_options : HypothesesOptions
        The ``hypotheses`` estimator's options (and its look-ahead's likelihood's), as in
        a session.
    planner_options : PlannerOptions
        The planner's choices, as in a session: ``belief`` (what the criteria score:
        ``"auto"``, the TIQF 4x4 belief with the ``tiqf`` estimator, the paper's, and
        the 6-D belief with ``hypotheses``; recorded per row in ``belief``), ``alpha``
        (the Rényi order), the sampler's ``max_incidence_deg``, ``mode_candidates``...
        Each of the three also takes a mapping of its fields (a JSON object). The
        sweep gives the planner its noise, the radius and, with ``table_prior``, the
        table; a ``normal_noise`` left ``None`` is the sensor's.
    symmetry : bool
        Errors (rotation, position, ADD, NEES) to the nearest symmetric equivalent
        of the true pose where the mesh maps onto itself
        (:func:`~activetouch.objects.symmetry.symmetries`); a mesh with no symmetry
        is unaffected.
    sensor : {"simulated", "bullet"}
        Who executes the touches: ``"simulated"`` (default), the project's own
        geometry (the ray's first hit, or the exact swept ball with a radius), or
        ``"bullet"``, a sphere fingertip in the Bullet physics engine
        (:class:`~activetouch.sensors.bullet.BulletSensor`; needs the
        ``physics`` extra and ``probe_radius > 0``).
    probe_radius : float
        The fingertip's radius, metres; 0 (default) is the paper's ideal point probe.
        Above 0 each executed ray starts ``2 * probe_radius`` further back along
        itself, so that the ball starts clear of the object.
    contact_point : {"centre", "front"}
        What a ball's contact is given to the estimator as: ``"centre"`` (default),
        the ball's centre with the estimator's ``probe_radius`` set, the exact model;
        ``"front"``, the ball's front on the ray (centre plus the radius along the
        ray) as a point probe's contact, what integrators do without a ball model.
    normal_noise : float or None
        The sensor also measures each contact's normal, with this s.d. (radians), and
        the estimator, the planner (a rank-3 touch) and the floor use it; ``None``
        (default): no normals.
    false_contacts : float
        The share of the policy's touches (after the random first ones) that stop
        early, at a uniform depth between the ray's origin and the object
        (:class:`~activetouch.sensors.FalseContacts`); 0 (default): none.
        The estimator's model of them is ``hypotheses={"outlier_rate": ε}``.
    table : bool
        The object rests on a table, the plane ``z = 0``: the truth is one of its
        stable poses (drawn by probability), turned at random about the vertical,
        its centroid uniform over ``± table_half_extent`` in x and y; the estimator's
        prior is :meth:`~activetouch.estimation.prior.PosePrior.resting_on` (the
        orientation unknown but for the stable poses: ``init_rotation_deg`` and
        ``init_translation_m`` do not enter); the sensor's rays stop on the table
        where they reach it first, and the planner proposes no ray through it.
        Needs ``estimators=("hypotheses",)``.
    table_half_extent : float
        Half side of the table's region, metres (default 0.15: 0.3 m × 0.3 m).
    table_prior : bool
        With ``table``: whether the estimator and the planner know of it (default).
        ``False`` is the comparison: the object is on the table and the rays stop on
        it (a touch of the table still counts as a miss of the object), but the
        prior is :class:`~activetouch.estimation.prior.UnknownOrientationPrior`, the
        whole of SO(3) with the centroid in the box over the region, and rays may be
        proposed through the table.
    stop_at : tuple of float
        The confidences at which the report reads where a robot would have stopped:
        the first touch of each run whose confidence reaches each one
        (:mod:`activetouch.report.stops`). The episodes touch on to ``touches`` either
        way, so this changes the report, not the rows (and a sweep resumes with other
        values).
    """

    object: str = "bunny"
    objects: tuple[str, ...] = ()
    scale_to: float | None = None
    policies: tuple[str, ...] = DEFAULT_POLICIES
    estimators: tuple[str, ...] = DEFAULT_ESTIMATORS
    runs: int = 6
    touches: int = 30
    candidates: int = 100
    noise: float = 0.005
    init_rotation_deg: float = 30.0
    init_translation_m: float = 0.05
    seed: int = 0
    random_touches: int = 3
    max_misses: int = 10
    metric_points: int = 5000
    tiqf_options: TIQFOptions = field(default_factory=TIQFOptions)
    hypotheses_options: HypothesesOptions = field(default_factory=HypothesesOptions)
    planner_options: PlannerOptions = field(default_factory=PlannerOptions)
    symmetry: bool = True
    sensor: str = "simulated"
    probe_radius: float = 0.0
    contact_point: str = "centre"
    normal_noise: float | None = None
    false_contacts: float = 0.0
    table: bool = False
    table_half_extent: float = 0.15
    table_prior: bool = True
    stop_at: tuple[float, ...] = (0.9, 0.95, 0.99)

    def __post_init__(self) -> None:
        for name, cls in _OPTIONS.items():
            value = getattr(self, name)
            if isinstance(value, Mapping):
                object.__setattr__(self, name, cls.build(None, **value))
            elif not isinstance(value, cls):
                raise InputError(f"{name} must be a {cls.__name__} or a mapping of its fields")
        if not self.policies:
            raise InputError("policies must name at least one policy")
        names = [object_name(o) for o in self.object_specs]
        if len(set(names)) != len(names):
            raise InputError(f"objects must have distinct names; received {', '.join(self.object_specs)}")
        if len(set(self.policies)) != len(self.policies):
            raise InputError(f"policies must not repeat; received {', '.join(self.policies)}")
        if not self.estimators or len(set(self.estimators)) != len(self.estimators):
            raise InputError(
                f"estimators must name one or more distinct estimators; received {self.estimators}"
            )
        unknown = [e for e in self.estimators if e not in ESTIMATORS]
        if unknown:
            raise InputError(f"unknown estimator(s) {', '.join(unknown)}; known: {', '.join(ESTIMATORS)}")
        if "mi" in self.policies and not all(estimator_info(e).modes for e in self.estimators):
            raise InputError(
                "the mi policy plans on the modes of the hypotheses estimator: "
                "run it with estimators=('hypotheses',) (--estimators hypotheses)"
            )
        if self.init_rotation_deg > 180:
            raise InputError(
                f"init_rotation_deg must be at most 180 (180: orientation unknown, uniform on SO(3)); "
                f"received {self.init_rotation_deg!r}"
            )
        if self.global_search and not all(estimator_info(e).global_search for e in self.estimators):
            raise InputError(
                "init_rotation_deg=180 (orientation unknown) needs the hypotheses estimator: "
                "run it with estimators=('hypotheses',) (--estimators hypotheses)"
            )
        if self.global_search and self.init_translation_m <= 0:
            raise InputError("init_rotation_deg=180 needs a position box: init_translation_m > 0")
        checks = (
            ("runs", 1),
            ("touches", 3),
            ("candidates", 1),
            ("random_touches", 3),
            ("max_misses", 1),
            ("metric_points", 0),
        )
        for name, minimum in checks:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise InputError(f"{name} must be an integer >= {minimum}; received {value!r}")
        if self.random_touches > self.touches:
            raise InputError(
                f"touches ({self.touches}) must be at least random_touches ({self.random_touches})"
            )
        for name in ("noise", "init_rotation_deg", "init_translation_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be a non-negative number; received {value!r}")
        if self.sensor not in SENSORS:
            raise InputError(f"sensor must be one of {', '.join(SENSORS)}; received {self.sensor!r}")
        if self.contact_point not in ("centre", "front"):
            raise InputError(f"contact_point must be 'centre' or 'front'; received {self.contact_point!r}")
        radius = check_probe_radius(self.probe_radius)
        if self.sensor == "bullet" and radius <= 0:
            raise InputError("the bullet sensor moves a ball: give probe_radius > 0 (--probe-radius 0.005)")
        if self.estimator_probe_radius > 0 and not all(estimator_info(e).modes for e in self.estimators):
            raise InputError(
                "a ball's centre (probe_radius > 0, contact_point 'centre') needs the hypotheses estimator: "
                "run it with --estimators hypotheses, or give the ball's front (--contact-point front)"
            )

        if self.table and not all(estimator_info(e).global_search for e in self.estimators):
            raise InputError(
                "a table (the object resting in a stable pose) needs the hypotheses estimator: "
                "run it with --estimators hypotheses"
            )
        if not (isinstance(self.table_half_extent, (int, float)) and self.table_half_extent > 0):
            raise InputError(
                f"table_half_extent must be positive metres; received {self.table_half_extent!r}"
            )
        if not (isinstance(self.false_contacts, (int, float)) and 0 <= self.false_contacts < 1):
            raise InputError(f"false_contacts must be a share in [0, 1); received {self.false_contacts!r}")
        if not self.stop_at:
            raise InputError("stop_at must name at least one confidence, e.g. (0.9,)")
        object.__setattr__(
            self, "stop_at", tuple(sorted({check_threshold(c, "stop_at") for c in self.stop_at}))
        )
        if self.normal_noise is not None:
            if not (isinstance(self.normal_noise, (int, float)) and 0 < self.normal_noise <= np.pi):
                raise InputError(f"normal_noise must be radians in (0, pi]; received {self.normal_noise!r}")
            if not all(estimator_info(e).modes for e in self.estimators):
                raise InputError(
                    "normals (normal_noise) need the hypotheses estimator: --estimators hypotheses"
                )

    @property
    def estimator_probe_radius(self) -> float:
        """The radius the estimator and planner model: the probe's for its centre, 0 for its front."""
        return float(self.probe_radius) if self.contact_point == "centre" else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (tuples as lists)."""
        data = asdict(self)
        data["planner_options"] = self.planner_options.to_dict()
        data["policies"] = list(self.policies)
        data["estimators"] = list(self.estimators)
        data["objects"] = list(self.objects)
        data["stop_at"] = list(self.stop_at)
        return data

    @property
    def global_search(self) -> bool:
        """Whether the orientation is unknown (``init_rotation_deg == 180``, or on a table): global
        localization."""
        return bool(self.init_rotation_deg >= 180 or self.table)

    @property
    def object_specs(self) -> tuple[str, ...]:
        """The objects of the sweep, as given (names or mesh paths)."""
        return self.objects if self.objects else (self.object,)
