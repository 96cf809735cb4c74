"""Planning on the mixture of modes: ``mi``, the mutual information between a touch's outcome and the pose.

A candidate ray's outcome ``y`` is a hit distance along the ray, or a miss. Under
mode ``k`` of the belief (weight ``w_k``) the ray hits with probability ``q_k``, at
a distance ``y ~ N(λ_k, s_k²)`` with ``s_k² = σ² (1 + γ_k)``, ``γ_k = g_kᵀ Σ_k g_k / σ²``
the mode's predicted variance of the hit along the point-to-plane row ``g_k``
(:mod:`activetouch.estimation.information`). The information the touch brings
about the pose splits in two (Murali et al.'s criteria score only the second, on
one Gaussian):

    I(y; x) = I(y; k) + Σ_k w_k I(y; x | k),

* ``Σ_k w_k q_k ½ log(1 + γ_k)``, the within-mode D-optimal gain where the ray hits;
* ``I(y; k) = H(y) − Σ_k w_k H(y | k)``, the mode discrimination: ``y`` is a
  one-dimensional mixture of Gaussians plus an atom for "miss", so both entropies
  need only a Gauss-Hermite quadrature per candidate and mode.

With one mode the discrimination vanishes and ``mi`` is the D-optimal score times
the hit probability. A miss that only one mode predicts is worth as much as a hit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..estimation.hypotheses import PoseBelief
from ..estimation.information import ContactNormals
from ..estimation.prior import Prior
from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .candidates import Candidates, candidates_at
from .hits import HitRule, hit_probability
from .models import BeliefModel, Choice, Decision, GaussianModel

__all__ = ["RANKING_NODES", "MixtureLookahead", "MixtureModel", "mixture_choice", "mixture_information"]

FloatArray = NDArray[np.float64]
#: Gauss-Hermite nodes of the entropy quadrature of the final choice (exact for a
#: quadratic log density; 1e-4 relative for two modes), and of the first, coarse
#: ranking of every candidate.
QUADRATURE_NODES = 32
RANKING_NODES = 8


def _entropy_of_bernoulli(q: FloatArray) -> FloatArray:
    """``-q log q - (1 - q) log(1 - q)``, 0 at 0 and 1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(q > 0, -q * np.log(np.where(q > 0, q, 1.0)), 0.0)
        terms += np.where(q < 1, -(1 - q) * np.log(np.where(q < 1, 1 - q, 1.0)), 0.0)
    return np.asarray(terms, dtype=np.float64)


