"""Hit weighting: the chance that a candidate ray touches the real object, and the rule that uses it.

The criteria favour rays grazing the estimated silhouette, which miss the real
object as soon as the estimate is a little off. A ray's hit probability is the
share of poses drawn from the belief (``N(pose, cov)`` in centroid coordinates) at
which it hits the mesh. :class:`HitRule` then chooses among the best-scoring
candidates (docs/planning.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from .._validation import as_positive_int
from ..errors import InputError
from ..estimation.hypotheses import PoseBelief
from ..geometry import so3
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..objects import raycast
from ..objects.model import ObjectModel
from .candidates import Candidates

__all__ = ["HitCache", "HitRule", "hit_probability", "sampling_covariance"]

FloatArray = NDArray[np.float64]
#: Added to the covariance's diagonal before its Cholesky factor: a belief that is exactly
#: singular in one direction (no information lost, none gained) still yields draws.
CHOLESKY_JITTER = 1e-18


def hit_probability(
    model: ObjectModel,
    pose: Pose,
    cov: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
    samples: int,
    probe_radius: float = 0.0,
) -> FloatArray:
    """Share of ``samples`` poses drawn from ``N(pose, cov)`` (centroid coordinates) at which each ray hits.

    Parameters
    ----------
    model : ObjectModel
    pose : Pose
        The estimate.
    cov : ndarray, shape (6, 6)
        Covariance of ``delta = (phi, du)`` (radians, metres).
    origins, directions : ndarray, shape (B, 3)
        World-frame rays, unit directions.
    samples : int
        Poses drawn.
    probe_radius : float
        The fingertip's radius, metres: above 0 a ray "hits" where the ball swept
        along it touches the object.

    Returns
    -------
    ndarray, shape (B,)

    Notes
    -----
    The draws depend only on ``pose`` and ``cov`` (a generator seeded from their
    bytes), so weighing candidates does not consume the caller's stream, and a ray
    gets the same value alone or in a batch.
    """
    key = np.frombuffer(np.concatenate([pose.quaternion, pose.translation, cov.ravel()]).tobytes(), np.uint32)
    rng = np.random.default_rng(key)
    try:
        chol = np.linalg.cholesky(symmetrize(cov) + CHOLESKY_JITTER * np.eye(6))
    except np.linalg.LinAlgError:
        # Singular beyond the jitter's reach (no variance about a free axis of revolution,
        # round-off of a wide mode's): a symmetric square root with the negative parts clipped.
        values, vectors = np.linalg.eigh(symmetrize(cov))
        chol = vectors * np.sqrt(np.maximum(values, 0.0))
    e = rng.standard_normal((samples, 6)) @ chol.T
    local_o, local_d = _rays_at_draws(e, pose.rotation, pose.translation, model.centroid, origins, directions)
    hit = model.touched(local_o, local_d, probe_radius)
    # The count over the draws, divided: exactly the mean of the 0/1 outcomes.
    return np.count_nonzero(hit.reshape(samples, -1), axis=0) / samples


@jit
def _rays_at_draws(
    e: FloatArray,
    rot: FloatArray,
    translation: FloatArray,
    centroid: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """World rays ``(B, 3)`` in the object frame of each drawn pose, ``(S * B, 3)``, draw by draw.

    Draw ``k`` of ``e`` (S, 6) is ``R_k = exp([e_k[:3]]_x) R`` with its centroid at
    ``t + R c + e_k[3:]``; :func:`~activetouch.objects.raycast.rays_in_frames` moves
    the rays. Microseconds instead of a dozen NumPy calls. The rays only decide hits,
    which Embree finds in float32, so rounding the products differently from NumPy
    (``tests/reference.py``, the chain this replaces) leaves the hits as they were.
    """
    count = e.shape[0]
    rots = np.empty((count, 3, 3))
    u = np.empty((count, 3))
    # The estimate's centroid, t + R c, which each draw moves by e_k[3:].
    mean = np.empty(3)
    for x in range(3):
        moved = rot[x, 0] * centroid[0] + rot[x, 1] * centroid[1] + rot[x, 2] * centroid[2]
        mean[x] = translation[x] + moved
    for k in range(count):
        g = so3.exp_matrix(e[k, 0], e[k, 1], e[k, 2])
        for x in range(3):
            for y in range(3):
                rots[k, x, y] = g[x, 0] * rot[0, y] + g[x, 1] * rot[1, y] + g[x, 2] * rot[2, y]
            u[k, x] = mean[x] + e[k, 3 + x]
    return raycast.rays_in_frames(rots, u, centroid, origins, directions)


def sampling_covariance(estimate: Any, info: FloatArray) -> FloatArray:
    """The covariance hit probabilities sample from: a :class:`PoseBelief`'s own 6x6, else ``info⁻¹``."""
    if isinstance(estimate, PoseBelief):
        return np.asarray(estimate.covariance, dtype=np.float64)
    return np.asarray(np.linalg.inv(info), dtype=np.float64)


