"""The estimators: a registry of what each is, and one ``update(log)`` adapter for each.

``tiqf`` registers every contact from the initial pose (the paper; misses carry no
information for it), ``hypotheses`` updates its bank incrementally with every event,
missed rays included. A session and a simulated episode both drive their estimator
through this interface, and ask the registry (:data:`ESTIMATOR_REGISTRY`,
:func:`estimator_info`) what belief the planner scores with it, which options type it
takes and whether it can start from an unknown orientation, instead of comparing names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from ..errors import InputError, ObservabilityError
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .bank_options import HypothesesOptions
from .hypotheses import HypothesisFilter, PoseBelief
from .log import EvidenceLog
from .prior import Prior
from .tiqf import RegistrationResult, TIQFOptions, check_observable, register_to_model

__all__ = [
    "ESTIMATORS",
    "ESTIMATOR_REGISTRY",
    "BankEstimator",
    "Estimator",
    "EstimatorInfo",
    "TIQFEstimator",
    "estimator_info",
    "make_estimator",
]


class Estimator(Protocol):
    """What a session or an episode needs of an estimator."""

    name: str
    #: Whether a missed ray changes the estimate.
    uses_misses: bool

    def update(self, log: EvidenceLog) -> PoseBelief | RegistrationResult | None:
        """The estimate from all the evidence in ``log`` (``None`` while it fixes no pose)."""
        ...


class TIQFEstimator:
    """The paper's TIQF registration of every contact, from the initial pose."""

    name = "tiqf"
    uses_misses = False

    def __init__(self, model: ObjectModel, initial: Pose, options: TIQFOptions, default_noise: float) -> None:
        self.model, self.initial, self.options, self.default_noise = model, initial, options, default_noise

    def update(self, log: EvidenceLog, *, ruled_out: bool = False) -> RegistrationResult | None:
        """Register all contacts (``None`` for fewer than three, or collinear ones); TIQF has
        no search to renew, so ``ruled_out`` changes nothing."""
        if len(log.contacts) < 3:
            return None
        try:
            return register_to_model(
                self.model,
                log.contacts,
                self.initial,
                options=self.options,
                noise=log.noise(self.default_noise),
            )
        except ObservabilityError:
            return None


class BankEstimator:
    """The ``hypotheses`` bank, updated with every contact and missed ray."""

    name = "hypotheses"
    uses_misses = True

    def __init__(
        self,
        model: ObjectModel,
        prior: Prior,
        options: HypothesesOptions,
        default_noise: float,
        seed: int,
        probe_radius: float = 0.0,
    ) -> None:
        self.bank = HypothesisFilter(model, prior, options, seed=seed, probe_radius=probe_radius)
        self.default_noise = default_noise

    def update(self, log: EvidenceLog, *, ruled_out: bool = False) -> PoseBelief | None:
        """Update the bank (``None`` for fewer than three, or collinear, contacts); ``ruled_out``
        as in :meth:`HypothesisFilter.update`."""
        contacts = log.contacts
        if len(contacts) < 3:
            return None
        try:
            check_observable(contacts, "contacts")
        except ObservabilityError:
            return None
        return self.bank.update(log.touches(self.default_noise), ruled_out=ruled_out)


@dataclass(frozen=True)
class EstimatorInfo:
    """What an estimator is, for the layers that choose one by name.

    Attributes
    ----------
    name : str
    belief : str
        The belief the planner's criteria score with it by default: ``"tiqf"`` (the
        paper's 4x4 quaternion belief) or ``"6d"`` (a Gaussian on the 6-D pose).
    options_type : type
        Its options dataclass (:class:`TIQFOptions`, :class:`HypothesesOptions`).
    global_search : bool
        Whether it can start from an unknown orientation (no initial pose).
    modes : bool
        Whether its estimate has modes (a :class:`PoseBelief`), which ``mi`` plans on.
    uses_misses : bool
        Whether a missed ray changes its estimate.
    """

    name: str
    belief: str
    options_type: type
    global_search: bool
    modes: bool
    uses_misses: bool
    build: Callable[..., Any]


#: Every estimator, by name: the paper's TIQF first, then the bank of hypotheses.
ESTIMATOR_REGISTRY: dict[str, EstimatorInfo] = {
    "tiqf": EstimatorInfo(
        "tiqf",
        "tiqf",
        TIQFOptions,
        global_search=False,
        modes=False,
        uses_misses=False,
        build=lambda model, prior, tiqf, hypotheses, noise, seed, radius: TIQFEstimator(
            model, prior.pose, tiqf, noise
        ),
    ),
    "hypotheses": EstimatorInfo(
        "hypotheses",
        "6d",
        HypothesesOptions,
        global_search=True,
        modes=True,
        uses_misses=True,
        build=lambda model, prior, tiqf, hypotheses, noise, seed, radius: BankEstimator(
            model, prior, hypotheses, noise, seed, radius
        ),
    ),
}
#: Estimator names, in the order sweeps run them.
ESTIMATORS = tuple(ESTIMATOR_REGISTRY)


def estimator_info(name: str) -> EstimatorInfo:
    """The registry's entry for ``name``; :class:`InputError` naming the known ones otherwise."""
    try:
        return ESTIMATOR_REGISTRY[name]
    except (KeyError, TypeError):
        raise InputError(f"estimator must be one of {', '.join(ESTIMATORS)}; received {name!r}") from None


def make_estimator(
    name: str,
    model: ObjectModel,
    prior: Prior,
    *,
    tiqf_options: TIQFOptions,
    hypotheses_options: HypothesesOptions,
    default_noise: float,
    seed: int,
    probe_radius: float = 0.0,
) -> TIQFEstimator | BankEstimator:
    """The adapter of estimator ``name`` (``"tiqf"`` or ``"hypotheses"``).

    ``probe_radius`` (m) is the fingertip's: only the ``hypotheses`` estimator models a
    ball (the callers refuse a ball with ``tiqf``).
    """
    info = estimator_info(name)
    if not prior.orientation_known and not info.global_search:
        raise InputError(f"an unknown orientation needs the hypotheses estimator ({name} starts from a pose)")
    estimator: TIQFEstimator | BankEstimator = info.build(
        model, prior, tiqf_options, hypotheses_options, default_noise, seed, probe_radius
    )
    return estimator