def mixture_information(
    weights: FloatArray,
    lam: FloatArray,
    s2: FloatArray,
    q: FloatArray,
    gamma: FloatArray,
    nodes: int = QUADRATURE_NODES,
) -> tuple[FloatArray, FloatArray]:
    """Mode discrimination ``I(y; k)`` and within-mode gain per candidate, nats, shape (B,) each.

    Parameters
    ----------
    weights : ndarray, shape (K,)
        Mode weights, summing to 1.
    lam : ndarray, shape (B, K)
        Predicted hit distance of each candidate under each mode, metres (any finite
        value where ``q`` is 0).
    s2 : ndarray, shape (B, K)
        Its variance, square metres.
    q : ndarray, shape (B, K)
        Hit probability of each candidate under each mode.
    gamma : ndarray, shape (B, K)
        ``g_kᵀ Σ_k g_k / σ²``, the within-mode variance ratio of the hit.
    nodes : int
        Gauss-Hermite nodes per mode.

    Returns
    -------
    discrimination, within : ndarray, shape (B,)
        Their sum is the ``mi`` score.
    """
    w = np.asarray(weights, dtype=np.float64)[None, :]
    within = np.sum(w * q * 0.5 * np.log1p(gamma), axis=1)
    if w.shape[1] == 1:
        # One mode: the outcome says nothing about which mode, exactly.
        return np.zeros(len(within)), np.asarray(within, dtype=np.float64)
    points, node_weights = np.polynomial.hermite.hermgauss(nodes)
    s = np.sqrt(s2)
    # y at the nodes of every component's quadrature: (B, K, N).
    y = lam[:, :, None] + math.sqrt(2.0) * s[:, :, None] * points[None, None, :]
    with np.errstate(divide="ignore"):
        log_wq = np.log(w * q)  # (B, K); -inf where a mode predicts a miss
    # log f(y) = logsumexp_j [log w_j q_j + log N(y; λ_j, s_j²)], over j: (B, K, N).
    diff = y[:, :, :, None] - lam[:, None, None, :]
    log_normal = -0.5 * np.log(2 * math.pi * s2)[:, None, None, :] - 0.5 * diff**2 / s2[:, None, None, :]
    terms = log_wq[:, None, None, :] + log_normal
    top = np.max(terms, axis=3, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):  # no hit under any mode: log 0
        log_f = (
            top + np.log(np.sum(np.exp(terms - np.where(np.isfinite(top), top, 0.0)), axis=3, keepdims=True))
        )[..., 0]
    expected_log_f = np.einsum(
        "bkn,n->bk", np.where(np.isfinite(log_f), log_f, 0.0), node_weights
    ) / math.sqrt(math.pi)
    # H(y) of the outcome: the atom "miss" with mass P_m, plus the density f of the hits.
    miss = np.sum(w * (1.0 - q), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        atom = np.where(miss > 0, -miss * np.log(np.where(miss > 0, miss, 1.0)), 0.0)
    entropy = atom - np.sum(w * q * expected_log_f, axis=1)
    # Non-negative up to the quadrature's rounding, which the total hit mass bounds.
    conditional = np.sum(w * (_entropy_of_bernoulli(q) + q * 0.5 * np.log(2 * math.pi * math.e * s2)), axis=1)
    discrimination = np.maximum(entropy - conditional, 0.0)
    return np.asarray(discrimination, dtype=np.float64), np.asarray(within, dtype=np.float64)


@dataclass(frozen=True)
class MixtureLookahead:
    """What each candidate's outcome would be under each mode.

    ``hits[b, k]``: the ray hits at mode ``k``'s pose; ``lam``, ``s2``, ``gamma`` as in
    :func:`mixture_information`, shape (B, K); ``weights`` (K,).
    """

    weights: FloatArray
    hits: NDArray[np.bool_]
    lam: FloatArray
    s2: FloatArray
    gamma: FloatArray

    def scores(
        self, q: FloatArray, index: NDArray[np.intp] | None = None, nodes: int = QUADRATURE_NODES
    ) -> FloatArray:
        """``mi`` of candidates ``index`` (default all) for their hit probabilities ``q`` (B, K)."""
        rows = slice(None) if index is None else index
        discrimination, within = mixture_information(
            self.weights, self.lam[rows], self.s2[rows], q, self.gamma[rows], nodes
        )
        return np.asarray(discrimination + within, dtype=np.float64)

    @classmethod
    def joined(cls, parts: list[MixtureLookahead], weights: FloatArray) -> MixtureLookahead:
        """One look-ahead over every part's modes, part ``k``'s weighted by ``weights[k]``.

        The mixture of several objects' beliefs: ``mi`` then tells objects apart as
        it tells modes apart.
        """
        return cls(
            np.concatenate([w * p.weights for p, w in zip(parts, weights, strict=True)]),
            np.concatenate([p.hits for p in parts], axis=1),
            np.concatenate([p.lam for p in parts], axis=1),
            np.concatenate([p.s2 for p in parts], axis=1),
            np.concatenate([p.gamma for p in parts], axis=1),
        )


class MixtureModel(BeliefModel):
    """The belief as the mixture of the estimator's modes (``"mixture"``), for ``mi``.

    It needs the bank's :class:`PoseBelief`; with more than one mode, the planner draws
    candidates at the other modes' poses too (:meth:`other_poses`), and the choice is
    :func:`mixture_choice`'s.

    Parameters
    ----------
    model : ObjectModel
    pose_belief : GaussianModel
        The per-mode Gaussian model: each mode's information is the prior's plus the
        contacts' point-to-plane information at the mode's pose, as in ``dopt``.
    samples : int
        Poses drawn from each mode's Laplace Gaussian for hit probabilities.
    """

    name = "mixture"
    description = "the mixture"

    def __init__(
        self, model: ObjectModel, pose_belief: GaussianModel, samples: int, probe_radius: float = 0.0
    ) -> None:
        self.model, self.gaussian, self.samples = model, pose_belief, samples
        self.probe_radius = probe_radius

    def check(self, estimate: Any, points: FloatArray, prior: Prior | None) -> None:
        if not isinstance(estimate, PoseBelief):
            raise InputError(
                "planning on the mixture of modes (mi) needs the hypotheses estimator's PoseBelief; "
                f"received {type(estimate).__name__}"
            )
        super().check(estimate, points, prior)

    def other_poses(self, estimate: Any) -> list[Pose]:
        """The other modes' poses, where the rays that tell them apart are."""
        return [mode.pose for mode in estimate.modes[1:]]

    def choose(self, decision: Decision) -> Choice:
        start = time.perf_counter()
        assert decision.prior is not None
        estimate, cands = decision.estimate, decision.candidates
        look = self.lookahead(
            estimate,
            decision.points,
            decision.prior,
            cands,
            decision.normals,
            drawn_at_estimate=len(cands) == decision.at_estimate,
        )
        return mixture_choice(
            look,
            lambda short: self.hit_probabilities(estimate, cands, short),
            decision.hit_rule,
            decision.timings,
            start,
        )

    def lookahead(
        self,
        estimate: PoseBelief,
        contacts: FloatArray,
        prior: Prior,
        candidates: Candidates,
        normals: ContactNormals | None = None,
        *,
        drawn_at_estimate: bool = True,
    ) -> MixtureLookahead:
        """Outcomes of every candidate under every mode; mode 0 is the estimate's.

        ``drawn_at_estimate=False``: some candidates were drawn at other modes, so
        their hits at the estimate are cast too.
        """
        noise = self.gaussian.noise
        modes = estimate.modes
        weights = np.array([m.weight for m in modes])
        weights = weights / weights.sum()
        count = len(candidates)
        hits = np.zeros((count, len(modes)), dtype=bool)
        lam = np.zeros((count, len(modes)))
        gamma = np.zeros((count, len(modes)))
        for k, mode in enumerate(modes):
            # The rays drawn at the estimate hit it; those drawn at other modes may not.
            at_mode = (
                candidates
                if k == 0 and drawn_at_estimate
                else candidates_at(self.model, mode.pose, candidates, self.probe_radius)
            )
            hit = np.all(np.isfinite(at_mode.contacts), axis=1)
            # Every ray hits at the estimate where the candidates were drawn there: then the
            # rows are all of them, as views, not copies.
            rows = slice(None) if hit.all() else hit
            look = self.gaussian.lookahead(mode.pose, contacts, prior, _subset(at_mode, rows), normals)
            hits[:, k] = hit
            gamma[rows, k] = look.gamma
            lam[rows, k] = np.einsum(
                "ij,ij->i", at_mode.contacts[rows] - candidates.origins[rows], candidates.directions[rows]
            )
        return MixtureLookahead(weights, hits, lam, noise**2 * (1.0 + gamma), gamma)

    def hit_probabilities(
        self, estimate: PoseBelief, candidates: Candidates, index: NDArray[np.intp]
    ) -> FloatArray:
        """Hit probabilities of candidates ``index`` under each mode's Laplace Gaussian, (len(index), K)."""
        out = np.empty((len(index), len(estimate.modes)))
        origins, directions = candidates.origins[index], candidates.directions[index]
        for k, mode in enumerate(estimate.modes):
            cov = estimate.covariance if k == 0 else mode.covariance
            out[:, k] = hit_probability(
                self.model, mode.pose, cov, origins, directions, self.samples, self.probe_radius
            )
        return out


def _subset(candidates: Candidates, keep: NDArray[np.bool_] | slice) -> Candidates:
    return Candidates(
        candidates.origins[keep],
        candidates.directions[keep],
        candidates.contacts[keep],
        candidates.model_points[keep],
        candidates.normals[keep],
        candidates.drawn,
    )


def mixture_choice(
    look: MixtureLookahead,
    hit_probabilities: Callable[[NDArray[np.intp]], FloatArray],
    hit_rule: HitRule,
    timings: dict[str, float],
    start: float,
) -> Choice:
    """``mi``'s choice among the candidates: every candidate ranked with the components' mean hits,
    the best ``hit_shortlist`` scored again with ``hit_probabilities(index)`` (B, K).

    The choice follows the hit rule on the information per expected hit, ``mi / P(hit)``:
    the best among the rays that touch with probability >= ``min_hit_probability``,
    else the best ``mi``; with one mode this is exactly ``dopt``'s choice. (Choosing
    the best ``mi`` outright, the expected gain, measured worse on the bunny and the
    built-in shapes: 89 % success at 30 touches against 94 %, 50 paired runs each.)
    """
    middle = time.perf_counter()
    timings["lookahead"] = middle - start
    first = look.scores(look.hits.astype(np.float64), nodes=RANKING_NODES)
    timings["scoring"] = time.perf_counter() - middle
    middle = time.perf_counter()
    short = hit_rule.shortlisted(first)
    q = hit_probabilities(short)
    exact = look.scores(q, short)
    timings["hits"] = time.perf_counter() - middle
    scores = first.copy()
    scores[short] = exact
    hit = q @ look.weights
    threshold = hit_rule.min_probability
    likely = hit >= threshold if threshold is not None else np.zeros(len(hit), dtype=bool)
    if np.any(likely):
        pick = int(np.argmax(np.where(likely, exact / np.maximum(hit, 1e-300), -np.inf)))
    else:
        pick = int(np.argmax(exact))  # the expected gain, as the hit rule's fallback
    return Choice(int(short[pick]), scores, float(look.weights @ q[pick]))
