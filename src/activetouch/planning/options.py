"""What a planner is told: how it weighs its candidates (:class:`PlannerOptions`) and
where they may come from (:class:`SamplerOptions`).

These are the planner's own choices, the same in Python, session files, the service
(``planner_options``), sweeps (``ExperimentConfig.planner_options``) and the command
line (``--planner-option KEY=VALUE``). What the planner is given by its caller is not
among them, so that each has one home: the contact noise (the session's
``default_noise``, a sweep's ``noise``), the estimator's options, the fingertip's
``probe_radius`` and the table (the prior's support plane).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .._validation import as_positive_int, build_options
from ..errors import InputError
from .candidates import check_cone, check_workspace

__all__ = ["BELIEF_CHOICES", "PlannerOptions", "SamplerOptions"]

#: What the criteria may score: the estimator's own belief, TIQF's 4x4 or the 6-D one.
BELIEF_CHOICES = ("auto", "tiqf", "6d")


@dataclass(frozen=True)
class SamplerOptions:
    """Where candidate rays may come from (:class:`~.candidates.CandidateSampler`).

    Attributes
    ----------
    margin : float
        Bounding-box margin, metres: rays start this far outside the model's box.
    forbidden_directions : tuple of ((x, y, z), half_angle)
        Rays whose direction lies within ``half_angle`` (radians) of a unit axis are
        not proposed; ``(((0, 0, 1), pi / 2),)`` forbids every ray that travels upwards.
    workspace : ((x, y, z), (x, y, z)) or None
        World-frame box (lo, hi), metres, that the ray origins must lie in (the
        robot's reach).
    max_draws : int or None
        Rays drawn at most per draw before giving up; default ``50 * n_candidates``.
    max_incidence_deg : float or None
        Candidates meeting the estimated surface more obliquely than this (degrees
        between the ray and the normal) are dropped; ``None`` (the paper): no limit.
    """

    margin: float = 0.005
    forbidden_directions: tuple[tuple[tuple[float, float, float], float], ...] = ()
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    max_draws: int | None = None
    max_incidence_deg: float | None = None

    def __post_init__(self) -> None:
        # JSON gives lists: kept as tuples of floats, so that options compare and hash.
        try:
            margin = float(self.margin)
        except (TypeError, ValueError):
            raise InputError(f"margin must be a number of metres; received {self.margin!r}") from None
        if not (np.isfinite(margin) and margin >= 0):
            raise InputError(f"margin must be a non-negative number of metres; received {self.margin!r}")
        object.__setattr__(self, "margin", margin)
        try:
            cones = [(axis, angle) for axis, angle in self.forbidden_directions]
        except (TypeError, ValueError):
            raise InputError(
                "forbidden_directions must be a list of (axis, half_angle) pairs, e.g. [[[0, 0, 1], 1.57]]"
            ) from None
        forbidden = []
        for axis, angle in cones:
            check_cone(axis, angle)
            forbidden.append((tuple(float(a) for a in axis), float(angle)))
        object.__setattr__(self, "forbidden_directions", tuple(forbidden))
        if self.workspace is not None:
            lo, hi = check_workspace(self.workspace)
            object.__setattr__(self, "workspace", (tuple(map(float, lo)), tuple(map(float, hi))))
        if self.max_draws is not None:
            object.__setattr__(self, "max_draws", as_positive_int(self.max_draws, "max_draws"))
        if self.max_incidence_deg is not None:
            limit = self.max_incidence_deg
            if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not 0 < limit <= 90:
                raise InputError(f"max_incidence_deg must be in (0, 90] degrees; received {limit!r}")
            object.__setattr__(self, "max_incidence_deg", float(limit))

    def keywords(self) -> dict[str, Any]:
        """The :class:`~.candidates.CandidateSampler` keywords these options stand for."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (tuples as lists); ``SamplerOptions(**d)`` gives them back."""
        return {
            "margin": self.margin,
            "forbidden_directions": [[list(axis), angle] for axis, angle in self.forbidden_directions],
            "workspace": None if self.workspace is None else [list(c) for c in self.workspace],
            "max_draws": self.max_draws,
            "max_incidence_deg": self.max_incidence_deg,
        }


#: The names of :class:`SamplerOptions`, which :meth:`PlannerOptions.build` also takes flat.
SAMPLER_FIELDS = tuple(f.name for f in fields(SamplerOptions))


@dataclass(frozen=True)
class PlannerOptions:
    """How a planner chooses: what it scores, how it weighs the candidates, where they come from.

    Attributes
    ----------
    belief : {"auto", "tiqf", "6d"}
        What the criteria score. ``"auto"`` (default): the estimator's own belief, the
        6-D Gaussian with ``hypotheses`` and TIQF's 4x4 quaternion belief with
        ``tiqf`` (a planner built on its own, without an estimator, takes TIQF's, the
        paper's). ``mi`` always scores the mixture of modes.
    alpha : float
        Order of the Rényi divergence.
    tangent, lookahead_iterations : bool, int
        The TIQF belief's look-ahead: see :class:`~.models.TIQFModel`.
    hit_samples, hit_shortlist, min_hit_probability : int, int, float or None
        The hit rule: see :class:`~.hits.HitRule`.
    normal_noise : float or None
        The s.d. (radians) of the normal each next touch will measure, for the 6-D
        look-ahead: a touch is then a rank-3 update (its ray's row and the normal's
        two). ``None`` (default): the touches measure no normal (a sweep whose sensor
        measures normals gives its ``normal_noise``).
    mode_candidates : int
        ``mi`` with more than one mode: this many more candidates, drawn at the
        other modes' poses (shared evenly, at least one each), besides the
        ``n_candidates`` drawn at the estimate's, so that rays aimed where only
        another mode has a feature are proposed at all. The look-ahead costs up to
        ``1 + mode_candidates / n_candidates`` times as much. 0 (the default): only
        at the estimate (why: ``docs/twins.md``). A library of objects draws at the
        other objects' poses by its own count (:class:`~.library.LibraryPlanner`).
    edge_margin : float
        With the point probe, only candidates whose contact at the estimate lies this
        many contact-noise s.d. from an edge (where the surface turns by more than 20°)
        are scored, and at least a fifth of them, the farthest from one. 0 (default):
        every candidate. A contact closer to an edge than the noise may belong to
        either face, and dopt seeks such contacts: 1 made the σ 2 mm stops at 0.9 right
        in 92 % of 180 runs instead of 88 %, at no cost measured elsewhere but a lower
        confident share at σ 5 mm (``docs/planning.md``).
    sampler : SamplerOptions
        Where the candidates may come from.
    """

    belief: str = "auto"
    alpha: float = 0.3
    tangent: bool = False
    lookahead_iterations: int = 0
    hit_samples: int = 16
    hit_shortlist: int = 32
    min_hit_probability: float | None = 0.7
    normal_noise: float | None = None
    mode_candidates: int = 0
    edge_margin: float = 0.0
    sampler: SamplerOptions = field(default_factory=SamplerOptions)

    def __post_init__(self) -> None:
        if self.belief not in BELIEF_CHOICES:
            raise InputError(
                f"belief must be one of {', '.join(BELIEF_CHOICES)} (mi scores the mixture of modes); "
                f"received {self.belief!r}"
            )
        if isinstance(self.alpha, bool) or not isinstance(self.alpha, (int, float)) or not self.alpha > 0:
            raise InputError(f"alpha, the Rényi order, must be a positive number; received {self.alpha!r}")
        as_positive_int(self.mode_candidates, "mode_candidates", minimum=0)
        if (
            isinstance(self.edge_margin, bool)
            or not isinstance(self.edge_margin, (int, float))
            or not 0.0 <= self.edge_margin <= 100.0
        ):
            raise InputError(
                f"edge_margin is in contact-noise s.d., a number in [0, 100]; received {self.edge_margin!r}"
            )
        as_positive_int(self.lookahead_iterations, "lookahead_iterations", minimum=0)
        if self.normal_noise is not None and not (
            isinstance(self.normal_noise, (int, float)) and 0 < self.normal_noise <= math.pi
        ):
            raise InputError(
                f"normal_noise must be radians in (0, pi], or None; received {self.normal_noise!r}"
            )
        if isinstance(self.sampler, Mapping):
            object.__setattr__(self, "sampler", _sampler(self.sampler))
        if not isinstance(self.sampler, SamplerOptions):
            raise InputError(f"sampler must be a SamplerOptions; received {type(self.sampler).__name__}")

    @classmethod
    def build(cls, options: PlannerOptions | None = None, **overrides: Any) -> PlannerOptions:
        """Options from an optional base and keyword overrides, with a clear error.

        The sampler's fields may be given flat (``workspace=...``) or as ``sampler``
        (a :class:`SamplerOptions` or a mapping of its fields).
        """
        start = options if options is not None else cls()
        flat = {k: overrides.pop(k) for k in SAMPLER_FIELDS if k in overrides}
        sampler = overrides.pop("sampler", start.sampler)
        if isinstance(sampler, Mapping):
            sampler = _sampler(sampler)
        if flat:
            sampler = build_options(SamplerOptions, sampler, flat, "sampler")
        if sampler is not start.sampler:
            overrides["sampler"] = sampler
        return build_options(cls, start, overrides, "planner")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`build` of it (``PlannerOptions.build(**d)``) gives the options back."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "sampler"}
        return {**out, "sampler": self.sampler.to_dict()}

    def resolved(self, belief: str) -> PlannerOptions:
        """These options with ``"auto"`` replaced by ``belief`` (the estimator's)."""
        return replace(self, belief=belief) if self.belief == "auto" else self


def _sampler(values: Mapping[str, Any]) -> SamplerOptions:
    """Sampler options from a mapping, with the known names listed for an unknown one."""
    return build_options(SamplerOptions, None, dict(values), "sampler")
