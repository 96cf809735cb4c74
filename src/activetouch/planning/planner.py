"""Next-best touch: candidate rays, batched one-step look-ahead, information gain.

Candidates are rays on the faces of the object's bounding box at the estimated
pose (docs/method.md §3): a face is drawn with probability proportional to its area,
a uniform point on it is the ray origin, the inward face normal its direction.
Each ray's predicted contact is its first hit on the mesh at the estimated pose;
one TIQF update with the pairs that contact adds gives a hypothetical posterior
for every candidate at once, and the criterion ranks them by how far that
posterior moves from the prior.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._validation import as_float_array, as_points, as_positive_int, check_finite
from ..errors import InputError, NumericalError, PlanningError
from ..estimation import quaternion_filter
from ..estimation.hypotheses import HypothesesOptions, PoseBelief
from ..estimation.information import contact_information, information_rows
from ..estimation.prior import PosePrior
from ..estimation.tiqf import RegistrationResult, TIQFOptions, register_to_model
from ..geometry import so3
from ..geometry.pose import Pose
from ..geometry.quaternion import align_sign, pseudo_measurement_matrix
from ..objects.model import ObjectModel
from .criteria import CRITERIA, get_criterion

__all__ = ["Candidates", "NextBestTouch", "Proposal", "RandomTouch", "box_rays", "make_planner"]

FloatArray = NDArray[np.float64]
PHASES = ("sampling", "raycast", "lookahead", "scoring", "hits")
BELIEFS = ("tiqf", "6d")


@dataclass(frozen=True)
class Candidates:
    """Valid candidate touches, in draw order (world frame, metres).

    Attributes
    ----------
    origins, directions : ndarray, shape (B, 3)
        Ray origins and unit directions.
    contacts : ndarray, shape (B, 3)
        Predicted contacts: first hits on the mesh at the estimated pose.
    model_points : ndarray, shape (B, 3)
        The same points in the object frame, ``R̂^T (ŝ - t̂)``.
    normals : ndarray, shape (B, 3)
        Unit surface normals there, world frame (the sign follows the mesh's winding).
    drawn : int
        Rays drawn to find these (misses and excluded rays included).
    """

    origins: FloatArray
    directions: FloatArray
    contacts: FloatArray
    model_points: FloatArray
    normals: FloatArray
    drawn: int

    def __len__(self) -> int:
        return int(self.origins.shape[0])


@dataclass(frozen=True)
class Proposal:
    """The chosen touch and everything that was weighed to choose it.

    Attributes
    ----------
    origin, direction : ndarray, shape (3,)
        The ray to execute, world frame; ``direction`` is a unit vector.
    predicted_contact : ndarray, shape (3,)
        Where the ray should touch if the estimate is right.
    score : float
        The criterion's value for this ray (0 for the random policy).
    index : int
        Index of the chosen ray in ``candidates``.
    criterion : str
        The criterion's name, or ``"random"``.
    candidates : Candidates
        Every valid candidate.
    scores : ndarray, shape (B,)
        Criterion value of every candidate.
    timings : dict of str to float
        Seconds spent in each phase: sampling, raycast, lookahead, scoring, hits.
    hit_probability : float or None
        Predicted probability that the ray touches the object, from poses drawn from
        the 6-D belief; ``None`` where no prior was given to weigh it with.
    choices : dict of str to int
        With ``compare=`` on the 6-D belief: the candidate each named criterion would
        have chosen among the same candidates, by the same rule.
    """

    origin: FloatArray
    direction: FloatArray
    predicted_contact: FloatArray
    score: float
    index: int
    criterion: str
    candidates: Candidates = field(repr=False)
    scores: FloatArray = field(repr=False)
    timings: dict[str, float] = field(default_factory=dict)
    hit_probability: float | None = None
    choices: dict[str, int] = field(default_factory=dict)


def box_rays(
    bounds: FloatArray, margin: float, pose: Pose, count: int, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Rays on the faces of a posed, enlarged bounding box, pointing inwards.

    Parameters
    ----------
    bounds : ndarray, shape (2, 3)
        Object-frame box, min and max corners (metres).
    margin : float
        Added on every side (metres).
    pose : Pose
        Pose of the box in the world.
    count : int
        Number of rays.
    rng : numpy.random.Generator

    Returns
    -------
    origins, directions : ndarray, shape (count, 3)
        World frame; directions are unit inward face normals.
    """
    lo, hi = bounds[0] - margin, bounds[1] + margin
    size = hi - lo
    # Faces in the order -x, +x, -y, +y, -z, +z; face k is normal to axis k // 2.
    areas = np.repeat([size[1] * size[2], size[0] * size[2], size[0] * size[1]], 2)
    face = rng.choice(6, size=count, p=areas / areas.sum())
    local = lo + rng.random((count, 3)) * size
    axis = face // 2
    positive = face % 2 == 1
    rows = np.arange(count)
    local[rows, axis] = np.where(positive, hi[axis], lo[axis])
    normal = np.zeros((count, 3))
    normal[rows, axis] = np.where(positive, -1.0, 1.0)
    rot = pose.rotation
    return local @ rot.T + pose.translation, normal @ rot.T


class NextBestTouch:
    """Chooses the touch whose predicted contact changes the pose belief the most.

    Parameters
    ----------
    model : ObjectModel
        The object.
    criterion : str
        A name in :data:`activetouch.divergence.CRITERIA` (``"kl"``, ``"renyi"``,
        ``"fisher"``, ``"bhattacharyya"``, ``"wasserstein"``, or one added with
        :func:`~activetouch.divergence.register_criterion`).
    n_candidates : int
        Valid candidate rays to evaluate per decision.
    alpha : float
        Order of the Rényi divergence.
    margin : float
        Bounding-box margin, metres.
    tangent : bool
        Score on the 3-D tangent space orthogonal to the prior mean instead of
        the 4-D quaternion (removes the unmeasured direction along the state).
    lookahead_iterations : int
        0 (default): one update from the current posterior with the pairs the
        predicted contact adds. ``K > 0``: K full TIQF iterations on the augmented
        contacts, correspondences included, from the current estimate.
    forbidden_directions : sequence of (axis, half_angle)
        Rays whose direction lies within ``half_angle`` (radians) of a unit
        ``axis`` are not considered; ``[((0, 0, 1), pi / 2)]`` forbids every ray
        that travels upwards, i.e. approaches from below a table.
    workspace : (lo, hi), optional
        World-frame box the ray origins must lie in (the robot's reach).
    max_draws : int, optional
        Rays drawn at most per decision before giving up; default
        ``50 * n_candidates``.
    max_incidence_deg : float, optional
        Discard candidates that meet the estimated surface more obliquely than
        this (angle between the ray and the surface normal). The information gain
        favours rays grazing the silhouette, which miss the real object as soon
        as the estimate is a little off; a limit such as 70 keeps them out.
        ``None`` (the paper): no limit.
    options : TIQFOptions, optional
        Filter options (rho, pairing) for the look-ahead; as in the registration.
    hypotheses_options : HypothesesOptions, optional
        Likelihood options (``min_cos``, ``cost_cap``) of the 6-D belief's
        information, as in the estimator.
    belief : {"tiqf", "6d"}
        ``"tiqf"`` (the paper): the criterion compares TIQF 4x4 quaternion beliefs.
        ``"6d"``: it compares Gaussian beliefs on the 6-D pose perturbation in
        centroid coordinates (see :mod:`activetouch.hypotheses`), whose information
        is the prior's plus the point-to-plane information of the contacts at the
        estimate; a candidate with predicted hit ``p`` and normal ``n`` adds
        ``g gᵀ / σ²`` with ``g = [(p - u) × n ; n]``. The mean does not move, so the
        look-ahead is exact and cheap (Sherman-Morrison). Each of the best
        ``hit_shortlist`` candidates is then weighed by its probability of touching
        the object under poses drawn from the belief, so rays that graze the
        estimated silhouette, and would miss the real object, lose. Needs the
        ``prior`` argument of :meth:`propose`.
    noise : float
        Contact noise standard deviation σ (m) of the 6-D look-ahead.
    hit_samples : int
        Poses drawn from the belief to estimate each candidate's hit probability.
    hit_shortlist : int
        Candidates, best first, whose hit probability is estimated (6-D belief).
    min_hit_probability : float, optional
        6-D belief: choose the best-scoring shortlisted candidate whose hit
        probability is at least this (default 0.7); ``None``, or when no candidate
        reaches it: the best score times hit probability (the expected gain). On
        the bunny (50 paired runs, dopt, 15 touches) 0.7 gave 2.85 deg median and
        0.25 missed rays per touch, the expected gain 3.75 deg and 0.33, and 0.9
        3.75 deg and 0.13 (``docs/planning.md``).
    """

    def __init__(
        self,
        model: ObjectModel,
        criterion: str = "kl",
        n_candidates: int = 100,
        *,
        alpha: float = 0.3,
        margin: float = 0.005,
        tangent: bool = False,
        lookahead_iterations: int = 0,
        forbidden_directions: Sequence[tuple[Any, float]] = (),
        workspace: tuple[Any, Any] | None = None,
        max_draws: int | None = None,
        max_incidence_deg: float | None = None,
        options: TIQFOptions | None = None,
        hypotheses_options: HypothesesOptions | None = None,
        belief: str = "tiqf",
        noise: float = 0.005,
        hit_samples: int = 16,
        hit_shortlist: int = 32,
        min_hit_probability: float | None = 0.7,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        self.model = model
        self.criterion = str(criterion)
        self._score_fn = None if self.criterion == "random" else get_criterion(self.criterion, alpha=alpha)
        self.n_candidates = as_positive_int(n_candidates, "n_candidates")
        self.alpha = alpha
        self.margin = float(margin)
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise InputError(f"margin must be a non-negative number of metres; received {margin!r}")
        self.tangent = bool(tangent)
        self.lookahead_iterations = as_positive_int(lookahead_iterations, "lookahead_iterations", minimum=0)
        self.forbidden = [_check_cone(axis, angle) for axis, angle in forbidden_directions]
        self.workspace = None if workspace is None else _check_workspace(workspace)
        self.max_draws = (
            50 * self.n_candidates if max_draws is None else as_positive_int(max_draws, "max_draws")
        )
        self.options = options if options is not None else TIQFOptions()
        self.hypotheses_options = (
            hypotheses_options if hypotheses_options is not None else HypothesesOptions()
        )
        if max_incidence_deg is None:
            self._min_cos = -1.0
        else:
            limit = float(max_incidence_deg)
            if not 0 < limit <= 90:
                raise InputError(
                    f"max_incidence_deg must be in (0, 90] degrees; received {max_incidence_deg!r}"
                )
            self._min_cos = math.cos(math.radians(limit))
        self.max_incidence_deg = max_incidence_deg
        if belief not in BELIEFS:
            raise InputError(f"belief must be one of {', '.join(BELIEFS)}; received {belief!r}")
        self.belief = belief
        if not (isinstance(noise, (int, float)) and np.isfinite(noise) and noise > 0):
            raise InputError(f"noise must be a positive number of metres; received {noise!r}")
        self.noise = float(noise)
        self.hit_samples = as_positive_int(hit_samples, "hit_samples")
        self.hit_shortlist = as_positive_int(hit_shortlist, "hit_shortlist")
        if min_hit_probability is not None and not 0.0 <= min_hit_probability <= 1.0:
            raise InputError(f"min_hit_probability must be in [0, 1]; received {min_hit_probability!r}")
        self.min_hit_probability = min_hit_probability

    # candidates ------------------------------------------------------------------------

    def _allowed(self, origins: FloatArray, directions: FloatArray) -> NDArray[np.bool_]:
        keep = np.ones(len(origins), dtype=bool)
        for axis, cos_limit in self.forbidden:
            keep &= directions @ axis <= cos_limit
        if self.workspace is not None:
            lo, hi = self.workspace
            keep &= np.all((origins >= lo) & (origins <= hi), axis=1)
        return keep

    def candidates(
        self, pose: Pose, rng: np.random.Generator, timings: dict[str, float] | None = None
    ) -> Candidates:
        """Draw rays until ``n_candidates`` hit the mesh at ``pose`` and obey the constraints."""
        clock = timings if timings is not None else {}
        clock.setdefault("sampling", 0.0)
        clock.setdefault("raycast", 0.0)
        wanted = self.n_candidates
        parts: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
        found = drawn = 0
        hit_rate = 0.5
        while found < wanted:
            if drawn >= self.max_draws:
                raise PlanningError(
                    f"only {found} of {wanted} candidate rays hit {self.model.name!r} at the estimated pose "
                    f"after {drawn} draws; relax forbidden_directions/workspace, increase max_draws, or "
                    "check that the estimated pose places the object inside the workspace"
                )
            batch = min(max(math.ceil(1.1 * (wanted - found) / hit_rate), 16), self.max_draws - drawn)
            start = time.perf_counter()
            origins, directions = box_rays(self.model.bounds, self.margin, pose, batch, rng)
            keep = self._allowed(origins, directions)
            origins, directions = origins[keep], directions[keep]
            middle = time.perf_counter()
            hits = self.model.cast(origins, directions, pose)
            valid = hits.hit
            normals = self.model.face_normals[np.where(valid, hits.triangles, 0)] @ pose.rotation.T
            if self._min_cos > -1.0:
                valid = valid & (np.abs(np.einsum("ij,ij->i", normals, directions)) >= self._min_cos)
            clock["sampling"] += middle - start
            clock["raycast"] += time.perf_counter() - middle
            drawn += batch
            hit_rate = max(0.05, float(np.count_nonzero(valid)) / batch)
            parts.append((origins[valid], directions[valid], hits.locations[valid], normals[valid]))
            found += int(np.count_nonzero(valid))
        o, d, s, n = (np.concatenate([p[k] for p in parts])[:wanted] for k in range(4))
        return Candidates(o, d, s, pose.inverse_apply(s), n, drawn)

    # look-ahead -----------------------------------------------------------------------

    def lookahead(
        self, estimate: RegistrationResult, contacts: FloatArray, candidates: Candidates
    ) -> tuple[FloatArray, FloatArray]:
        """Hypothetical posteriors ``(B, 4)``, ``(B, 4, 4)``, one per candidate, batched."""
        if self.lookahead_iterations == 0:
            return self._single_update(estimate, contacts, candidates)
        return self._iterated(estimate, contacts, candidates)

    def _single_update(
        self, estimate: RegistrationResult, contacts: FloatArray, candidates: Candidates
    ) -> tuple[FloatArray, FloatArray]:
        # The pairs the new point adds: with consecutive pairing (the paper), the pair
        # (last contact, new contact); with the other pairings, every (i, new) pair.
        partners = (
            [len(contacts) - 1] if self.options.pairing == "consecutive" else list(range(len(contacts)))
        )
        ds = candidates.contacts[:, None, :] - contacts[partners][None, :, :]
        do = candidates.model_points[:, None, :] - estimate.model_points[partners][None, :, :]
        h = pseudo_measurement_matrix(ds, do)
        post_x, post_cov, norm = quaternion_filter.update_shared_prior(
            estimate.quaternion, estimate.covariance, h, self.options.rho
        )
        _check_norms(norm)
        return align_sign(post_x, estimate.quaternion), post_cov

    def _iterated(
        self, estimate: RegistrationResult, contacts: FloatArray, candidates: Candidates
    ) -> tuple[FloatArray, FloatArray]:
        """K full TIQF iterations per candidate, by the registration loop itself.

        One loop serves registration and look-ahead (compiled where numba is
        installed); the step and stall tests are disabled so that exactly K
        iterations run, as the option promises.
        """
        from dataclasses import replace

        k = self.lookahead_iterations
        opts = replace(
            self.options, max_iterations=k, rotation_tol=1e-300, translation_tol=1e-300, stall_patience=k + 1
        )
        means = np.empty((len(candidates), 4))
        covs = np.empty((len(candidates), 4, 4))
        for b in range(len(candidates)):
            augmented = np.vstack([contacts, candidates.contacts[b]])
            result = register_to_model(self.model, augmented, estimate.pose, options=opts)
            means[b], covs[b] = result.quaternion, result.covariance
        return align_sign(means, estimate.quaternion), covs

    # scoring --------------------------------------------------------------------------

    def score(
        self, prior_mean: FloatArray, prior_cov: FloatArray, post_mean: FloatArray, post_cov: FloatArray
    ) -> FloatArray:
        """Criterion value ``D(posterior ‖ prior)`` per candidate, shape (B,)."""
        assert self._score_fn is not None
        post_mean = align_sign(post_mean, prior_mean)
        if self.tangent:
            basis = _tangent_basis(prior_mean)
            post_mean, prior_mean = post_mean @ basis, prior_mean @ basis
            post_cov = np.swapaxes(basis, 0, 1) @ post_cov @ basis
            prior_cov = basis.T @ prior_cov @ basis
        count = post_mean.shape[0]
        # The prior goes in unbatched: the criteria compute its terms once.
        scores = np.broadcast_to(self._score_fn(post_mean, post_cov, prior_mean, prior_cov), (count,))
        if not np.all(np.isfinite(scores)):
            bad = int(np.count_nonzero(~np.isfinite(scores)))
            raise NumericalError(
                f"criterion {self.criterion!r} gave {bad} non-finite score(s) of {count}; "
                "the covariances are singular to working precision (try tangent=True)"
            )
        return np.asarray(scores, dtype=np.float64)

    # decision -------------------------------------------------------------------------

    # the 6-D belief ----------------------------------------------------------------------

    def information_6d(self, pose: Pose, contacts: FloatArray, prior: PosePrior) -> FloatArray:
        """Information (6, 6) at ``pose``: prior plus point-to-plane information of ``contacts``.

        Centroid coordinates ``(phi, du)``, whitened by :attr:`noise`, with the
        likelihood options of :attr:`hypotheses_options` (see
        :func:`~activetouch.estimation.information.contact_information`).
        """
        return contact_information(self.model, pose, contacts, self.noise, prior, self.hypotheses_options)

    def candidate_directions(self, pose: Pose, candidates: Candidates) -> FloatArray:
        """Whitened measurement directions ``g / σ`` (B, 6) of the candidates' predicted contacts."""
        u = pose.translation + pose.rotation @ self.model.centroid
        g = information_rows(candidates.contacts, candidates.normals, u)
        return np.asarray(g / self.noise, dtype=np.float64)

    def lookahead_6d(self, info: FloatArray, g: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Prior covariance (6, 6), posterior covariances (B, 6, 6) and ``γ = gᵀ Σ g`` (B,).

        ``Σ⁺ = Σ - Σg gᵀΣ / (1 + γ)`` (Sherman-Morrison), the exact posterior of
        adding ``g gᵀ`` to the information ``Σ⁻¹``.
        """
        cov = np.linalg.inv(info)
        cov = 0.5 * (cov + cov.T)
        sg = g @ cov
        gamma = np.einsum("bi,bi->b", sg, g)
        post = cov[None] - sg[:, :, None] * sg[:, None, :] / (1.0 + gamma)[:, None, None]
        return cov, post, gamma

    def hit_probability(
        self, pose: Pose, cov: FloatArray, origins: FloatArray, directions: FloatArray
    ) -> FloatArray:
        """Share of poses drawn from ``N(pose, cov)`` (centroid coordinates) at which each ray hits.

        The draws depend only on ``pose`` and ``cov`` (a generator seeded from
        their bytes), so weighing candidates does not consume the caller's stream.
        """
        key = np.frombuffer(
            np.concatenate([pose.quaternion, pose.translation, cov.ravel()]).tobytes(), np.uint32
        )
        rng = np.random.default_rng(key)
        chol = np.linalg.cholesky(0.5 * (cov + cov.T) + 1e-18 * np.eye(6))
        e = rng.standard_normal((self.hit_samples, 6)) @ chol.T
        rot = so3.exp(e[:, :3]) @ pose.rotation
        u = pose.translation + pose.rotation @ self.model.centroid + e[:, 3:]
        trans = u - rot @ self.model.centroid
        local_o = np.matmul(origins[None] - trans[:, None], rot).reshape(-1, 3)
        local_d = np.matmul(np.broadcast_to(directions, (len(rot), *directions.shape)), rot).reshape(-1, 3)
        hit = self.model.first_triangles(local_o, local_d) >= 0
        return np.asarray(hit.reshape(len(rot), -1).mean(axis=0), dtype=np.float64)

    # decision -------------------------------------------------------------------------

    def propose(
        self,
        estimate: Any,
        contacts: Any,
        rng: np.random.Generator,
        *,
        prior: PosePrior | None = None,
        compare: tuple[str, ...] = (),
    ) -> Proposal:
        """Choose the next touch.

        Parameters
        ----------
        estimate : RegistrationResult or PoseBelief
            The current estimate from ``contacts``. The TIQF belief needs a
            :class:`~activetouch.tiqf.RegistrationResult`; the 6-D belief takes either
            (a :class:`~activetouch.hypotheses.PoseBelief`'s own covariance then
            drives the hit probabilities, else the planning information's inverse).
        contacts : array-like, shape (n, 3)
            The contacts that the estimate used, in acquisition order.
        rng : numpy.random.Generator
            Source of the candidate rays (and of the pick, for the random policy).
        prior : PosePrior, optional
            The pose prior; needed by the 6-D belief, and with the TIQF belief it
            adds the chosen ray's hit probability to the proposal.
        compare : tuple of str
            6-D belief only: criteria whose choice among the same candidates is
            reported in :attr:`Proposal.choices` (to measure how often they agree).

        Returns
        -------
        Proposal
        """
        points = self._check(estimate, contacts, rng, prior)
        timings: dict[str, float] = {name: 0.0 for name in PHASES}
        pose = estimate.pose
        cands = self.candidates(pose, rng, timings)
        hit_p: float | None = None
        info: FloatArray | None = None
        choices: dict[str, int] = {}
        if self.belief == "6d":
            assert prior is not None
            start = time.perf_counter()
            info = self.information_6d(pose, points, prior)
            cov, post, gamma = self.lookahead_6d(info, self.candidate_directions(pose, cands))
            middle = time.perf_counter()
            lookahead_time = middle - start
            hits = _HitCache(self, pose, _sampling_covariance(estimate, info), cands)
            if self._score_fn is None:
                index = int(rng.integers(len(cands)))
                scores = np.zeros(len(cands))
            else:
                scores = self._score_6d(cov, post, gamma)
                timings["scoring"] = time.perf_counter() - middle
                middle = time.perf_counter()
                index, hit_p = self._pick(scores, hits)
                timings["hits"] = time.perf_counter() - middle
            choices = {name: self._pick(self._score_6d(cov, post, gamma, name), hits)[0] for name in compare}
            timings["lookahead"] = lookahead_time
        elif self._score_fn is None:
            index = int(rng.integers(len(cands)))
            scores = np.zeros(len(cands))
        else:
            start = time.perf_counter()
            post_mean, post_cov = self.lookahead(estimate, points, cands)
            middle = time.perf_counter()
            scores = self.score(estimate.quaternion, estimate.covariance, post_mean, post_cov)
            index = int(np.argmax(scores))
            timings["lookahead"] = middle - start
            timings["scoring"] = time.perf_counter() - middle
        if hit_p is None and prior is not None:
            start = time.perf_counter()
            info = self.information_6d(pose, points, prior) if info is None else info
            chosen = slice(index, index + 1)
            cov_hit = _sampling_covariance(estimate, info)
            hit_p = float(
                self.hit_probability(pose, cov_hit, cands.origins[chosen], cands.directions[chosen])[0]
            )
            timings["hits"] = time.perf_counter() - start
        return Proposal(
            origin=cands.origins[index],
            direction=cands.directions[index],
            predicted_contact=cands.contacts[index],
            score=float(scores[index]),
            index=index,
            criterion=self.criterion,
            candidates=cands,
            scores=scores,
            timings=timings,
            hit_probability=hit_p,
            choices=choices,
        )

    def _pick(self, scores: FloatArray, hits: _HitCache) -> tuple[int, float]:
        """The candidate chosen by ``scores`` and its hit probability (see ``min_hit_probability``)."""
        short = np.argsort(-scores, kind="stable")[: self.hit_shortlist]
        probability = hits(short)
        value = scores[short] * probability
        if self.min_hit_probability is not None:
            likely = probability >= self.min_hit_probability
            if np.any(likely):
                value = np.where(likely, scores[short], -np.inf)
        pick = int(np.argmax(value))
        return int(short[pick]), float(probability[pick])

    def _score_6d(
        self, cov: FloatArray, post: FloatArray, gamma: FloatArray, criterion: str | None = None
    ) -> FloatArray:
        """Criterion values on the 6-D belief (this planner's, or ``criterion``): equal means, rank-1 gain."""
        name = self.criterion if criterion is None else criterion
        if name == "dopt":
            # The closed form of dopt after a rank-1 update; equal to the registry's log-det ratio.
            scores = 0.5 * np.log1p(gamma)
        else:
            fn = self._score_fn if criterion is None else get_criterion(name, alpha=self.alpha)
            assert fn is not None
            zero = np.zeros(6)
            scores = np.broadcast_to(fn(np.zeros((len(post), 6)), post, zero, cov), (len(post),))
        if not np.all(np.isfinite(scores)):
            raise NumericalError(
                f"criterion {self.criterion!r} gave {int(np.count_nonzero(~np.isfinite(scores)))} non-finite "
                "score(s) on the 6-D belief"
            )
        return np.asarray(scores, dtype=np.float64)

    def _check(
        self, estimate: Any, contacts: Any, rng: np.random.Generator, prior: PosePrior | None
    ) -> FloatArray:
        if not isinstance(rng, np.random.Generator):
            raise InputError(
                "rng must be a numpy.random.Generator (np.random.default_rng(seed)); "
                f"received {type(rng).__name__}"
            )
        if prior is not None and not isinstance(prior, PosePrior):
            raise InputError(f"prior must be an activetouch.PosePrior; received {type(prior).__name__}")
        points = as_points(contacts, "contacts", min_points=1)
        if self.belief == "6d":
            if not isinstance(estimate, (RegistrationResult, PoseBelief)):
                raise InputError(
                    "estimate must be an activetouch.PoseBelief or RegistrationResult; "
                    f"received {type(estimate).__name__}"
                )
            if prior is None:
                raise InputError("planning on the 6-D belief needs the pose prior: pass prior=PosePrior(...)")
            return points
        if not isinstance(estimate, RegistrationResult):
            raise InputError(
                f"estimate must be an activetouch.RegistrationResult; received {type(estimate).__name__}"
            )
        if points.shape != estimate.model_points.shape:
            raise InputError(
                f"contacts must be the {len(estimate.model_points)} points the estimate registered; "
                f"received {len(points)}"
            )
        return points


class RandomTouch(NextBestTouch):
    """The baseline: a uniformly random valid candidate, with the same interface."""

    def __init__(self, model: ObjectModel, n_candidates: int = 100, **kwargs: Any) -> None:
        super().__init__(model, "random", n_candidates, **kwargs)


def make_planner(model: ObjectModel, policy: str, n_candidates: int = 100, **kwargs: Any) -> NextBestTouch:
    """A planner for a policy name: a criterion, or ``"random"``."""
    if policy == "random":
        return RandomTouch(model, n_candidates, **kwargs)
    if policy not in CRITERIA:
        raise InputError(f"unknown policy {policy!r}; known: {', '.join(sorted(CRITERIA))}, random")
    return NextBestTouch(model, policy, n_candidates, **kwargs)


class _HitCache:
    """Hit probabilities of candidates, each estimated once per decision."""

    def __init__(self, planner: NextBestTouch, pose: Pose, cov: FloatArray, candidates: Candidates) -> None:
        self.planner, self.pose, self.cov, self.cands = planner, pose, cov, candidates
        self.known: dict[int, float] = {}

    def __call__(self, index: NDArray[np.intp]) -> FloatArray:
        new = [int(i) for i in index if int(i) not in self.known]
        if new:
            found = self.planner.hit_probability(
                self.pose, self.cov, self.cands.origins[new], self.cands.directions[new]
            )
            self.known.update(zip(new, found.tolist(), strict=True))
        return np.array([self.known[int(i)] for i in index])


def _sampling_covariance(estimate: Any, info: FloatArray) -> FloatArray:
    """The covariance that hit probabilities sample from: the estimator's own 6x6, else ``info⁻¹``."""
    own = getattr(estimate, "covariance", None)
    if own is not None and np.shape(own) == (6, 6):
        return np.asarray(own, dtype=np.float64)
    return np.asarray(np.linalg.inv(info), dtype=np.float64)


def _tangent_basis(x: FloatArray) -> FloatArray:
    """Orthonormal basis (4, 3) of the space orthogonal to unit quaternion ``x``."""
    u, _, _ = np.linalg.svd(np.eye(4) - np.outer(x, x))
    return u[:, :3]


def _check_norms(norm: FloatArray) -> None:
    if np.any(~np.isfinite(norm)) or np.any(norm < quaternion_filter.MIN_STATE_NORM):
        raise NumericalError(
            "the look-ahead update collapsed for some candidates (state norm below "
            f"{quaternion_filter.MIN_STATE_NORM:g}): increase rho"
        )


def _check_cone(axis: Any, angle: float) -> tuple[FloatArray, float]:
    vector = as_float_array(axis, "forbidden direction axis")
    if vector.shape != (3,) or not np.all(np.isfinite(vector)) or np.linalg.norm(vector) == 0:
        raise InputError(f"a forbidden direction axis must be a non-zero 3-vector; received {axis!r}")
    try:
        half = float(angle)
    except (TypeError, ValueError):
        raise InputError(f"a forbidden direction's half angle must be radians; received {angle!r}") from None
    if not 0 <= half <= math.pi:
        raise InputError(f"a forbidden direction's half angle must be in [0, pi] radians; received {angle!r}")
    # A direction d is forbidden when angle(d, axis) < half, i.e. d·axis > cos(half).
    return vector / np.linalg.norm(vector), math.cos(half)


def _check_workspace(workspace: tuple[Any, Any]) -> tuple[FloatArray, FloatArray]:
    try:
        lo, hi = workspace
    except (TypeError, ValueError):
        raise InputError("workspace must be a pair (lo, hi) of 3-vectors in metres") from None
    lo_arr, hi_arr = as_float_array(lo, "workspace lo"), as_float_array(hi, "workspace hi")
    if lo_arr.shape != (3,) or hi_arr.shape != (3,):
        raise InputError(
            f"workspace corners must have shape (3,); received {lo_arr.shape} and {hi_arr.shape}"
        )
    check_finite(lo_arr, "workspace lo")
    check_finite(hi_arr, "workspace hi")
    if np.any(lo_arr >= hi_arr):
        raise InputError(f"workspace lo must be below hi on every axis; received {lo_arr} and {hi_arr}")
    return lo_arr, hi_arr