class HitCache:
    """Hit probabilities of one decision's candidates, each estimated once."""

    def __init__(
        self,
        model: ObjectModel,
        pose: Pose,
        cov: FloatArray,
        candidates: Candidates,
        samples: int,
        probe_radius: float = 0.0,
    ) -> None:
        self.model, self.pose, self.cov, self.cands, self.samples = model, pose, cov, candidates, samples
        self.probe_radius = probe_radius
        self.known: dict[int, float] = {}

    def __call__(self, index: NDArray[np.intp]) -> FloatArray:
        new = [int(i) for i in index if int(i) not in self.known]
        if new:
            found = hit_probability(
                self.model,
                self.pose,
                self.cov,
                self.cands.origins[new],
                self.cands.directions[new],
                self.samples,
                self.probe_radius,
            )
            self.known.update(zip(new, found.tolist(), strict=True))
        return np.array([self.known[int(i)] for i in index])


class HitRule:
    """How scores and hit probabilities make a choice.

    Parameters
    ----------
    samples : int
        Poses drawn from the belief to estimate each candidate's hit probability.
    shortlist : int
        Candidates, best score first, whose hit probability is estimated.
    min_probability : float, optional
        Choose the best-scoring shortlisted candidate whose hit probability is at
        least this (default 0.7); ``None``, or when no candidate reaches it: the
        best score times hit probability (the expected gain). On the bunny (50
        paired runs, dopt, 15 touches) 0.7 gave 2.85 deg median and 0.25 missed rays
        per touch, the expected gain 3.75 deg and 0.33, and 0.9 3.75 deg and 0.13
        (``docs/planning.md``).
    """

    def __init__(self, samples: int = 16, shortlist: int = 32, min_probability: float | None = 0.7) -> None:
        self.samples = as_positive_int(samples, "hit_samples")
        self.shortlist = as_positive_int(shortlist, "hit_shortlist")
        if min_probability is not None and not 0.0 <= min_probability <= 1.0:
            raise InputError(f"min_hit_probability must be in [0, 1]; received {min_probability!r}")
        self.min_probability = min_probability

    def pick(self, scores: FloatArray, hits: HitCache) -> tuple[int, float]:
        """The candidate chosen by ``scores`` and its hit probability."""
        short = self.shortlisted(scores)
        return self.choose(short, scores[short], hits(short))

    def shortlisted(self, scores: FloatArray) -> NDArray[np.intp]:
        """Indices of the ``shortlist`` best scores, best first (ties in candidate order).

        The first ``shortlist`` of a stable sort of all the scores, found by sorting
        only the scores no lower than the ``shortlist``-th best: every higher score is
        among them, and those equal to it keep their candidate order.
        """
        k = self.shortlist
        if len(scores) <= k:
            return np.argsort(-scores, kind="stable")
        cut = -np.partition(-scores, k - 1)[k - 1]
        top = np.flatnonzero(scores >= cut)
        return top[np.argsort(-scores[top], kind="stable")][:k]

    def choose(
        self, short: NDArray[np.intp], scores: FloatArray, probability: FloatArray
    ) -> tuple[int, float]:
        """The choice among shortlisted candidates, given their scores and hit probabilities."""
        value = scores * probability
        if self.min_probability is not None:
            likely = probability >= self.min_probability
            if np.any(likely):
                value = np.where(likely, scores, -np.inf)
        pick = int(np.argmax(value))
        return int(short[pick]), float(probability[pick])
