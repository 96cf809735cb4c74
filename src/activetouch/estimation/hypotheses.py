"""The ``hypotheses`` estimator: a bank of poses scored by the sensor's own likelihood.

A single local registration from the initial pose (TIQF, ICP) falls into a wrong
basin from a 30 degree error more often than not. This estimator instead keeps a
bank of pose hypotheses (the initial pose and draws from an explicit prior), refines
each against the touches with a batched Levenberg-Marquardt on the *ray*
likelihood (:mod:`activetouch.estimation.likelihood`), and keeps the best-scoring
ones from touch to touch. The method, its coordinates and the measurements behind
every default are in ``docs/estimators.md``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from .. import _notices as notices
from .._validation import check_probe_radius, check_seed
from ..errors import InputError, NumericalError, RayFallbackWarning
from ..geometry import so3
from ..objects.model import ObjectModel
from ..objects.near_symmetry import NearSymmetries, near_symmetries, principal_turns
from ..objects.symmetry import SymmetryGroup
from . import bank_kernels
from .bank_belief import bank_belief, distinct_best, with_confidence
from .bank_options import HypothesesOptions
from .belief import PoseBelief, pose_with_covariance
from .evidence import Touches
from .library import modes_log_evidence
from .likelihood import Likelihood, NormalEquations, lm_proposal
from .modes import Mode, find_modes
from .prior import Prior
from .slices import probe_slices

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "HypothesisFilter",
    "PoseBelief",
    "estimate_pose",
    "library_evidence",
    "pose_with_covariance",
]


# Levenberg-Marquardt damping (Marquardt's scaled form, ``A + lambda diag(A)``): start
# near Gauss-Newton, relax by 3 after an accepted step and stiffen by 4 after a rejected
# one (the usual asymmetric schedule, so that a rejection is not undone at once),
# bounded so that a long run of rejections or acceptances cannot overflow.
INITIAL_DAMPING = 1e-3
DAMPING_DOWN, DAMPING_UP = 3.0, 4.0
MIN_DAMPING, MAX_DAMPING = 1e-9, 1e9
#: The error probability (1 - confidence) below which the renewed search no longer runs
#: for the estimate being surer (``recheck_surer``).
SUREST_ERROR = 1e-3
#: The modes' weight from which the slice check probes one besides the estimate's.
SLICE_MIN_WEIGHT = 0.01


def _refine(
    like: Likelihood,
    rot: FloatArray,
    u: FloatArray,
    iterations: int,
    use_rays: bool,
    patience: int = 0,
    settle_nats: float = np.inf,
) -> tuple[FloatArray, FloatArray, NormalEquations, FloatArray]:
    """Batched Levenberg-Marquardt that accepts a step only where it lowers the objective.

    A hypothesis is settled, and not evaluated again, once its last ``patience``
    proposals were all rejected while its objective is more than ``settle_nats``
    above the best one's: its weight is then below ``exp(-settle_nats)``, so its
    further slivers of steps (the damping has grown ``DAMPING_UP ** patience``-fold)
    cannot change the belief. ``patience=0``: every hypothesis runs every iteration.

    Returns the refined hypotheses, their linearisation and the length of each
    one's last proposed step (radians plus 100 times metres), accepted or not: small
    when the refinement has settled, whatever the damping did.
    """
    lin = like.system(rot, u, use_rays)
    state = bank_kernels.LMState(
        rot.copy(),
        u.copy(),
        lin.cost,
        lin.a,
        lin.b,
        lin.matches,
        np.full(len(u), INITIAL_DAMPING),
        np.zeros(len(u), dtype=np.int64),
        np.full(len(u), np.inf),
    )
    schedule = bank_kernels.DampingSchedule(
        DAMPING_DOWN, DAMPING_UP, MIN_DAMPING, MAX_DAMPING, int(patience), float(settle_nats)
    )
    # The best hypothesis is always active, so a settled bank still has one to refine.
    active = np.arange(len(u))
    for _ in range(iterations):
        trial_rot, trial_u, size = lm_proposal(
            state.rot[active],
            state.u[active],
            lin.a[active],
            lin.b[active],
            state.damping[active],
            like.opts.max_rotation_step,
            like.opts.max_translation_step,
        )
        trial = like.system(trial_rot, trial_u, use_rays, lin.matches[active])
        active, finite = bank_kernels.lm_accept(
            active, trial_rot, trial_u, trial.cost, trial.a, trial.b, trial.matches, size, state, schedule
        )
        if not finite:
            raise NumericalError("the hypothesis objective became non-finite")
    return state.rot, state.u, lin, state.last_step


# --- the estimator ---------------------------------------------------------------------------


class HypothesisFilter:
    """The ``hypotheses`` estimator, incremental from touch to touch.

    Parameters
    ----------
    model : ObjectModel
        The object.
    prior : Prior
        Belief about the pose before any touch; its pose is the initial estimate.
    options : HypothesesOptions, optional
    seed : int
        Seed of the prior draws. The draws of the update after ``n`` contacts and
        ``k`` misses use the stream ``(seed, n, k)``, so replaying the same
        evidence in the same order gives the same bank bit for bit.
    probe_radius : float
        The fingertip's radius, metres. 0 (the default) is the ideal point probe: a
        contact is the first hit of its ray. Above 0 a contact is the centre of a
        ball of this radius at first contact along its ray, and a hypothesis predicts
        it by sweeping the ball along the ray (exact:
        :mod:`activetouch.objects.sphere_cast`); a missed ray means the swept ball
        touched nothing. The sensor's geometry, not an option.

    Notes
    -----
    With an unknown orientation the search is coarse to fine: ``global_hypotheses``
    poses from the whole space once ``global_start`` contacts are in (before that
    and while the confidence stays low, ``global_fresh`` per update), pre-fitted
    point-to-plane and cut to the ``global_survivors`` best, plus ``local_draws``
    around the previous modes; the modes are always carried.

    An update keeps the best ``keep`` distinct hypotheses of the previous bank and
    adds ``fresh`` draws, so its answer depends on the order of the evidence, not
    only on the evidence: rebuilding from scratch (:func:`estimate_pose`) draws a
    new bank of ``initial_hypotheses`` and may settle elsewhere where the
    likelihood has several basins. Both agree where one basin dominates.
    """

    def __init__(
        self,
        model: ObjectModel,
        prior: Prior,
        options: HypothesesOptions | None = None,
        *,
        seed: int = 0,
        probe_radius: float = 0.0,
    ) -> None:
        if not isinstance(model, ObjectModel):
            raise InputError(f"model must be an activetouch.ObjectModel; received {type(model).__name__}")
        if not isinstance(prior, Prior):
            raise InputError(f"prior must be an activetouch.PosePrior; received {type(prior).__name__}")
        self.model = model
        self.prior = prior.bound(model)
        self.options = options if options is not None else HypothesesOptions()
        self.seed = check_seed(seed)
        self.probe_radius = check_probe_radius(probe_radius)
        self._rot: FloatArray = np.zeros((0, 3, 3))
        self._u: FloatArray = np.zeros((0, 3))
        self._modes: tuple[FloatArray, FloatArray] = (np.zeros((0, 3, 3)), np.zeros((0, 3)))
        self._last_modes: list[Mode] = []
        self._coarse_done = False
        self._twins: NearSymmetries | None = None
        self._result: PoseBelief | None = None
        self._warned = False
        # The renewed search: the best mode it last confirmed, and the contacts then; and
        # the error probability (1 - confidence) the update reported then.
        self._checked: tuple[FloatArray, FloatArray, int] | None = None
        self._checked_error = 1.0
        # Poses equal up to the part's symmetry are one (found once per model).
        self.group = model.symmetry if self.options.symmetry else SymmetryGroup.trivial(source="off")

    @property
    def result(self) -> PoseBelief | None:
        """The latest estimate, or ``None`` before the first update."""
        return self._result

    def update(self, touches: Touches, *, ruled_out: bool = False) -> PoseBelief:
        """Re-estimate from all the evidence so far (contacts with rays, missed rays).

        ``ruled_out``: the bank's object is all but ruled out by others that explain the
        touches far better (a library's, :class:`~activetouch.tracking.LibraryTracker`).
        Its renewed search then waits for the contacts to grow ``recheck_growth``-fold
        since the last one, however far its best pose moves or however sure it grows: the
        search of a part that does not fit would otherwise run at nearly every update, and
        the 512 draws cost some 15 ordinary updates. It skips the slice check (its
        confidence weighs nothing in the library's). Its evidence still counts every
        bank's modes.
        """
        if len(touches) == 0:
            raise InputError("the hypothesis estimator needs at least one contact")
        if not self._warned and not np.all(touches.has_ray):
            self._warned = True
            notices.warn(
                f"{int(np.count_nonzero(~touches.has_ray))} of the first {len(touches)} contacts came "
                "without their ray: those, and any later contact without one, are scored point-to-plane "
                "(give the executed ray, origin and unit direction, for the exact likelihood)",
                RayFallbackWarning,
                stacklevel=2,
            )
        opts = self.options
        like = Likelihood(self.model, self.prior, touches, opts, self.probe_radius)
        rng = np.random.default_rng([self.seed, len(touches), len(touches.miss_origins)])
        coarse = like
        if np.any(touches.noise < opts.coarse_noise):
            # Scaling Series' annealing: a precise sensor's narrow likelihood gives the
            # coarse stage no slope (every contact capped), so it scores with a wider one.
            floored = replace(touches, noise=np.maximum(touches.noise, opts.coarse_noise))
            coarse = Likelihood(self.model, self.prior, floored, opts, self.probe_radius)
        if self.prior.orientation_known:
            rot, u = self._local_draws(like, rng)
            if coarse is not like and opts.anneal_iterations and len(u):
                # The same for a known orientation: new draws first descend the wider
                # likelihood, whose basins a sharp sensor's would leave flat (capped).
                rot, u, _, _ = _refine(
                    _prefit(coarse, opts),
                    rot,
                    u,
                    opts.anneal_iterations,
                    use_rays=True,
                    patience=opts.patience,
                    settle_nats=opts.settle_nats,
                )
        else:
            rot, u = self._global_draws(coarse, rng, len(touches))
        twins = self._twins_at(touches)
        if len(twins):
            rot, u = _with_twins(rot, u, *self._modes, twins)
        rot = np.concatenate([self._rot, rot])
        u = np.concatenate([self._u, u])
        iterations = opts.iterations
        subset = _prefit(like, opts)
        if subset is not like:
            # A dense batch: the bank converges on the spread subset, then finishes on every contact.
            rot, u, first, _ = _refine(
                subset,
                rot,
                u,
                iterations,
                use_rays=True,
                patience=opts.patience,
                settle_nats=opts.settle_nats,
            )
            # Only the hypotheses that still weigh go on to every contact: more contacts only
            # sharpen the weights. The best ``keep`` always do, for the next update's bank.
            order = np.argsort(first.cost, kind="stable")
            weighs = first.cost[order] - first.cost[order[0]] <= opts.settle_nats
            go_on = np.sort(order[: max(opts.keep, int(np.count_nonzero(weighs)))])
            rot, u = rot[go_on], u[go_on]
            iterations = max(2, iterations // 3)
        rot, u, lin, step = _refine(
            like, rot, u, iterations, use_rays=True, patience=opts.patience, settle_nats=opts.settle_nats
        )
        max_modes = opts.max_modes * (1 + len(twins))
        belief, keep, reps = self._settle(like, rot, u, lin, step, max_modes)
        checked = self._recheck_due(belief, rot[keep[0]], u[keep[0]], len(touches), ruled_out)
        if checked:
            # The renewed search (docs/stop.md): before the estimate says it is sure,
            # independent draws and the best mode's turns look for a basin the bank
            # missed. One that scores better takes over; one close behind shares the mass.
            new_rot, new_u = self._renewed_draws(like, coarse, touches, rot[reps], u[reps])
            new_rot, new_u, _, new_step = _refine(
                like,
                new_rot,
                new_u,
                opts.iterations,
                use_rays=True,
                patience=opts.patience,
                settle_nats=opts.settle_nats,
            )
            rot, u = np.concatenate([rot[keep], new_rot]), np.concatenate([u[keep], new_u])
            step = np.concatenate([step[keep], new_step])
            lin = like.system(rot, u, use_rays=True)
            belief, keep, reps = self._settle(like, rot, u, lin, step, max_modes)
            self._checked = (rot[keep[0]], u[keep[0]], len(touches))
        # An object all but ruled out weighs nothing in its library's confidence: no check.
        sliced = opts.slice_search or opts.slice_confidence
        if sliced and not ruled_out and belief.confidence >= opts.recheck_threshold:
            belief = self._sliced(like, belief, rot[keep], u[keep], step[keep], max_modes)
        if checked:
            self._checked_error = 1.0 - belief.confidence
        self._result = belief
        return belief

    def _sliced(
        self,
        like: Likelihood,
        belief: PoseBelief,
        rot: FloatArray,
        u: FloatArray,
        step: FloatArray,
        max_modes: int,
    ) -> PoseBelief:
        """The slice check (docs/stop.md) of a belief about to say it is sure: the objective
        along each principal direction of the modes' covariances, out to twice the tolerance.
        Where it is flatter than the Gaussian promised, the search starts there too
        (``slice_search``); the confidence counts each direction's mass beyond the tolerance
        as the slice puts it (``slice_confidence``)."""
        opts = self.options
        tol = (opts.tolerance_rotation, opts.tolerance_translation)
        modes = self._last_modes
        slices = probe_slices(like, [modes[k] for k in _weighty(modes)], *tol)
        if opts.slice_search:
            seed_rot, seed_u = slices.seeds()
            if len(seed_u):
                seed_rot, seed_u, _, seed_step = _refine(
                    like,
                    seed_rot,
                    seed_u,
                    opts.iterations,
                    use_rays=True,
                    patience=opts.patience,
                    settle_nats=opts.settle_nats,
                )
                rot, u = np.concatenate([rot, seed_rot]), np.concatenate([u, seed_u])
                step = np.concatenate([step, seed_step])
                lin = like.system(rot, u, use_rays=True)
                belief, _, _ = self._settle(like, rot, u, lin, step, max_modes)
                modes = self._last_modes
                if not opts.slice_confidence or belief.confidence < opts.recheck_threshold:
                    return belief
                slices = probe_slices(like, [modes[k] for k in _weighty(modes)], *tol)
        if not opts.slice_confidence:
            return belief
        wide = list(modes)
        for k, cov in zip(_weighty(modes), slices.widened(), strict=True):
            wide[k] = replace(modes[k], covariance=cov)
        return with_confidence(belief, wide, like.centroid, opts, self.group)

    def _settle(
        self,
        like: Likelihood,
        rot: FloatArray,
        u: FloatArray,
        lin: NormalEquations,
        step: FloatArray,
        max_modes: int,
    ) -> tuple[PoseBelief, list[int], list[int]]:
        """Group the refined bank into modes, cut it to the hypotheses carried on, and
        their belief; the kept and the modes' indices."""
        modes, reps = find_modes(
            rot,
            u,
            lin.cost,
            lin.a,
            like.centroid,
            threshold=self.options.mode_threshold,
            max_modes=max_modes,
            group=self.group,
            reference=self.prior.pose.rotation,
            count_equivalents=not self.prior.orientation_known,
        )
        keep = distinct_best(rot, u, lin.cost, self.options, carried=reps)
        self._rot, self._u = rot[keep], u[keep]
        self._modes = (rot[reps], u[reps])
        residual = float(like.surface_distance(rot[keep[:1]], u[keep[:1]])[0])
        belief = bank_belief(
            rot[keep], u[keep], lin, keep, step, modes, residual, like, self.options, self.group
        )
        self._last_modes = modes
        return belief, keep, reps

    def _recheck_due(
        self, belief: PoseBelief, rot: FloatArray, u: FloatArray, contacts: int, ruled_out: bool
    ) -> bool:
        """Whether this update renews the search: the estimate would say it is sure (or its
        objective says a better pose exists), and the search has not tried from this pose
        yet (unless the object is ruled out), or not since the contacts grew
        ``recheck_growth``-fold, or since the error probability it states fell
        ``recheck_surer``-fold."""
        opts = self.options
        # The objective's test failing says the same louder: a better basin exists.
        unfound = belief.fit.objective_p_value < opts.fit_alpha
        if opts.recheck_draws == 0 or (belief.confidence < opts.recheck_threshold and not unfound):
            return False
        if self._checked is None:
            return True
        checked_rot, checked_u, checked_contacts = self._checked
        # Up to the part's symmetry: a best pose that turned into an equivalent has not moved.
        turned = (
            so3.angle(rot @ checked_rot.T)
            if self.group.is_trivial
            else self.group.angle(rot[None], checked_rot)[0]
        )
        moved = not ruled_out and (
            turned > opts.tolerance_rotation
            or float(np.linalg.norm(u - checked_u)) > opts.tolerance_translation
        )
        # Each first crossing of a surer level is searched for what it would leave out:
        # 0.5, then 0.9, 0.98, 0.996 with the default fivefold, and no more once a check
        # has stated an error below SUREST_ERROR (no robot's threshold is that high).
        error = 1.0 - belief.confidence
        surer = (
            not ruled_out
            and opts.recheck_surer > 0
            and self._checked_error >= SUREST_ERROR
            and error * opts.recheck_surer <= self._checked_error
        )
        return bool(moved or surer or contacts >= opts.recheck_growth * checked_contacts)

    def _renewed_draws(
        self, like: Likelihood, coarse: Likelihood, touches: Touches, mode_rot: FloatArray, mode_u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The renewed search's new hypotheses: independent draws from the prior (their own
        stream; pre-fitted), every mode turned by half and quarter turns about the principal
        axes, and ``recheck_draws // 4`` draws about the modes (``local_rotation_sd``,
        ``local_translation_sd``)."""
        opts = self.options
        rng = np.random.default_rng([self.seed, len(touches), len(touches.miss_origins), 1])
        # From no orientation the draws are pre-fitted and ranked as the coarse bank's are.
        known = self.prior.orientation_known
        rot, u = self.prior.sample(rng, opts.recheck_draws, like.centroid)
        if opts.prefit_iterations:
            fit = _prefit(like if known else coarse, opts)
            rot, u, _, _ = _refine(fit, rot, u, opts.prefit_iterations, use_rays=False)
        if not known:
            cost = coarse.system(rot, u, use_rays=True).cost
            best = np.argsort(cost, kind="stable")[: opts.global_survivors]
            rot, u = rot[best], u[best]
        turns = principal_turns(self.model)
        turned_rot = np.einsum("mij,sjk->msik", mode_rot, turns).reshape(-1, 3, 3)
        turned_u = np.repeat(mode_u, len(turns), axis=0)
        # Near the modes too: a basin a few degrees from the best one, which the prior's
        # draws are too sparse to reach and the refinement of the mode never leaves.
        near_rot, near_u = _near_modes(rng, opts.recheck_draws // 4, mode_rot, mode_u, opts)
        rot = np.concatenate([rot, turned_rot, near_rot])
        u = np.concatenate([u, turned_u, near_u])
        if coarse is not like and opts.anneal_iterations:
            rot, u, _, _ = _refine(
                _prefit(coarse, opts),
                rot,
                u,
                opts.anneal_iterations,
                use_rays=True,
                patience=opts.patience,
                settle_nats=opts.settle_nats,
            )
        return rot, u

    @property
    def twins(self) -> NearSymmetries | None:
        """The near-symmetries whose twins the bank carries (``None`` before the first update)."""
        return self._twins

    def _twins_at(self, touches: Touches) -> NearSymmetries:
        """The near-symmetries within ``twin_tolerance`` of the contacts' noise (orientation unknown only)."""
        if self._twins is None:
            opts = self.options
            if self.prior.orientation_known or opts.max_twins == 0:
                self._twins = NearSymmetries.none()
            else:
                tolerance = opts.twin_tolerance * float(np.median(touches.noise))
                self._twins = near_symmetries(self.model).within(tolerance, opts.max_twins)
        return self._twins

    def _local_draws(self, like: Likelihood, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        """New hypotheses from a Gaussian prior, pre-fitted: the first bank includes the prior's pose."""
        opts, centroid = self.options, like.centroid
        if len(self._u) == 0:
            rot, u = self.prior.sample(rng, opts.initial_hypotheses - 1, centroid)
            pose = self.prior.pose
            rot = np.concatenate([pose.rotation[None], rot])
            u = np.concatenate([(pose.translation + pose.rotation @ centroid)[None], u])
        else:
            rot, u = self.prior.sample(rng, opts.fresh, centroid)
        if len(u) and opts.prefit_iterations:
            rot, u, _, _ = _refine(_prefit(like, opts), rot, u, opts.prefit_iterations, use_rays=False)
        return rot, u

    def _global_draws(
        self, like: Likelihood, rng: np.random.Generator, contacts: int
    ) -> tuple[FloatArray, FloatArray]:
        """New hypotheses for an unknown orientation: the whole space, cut to the best, and near the modes."""
        opts, centroid = self.options, like.centroid
        if not self._coarse_done and contacts >= opts.global_start:
            count = opts.global_hypotheses
            self._coarse_done = True
        elif self._result is None or self._result.confidence < opts.confidence_threshold:
            count = opts.global_fresh
        else:
            count = 0
        rot, u = self.prior.sample(rng, count, centroid)
        prefit = _prefit(like, opts)
        if count and opts.prefit_iterations:
            rot, u, _, _ = _refine(prefit, rot, u, opts.prefit_iterations, use_rays=False)
        if count > opts.global_survivors:
            # One evaluation of the full objective ranks the pre-fitted draws; only the
            # best pay for the ray likelihood's iterations.
            cost = like.system(rot, u, use_rays=True).cost
            best = np.argsort(cost, kind="stable")[: opts.global_survivors]
            rot, u = rot[best], u[best]
        mode_rot, mode_u = self._modes
        if len(mode_u) and opts.local_draws:
            near_rot, near_u = _near_modes(rng, opts.local_draws, mode_rot, mode_u, opts)
            if opts.prefit_iterations:
                near_rot, near_u, _, _ = _refine(
                    prefit,
                    near_rot,
                    near_u,
                    opts.prefit_iterations,
                    use_rays=False,
                    patience=opts.patience,
                    settle_nats=opts.settle_nats,
                )
            rot, u = np.concatenate([rot, near_rot]), np.concatenate([u, near_u])
        return rot, u


def _weighty(modes: list[Mode]) -> list[int]:
    """The modes whose slices the check probes: the estimate's, and any of weight 1 % or more."""
    return [k for k, m in enumerate(modes) if k == 0 or m.weight >= SLICE_MIN_WEIGHT]


def _near_modes(
    rng: np.random.Generator, count: int, mode_rot: FloatArray, mode_u: FloatArray, opts: HypothesesOptions
) -> tuple[FloatArray, FloatArray]:
    """``count`` draws about the modes in turn, s.d. ``local_rotation_sd`` and ``local_translation_sd``."""
    which = np.arange(count) % len(mode_u)
    phi = rng.standard_normal((count, 3)) * opts.local_rotation_sd
    du = rng.standard_normal((count, 3)) * opts.local_translation_sd
    return so3.exp(phi) @ mode_rot[which], mode_u[which] + du


def _with_twins(
    rot: FloatArray, u: FloatArray, mode_rot: FloatArray, mode_u: FloatArray, twins: NearSymmetries
) -> tuple[FloatArray, FloatArray]:
    """The draws and every mode's twins: mode ``(R, u)`` turned by ``(S, o)`` is ``(R S, u + R o)``.

    The twin puts each surface point ``p`` where the mode puts ``S (p - c) + c + o``,
    a point of the surface up to the near-symmetry's deviation.
    """
    if len(mode_u) == 0:
        return rot, u
    twin_rot = np.einsum("mij,sjk->msik", mode_rot, twins.rotations).reshape(-1, 3, 3)
    twin_u = (mode_u[:, None, :] + np.einsum("mij,sj->msi", mode_rot, twins.offsets)).reshape(-1, 3)
    return np.concatenate([rot, twin_rot]), np.concatenate([u, twin_u])


def _prefit(like: Likelihood, opts: HypothesesOptions) -> Likelihood:
    """The likelihood of the pre-fit: at most ``prefit_contacts`` contacts, evenly spread."""
    data = like.data
    n = len(data)
    if n <= opts.prefit_contacts:
        return like
    index = np.unique(np.linspace(0, n - 1, opts.prefit_contacts).round().astype(np.int64))
    return Likelihood(like.model, like.prior, data.subset(index), like.opts, like.probe_radius)


def library_evidence(
    models: list[ObjectModel],
    beliefs: list[PoseBelief],
    prior: Prior,
    touches: Touches,
    options: HypothesesOptions | None = None,
    probe_radius: float = 0.0,
) -> FloatArray:
    """Each model's log evidence (nats) over its own modes *and* every other model's.

    One bank per model searches on its own, and a bank that has not found the basin
    another found would make its object look less likely than it is: the evidence
    would carry the search's luck, not the touches'. So every model's likelihood
    refines the poses of every bank's modes (``iterations`` Levenberg-Marquardt steps),
    groups them into modes (:func:`~activetouch.estimation.modes.find_modes`: a basin
    two banks found counts once) and sums their Laplace evidence. For near-twins that
    share a frame (an object and its copy with one feature changed) both are then
    scored on the same basins, and only the touches tell them apart. ``probe_radius``
    (m) is the fingertip's, as in :class:`HypothesisFilter`.

    Returns
    -------
    ndarray, shape (K,)
    """
    opts = options if options is not None else HypothesesOptions()
    poses = [m.pose for b in beliefs for m in b.modes]
    rot0 = np.array([p.rotation for p in poses])
    trans0 = np.array([p.translation for p in poses])
    out = np.empty(len(models))
    for k, model in enumerate(models):
        bound = prior.bound(model)
        like = Likelihood(model, bound, touches, opts, probe_radius)
        u0 = trans0 + rot0 @ like.centroid
        rot, u, lin, _ = _refine(like, rot0, u0, opts.iterations, use_rays=True)
        modes, _ = find_modes(
            rot,
            u,
            lin.cost,
            lin.a,
            like.centroid,
            threshold=opts.mode_threshold,
            max_modes=len(poses),
            group=model.symmetry if opts.symmetry else None,
            reference=bound.pose.rotation,
            count_equivalents=not bound.orientation_known,
        )
        out[k] = modes_log_evidence(modes)
    return out


def estimate_pose(
    model: ObjectModel,
    touches: Touches,
    prior: Prior,
    options: HypothesesOptions | None = None,
    *,
    seed: int = 0,
    probe_radius: float = 0.0,
) -> PoseBelief:
    """Estimate the pose from all touches at once, with a fresh bank of hypotheses.

    Parameters
    ----------
    model : ObjectModel
    touches : Touches
        Contacts with their executed rays, and missed rays (see :func:`make_touches`).
    prior : Prior
    options : HypothesesOptions, optional
    seed : int
    probe_radius : float
        The fingertip's radius, metres (:class:`HypothesisFilter`).

    Returns
    -------
    PoseBelief
    """
    return HypothesisFilter(model, prior, options, seed=seed, probe_radius=probe_radius).update(touches)
