"""How a planner weighs its candidates (:class:`PlannerOptions`), and which keywords are the sampler's."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import as_positive_int, build_options
from ..errors import InputError
from ..estimation.bank_options import HypothesesOptions
from ..estimation.tiqf import TIQFOptions

__all__ = ["SAMPLER_KEYWORDS", "PlannerOptions"]


@dataclass(frozen=True)
class PlannerOptions:
    """How a planner weighs the candidates: everything but where they come from.

    Where candidates may come from is the :class:`~.candidates.CandidateSampler`'s
    (``margin``, ``forbidden_directions``, ``workspace``, ``max_draws``,
    ``max_incidence_deg``, ``support_plane``, ``probe_radius``), given to the planner
    as ``sampler=``.

    Attributes
    ----------
    alpha : float
        Order of the Rényi divergence.
    noise : float
        Contact noise standard deviation σ (m) of the 6-D look-ahead.
    tangent, lookahead_iterations : bool, int
        The TIQF belief's look-ahead: see :class:`~.models.TIQFModel`.
    tiqf_options : TIQFOptions
        Filter options (rho, pairing) of the TIQF look-ahead, as in the registration.
    hypotheses_options : HypothesesOptions
        Likelihood options (``min_cos``, ``cost_cap``) of the 6-D belief's
        information, as in the estimator.
    hit_samples, hit_shortlist, min_hit_probability : int, int, float or None
        The hit rule: see :class:`~.hits.HitRule`.
    normal_noise : float or None
        The s.d. (radians) of the normal each next touch will measure, for the 6-D
        look-ahead: a touch is then a rank-3 update (its ray's row and the normal's
        two). ``None`` (default): the touches measure no normal.
    mode_candidates : int
        ``mi`` with more than one mode: this many more candidates, drawn at the
        other modes' poses (shared evenly, at least one each), besides the
        ``n_candidates`` drawn at the estimate's, so that rays aimed where only
        another mode has a feature are proposed at all. The look-ahead costs up to
        ``1 + mode_candidates / n_candidates`` times as much. 0 (the default): only
        at the estimate (why: ``docs/twins.md``). A library of objects draws at the
        other objects' poses by its own count (:class:`~.library.LibraryPlanner`).
    """

    alpha: float = 0.3
    noise: float = 0.005
    tangent: bool = False
    lookahead_iterations: int = 0
    tiqf_options: TIQFOptions = field(default_factory=TIQFOptions)
    hypotheses_options: HypothesesOptions = field(default_factory=HypothesesOptions)
    hit_samples: int = 16
    hit_shortlist: int = 32
    min_hit_probability: float | None = 0.7
    normal_noise: float | None = None
    mode_candidates: int = 0

    def __post_init__(self) -> None:
        as_positive_int(self.mode_candidates, "mode_candidates", minimum=0)
        if self.normal_noise is not None and not (
            isinstance(self.normal_noise, (int, float)) and 0 < self.normal_noise <= np.pi
        ):
            raise InputError(
                f"normal_noise must be radians in (0, pi], or None; received {self.normal_noise!r}"
            )
        if not (isinstance(self.noise, (int, float)) and np.isfinite(self.noise) and self.noise > 0):
            raise InputError(f"noise must be a positive number of metres; received {self.noise!r}")
        if not isinstance(self.tiqf_options, TIQFOptions):
            raise InputError("tiqf_options must be an activetouch.TIQFOptions")
        if not isinstance(self.hypotheses_options, HypothesesOptions):
            raise InputError("hypotheses_options must be an activetouch.HypothesesOptions")

    @classmethod
    def build(cls, options: PlannerOptions | None = None, **overrides: Any) -> PlannerOptions:
        """Options from an optional base and keyword overrides, with a clear error."""
        return build_options(cls, options, overrides, "planner")


#: The keywords of :func:`make_planner` that go to the candidate sampler.
SAMPLER_KEYWORDS = (
    "margin",
    "forbidden_directions",
    "workspace",
    "max_draws",
    "max_incidence_deg",
    "support_plane",
    "probe_radius",
)
