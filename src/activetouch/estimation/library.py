"""Which of several objects: the belief over (object, pose) of a library of models.

One bank of hypotheses per model takes the same touches. Each model's modes carry
their Laplace evidence ``Z_km`` (:mod:`activetouch.estimation.modes`), the
likelihood of the touches integrated over that mode's poses; the model's evidence
is their sum, ``Z_k = Σ_m Z_km``, and the posterior of the object is

    P(k | touches) = π_k Z_k / Σ_j π_j Z_j,

with ``π`` the prior over the library (uniform by default). The objectives of all
models share their constants (the same noise, the same prior over the pose, the
same miss and cap terms), so their evidences compare. Each model's evidence is taken
over its own modes and every other bank's, refitted to it
(:func:`~activetouch.estimation.hypotheses.library_evidence`): otherwise a bank that
missed a basin another found would lose its object the probability the touches give it.
The belief over (object, pose) is then the mixture of every model's modes weighted by ``P(k) w_km``; the
estimate is the most probable object's, and its confidence is the mass of that
object *and* a pose within the tolerance: ``P(k̂) · confidence_k̂``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..geometry.pose import Pose
from .belief import PoseBelief

__all__ = ["LibraryBelief", "library_belief", "modes_log_evidence"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LibraryBelief:
    """The belief over (object, pose) of a library of models.

    Attributes
    ----------
    names : tuple of str
        The models, in the library's order.
    beliefs : tuple of PoseBelief
        Each model's own estimate from the same touches.
    log_evidence : ndarray, shape (K,)
        ``log Z_k``, nats: the log of the sum of the model's modes' Laplace evidences.
    probabilities : ndarray, shape (K,)
        ``P(k | touches)``, summing to 1.
    confidence_threshold : float
        :attr:`confident` when :attr:`confidence` reaches it.
    """

    names: tuple[str, ...]
    beliefs: tuple[PoseBelief, ...]
    log_evidence: FloatArray
    probabilities: FloatArray
    confidence_threshold: float = 0.9

    @property
    def best(self) -> int:
        """Index of the most probable object (the first of equals)."""
        return int(np.argmax(self.probabilities))

    @property
    def name(self) -> str:
        """The most probable object."""
        return self.names[self.best]

    @property
    def probability(self) -> float:
        """Its posterior probability."""
        return float(self.probabilities[self.best])

    @property
    def estimate(self) -> PoseBelief:
        """The most probable object's pose belief."""
        return self.beliefs[self.best]

    @property
    def pose(self) -> Pose:
        """The most probable object's estimated pose."""
        return self.estimate.pose

    @property
    def confidence(self) -> float:
        """The probability that the object is :attr:`name` and its pose within the tolerance."""
        return float(self.probability * self.estimate.confidence)

    @property
    def confident(self) -> bool:
        """:attr:`confidence` at least :attr:`confidence_threshold`: object and pose can be trusted."""
        return bool(self.confidence >= self.confidence_threshold)

    def to_dict(self) -> dict[str, Any]:
        """JSON: ``object`` (the most probable) with its ``probability``, ``confidence`` and
        ``confident`` (object and pose), ``objects`` (each model's ``name``,
        ``probability`` and ``log_evidence``, in the library's order) and ``estimate``,
        the most probable object's :meth:`PoseBelief.to_dict`."""
        return {
            "object": self.name,
            "probability": self.probability,
            "confidence": self.confidence,
            "confident": self.confident,
            "objects": [
                {"name": n, "probability": float(p), "log_evidence": float(z)}
                for n, p, z in zip(self.names, self.probabilities, self.log_evidence, strict=True)
            ],
            "estimate": self.estimate.to_dict(),
        }


def library_belief(
    names: tuple[str, ...],
    beliefs: tuple[PoseBelief, ...],
    prior: Any = None,
    confidence_threshold: float = 0.9,
    log_evidence: Any = None,
) -> LibraryBelief:
    """The posterior over objects from each model's belief (the module's formula).

    Parameters
    ----------
    names : tuple of str
    beliefs : tuple of PoseBelief
        One per model, from the same touches.
    prior : array-like, shape (K,), optional
        Prior probabilities of the objects (normalised here); default uniform.
    confidence_threshold : float
    log_evidence : array-like, shape (K,), optional
        Each model's log evidence; default the sum over its own belief's modes.
        Sessions and sweeps pass :func:`~activetouch.estimation.hypotheses.library_evidence`,
        which also scores every other bank's modes under each model.
    """
    if len(names) != len(beliefs) or not beliefs:
        raise InputError(f"a library needs one belief per name; received {len(names)} and {len(beliefs)}")
    if prior is None:
        log_prior = np.zeros(len(names))
    else:
        weights = np.asarray(prior, dtype=np.float64)
        if weights.shape != (len(names),) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise InputError(f"the object prior must be {len(names)} numbers >= 0; received {prior!r}")
        if not weights.sum() > 0:
            raise InputError("the object prior must give some object a positive probability")
        with np.errstate(divide="ignore"):
            log_prior = np.log(weights / weights.sum())
    if log_evidence is None:
        log_z = np.array([modes_log_evidence(b.modes) for b in beliefs])
    else:
        log_z = np.asarray(log_evidence, dtype=np.float64)
        if log_z.shape != (len(names),):
            raise InputError(
                f"log_evidence must hold one value per object ({len(names)}); received {log_z.shape}"
            )
    total = log_z + log_prior
    finite = np.isfinite(total)
    probabilities = np.zeros(len(names))
    if np.any(finite):
        shifted = np.exp(total[finite] - np.max(total[finite]))
        probabilities[finite] = shifted / shifted.sum()
    else:  # no model has a finite evidence: nothing tells them apart
        probabilities[:] = np.exp(log_prior) if prior is not None else 1.0 / len(names)
    return LibraryBelief(tuple(names), tuple(beliefs), log_z, probabilities, float(confidence_threshold))


def modes_log_evidence(modes: Any) -> float:
    """``log Σ_m Z_m`` over modes' Laplace evidences (:attr:`Mode.log_evidence`), nats; ``-inf`` for none."""
    values = np.array([m.log_evidence for m in modes], dtype=np.float64)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return -math.inf
    top = float(np.max(values))
    return top + math.log(float(np.sum(np.exp(values - top))))
