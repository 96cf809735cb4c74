"""Estimator adapters: one ``update(log)`` for each estimator, from an :class:`EvidenceLog`.

``tiqf`` registers every contact from the initial pose (the paper; misses carry no
information for it), ``hypotheses`` updates its bank incrementally with every event,
missed rays included. A session and a simulated episode both drive their estimator
through this interface.
"""

from __future__ import annotations

from typing import Protocol

from ..errors import InputError, ObservabilityError
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .hypotheses import ESTIMATORS, HypothesesOptions, HypothesisFilter, PoseBelief
from .log import EvidenceLog
from .prior import PosePrior
from .tiqf import RegistrationResult, TIQFOptions, check_observable, register_to_model

__all__ = ["BankEstimator", "Estimator", "TIQFEstimator", "make_estimator"]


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

    def update(self, log: EvidenceLog) -> RegistrationResult | None:
        """Register all contacts (``None`` for fewer than three, or collinear ones)."""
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
        prior: PosePrior,
        options: HypothesesOptions,
        default_noise: float,
        seed: int,
    ) -> None:
        self.bank = HypothesisFilter(model, prior, options, seed=seed)
        self.default_noise = default_noise

    def update(self, log: EvidenceLog) -> PoseBelief | None:
        """Update the bank (``None`` for fewer than three, or collinear, contacts)."""
        contacts = log.contacts
        if len(contacts) < 3:
            return None
        try:
            check_observable(contacts, "contacts")
        except ObservabilityError:
            return None
        return self.bank.update(log.touches(self.default_noise))


def make_estimator(
    name: str,
    model: ObjectModel,
    prior: PosePrior,
    *,
    tiqf_options: TIQFOptions,
    hypotheses_options: HypothesesOptions,
    default_noise: float,
    seed: int,
) -> TIQFEstimator | BankEstimator:
    """The adapter of estimator ``name`` (``"tiqf"`` or ``"hypotheses"``)."""
    if name == "tiqf":
        return TIQFEstimator(model, prior.pose, tiqf_options, default_noise)
    if name == "hypotheses":
        return BankEstimator(model, prior, hypotheses_options, default_noise, seed)
    raise InputError(f"estimator must be one of {', '.join(ESTIMATORS)}; received {name!r}")
