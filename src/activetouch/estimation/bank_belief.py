"""From a refined bank of hypotheses to the estimate: the distinct best, and the belief.

:func:`distinct_best` keeps the bank's best distinct hypotheses; :func:`bank_belief`
turns them into the :class:`~activetouch.estimation.belief.PoseBelief` the
``hypotheses`` estimator reports: the Laplace covariance, the weights, the test of fit
(with the objective over the contacts not read as false,
:func:`objective_without_false`) and the confidence over the modes, up to the part's
symmetry.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import NumericalError
from ..geometry.linalg import symmetrize
from ..geometry.pose import Pose
from ..geometry.quaternion import quaternion_from_matrix
from ..objects.symmetry import SymmetryGroup
from .bank_options import HypothesesOptions
from .belief import PoseBelief
from .fit import fit_test
from .likelihood import Likelihood, NormalEquations
from .modes import Mode, confidence

__all__ = ["STEP_TOLERANCE", "bank_belief", "distinct_best", "objective_without_false", "with_confidence"]

FloatArray = NDArray[np.float64]

#: A step (radians plus 100 times metres, so 1e-7 m counts as 1e-5 rad) below which the
#: best hypothesis counts as converged.
STEP_TOLERANCE = 1e-5


def distinct_best(
    rot: FloatArray, u: FloatArray, cost: FloatArray, opts: HypothesesOptions, carried: list[int]
) -> list[int]:
    """Indices of the hypotheses to keep, best first: the ``carried`` ones (the modes'
    best), then the best others up to ``keep``, skipping near-duplicates of better ones."""
    order = np.argsort(cost, kind="stable")
    # tr(R_i R_j^T) is the dot product of the flattened matrices. Each hypothesis kept marks its
    # near-duplicates at once, so the candidates are each looked at once, however many a
    # renewed search's 600-odd hypotheses crowd into one basin.
    flat = rot.reshape(len(rot), 9)
    duplicate = np.zeros(len(rot), dtype=bool)
    kept: list[int] = []

    def keep(k: int) -> None:
        kept.append(k)
        angle = np.arccos(np.clip(0.5 * (flat @ flat[k] - 1.0), -1.0, 1.0))
        near = np.linalg.norm(u - u[k], axis=-1) < opts.duplicate_translation
        duplicate[:] |= (angle < opts.duplicate_rotation) & near

    # The modes' best hypotheses first (they are distinct by construction), then the others.
    for k in carried:
        keep(int(k))
    budget = max(opts.keep, len(carried))
    for i in order:
        if len(kept) >= budget:
            break
        # Near-duplicates of a better kept hypothesis are dropped.
        if int(i) not in kept and not duplicate[i]:
            keep(int(i))
    rank = {int(i): r for r, i in enumerate(order)}
    kept.sort(key=rank.__getitem__)
    return kept


def bank_belief(
    rot: FloatArray,
    u: FloatArray,
    lin: NormalEquations,
    keep: list[int],
    step: FloatArray,
    modes: list[Mode],
    residual: float,
    like: Likelihood,
    opts: HypothesesOptions,
    group: SymmetryGroup,
) -> PoseBelief:
    """The :class:`PoseBelief` of a refined bank: the kept hypotheses ``keep`` (best first;
    ``rot``, ``u`` theirs), their normal equations ``lin`` and last steps, the modes
    found among them, the test of fit at the best, and the confidence up to ``group``."""
    scores = lin.cost[keep]
    info = lin.a[keep[0]]
    cov: NDArray[Any]
    if group.continuous:
        # Singular about the axis of revolution: the estimate's mode has the other five
        # directions' covariance already (its best hypothesis is this one).
        cov = modes[0].covariance
    else:
        try:
            cov = np.linalg.inv(symmetrize(info))
        except np.linalg.LinAlgError:
            raise NumericalError("the information at the estimate is singular") from None
        cov = symmetrize(cov)
    weights = np.exp(-(scores - scores[0]))
    weights /= weights.sum()
    quats = quaternion_from_matrix(rot)
    centroid = like.centroid
    trans = u - rot @ centroid
    # The test of fit at the best hypothesis itself; the estimate reported is its
    # equivalent by the modes' rule (the same pose up to the part's symmetry).
    best = Pose(quats[0], trans[0])
    estimate = best if group.is_trivial else modes[0].pose
    outliers = np.zeros(len(like.data))
    if opts.outlier_rate > 0:
        found = like.system(rot[:1], u[:1], use_rays=True, want_outliers=True).outliers
        assert found is not None  # asked for
        outliers = found[0]
    fit = fit_test(
        like.model,
        like.data,
        best,
        min_cos=opts.min_cos,
        alpha=opts.fit_alpha,
        max_distance_sd=opts.fit_max_distance_sd,
        probe_radius=like.probe_radius,
        max_miss_depth_sd=opts.fit_max_miss_depth_sd,
        covariance=cov,
        centre=u[0],
        outlier_probabilities=outliers,
        outlier_rate=opts.outlier_rate,
        support_plane=like.prior.support_plane,
        objective=objective_without_false(like, rot[0], u[0], float(scores[0]), outliers)
        if opts.objective_test
        else None,
    )
    reported = tuple(m for k, m in enumerate(modes) if k == 0 or m.weight >= opts.min_mode_weight)
    ambiguity = float(1.0 - modes[0].weight)
    conf = (
        confidence(
            list(modes), estimate, centroid, opts.tolerance_rotation, opts.tolerance_translation, group=group
        )
        if fit.ok
        else 0.0
    )
    return PoseBelief(
        outlier_probabilities=outliers,
        quaternion=quats[0] if group.is_trivial else estimate.quaternion,
        translation=trans[0] if group.is_trivial else estimate.translation,
        covariance=cov,
        centroid=centroid,
        hypothesis_quaternions=quats,
        hypothesis_translations=trans,
        scores=scores,
        weights=weights,
        ambiguity=ambiguity,
        ambiguous=bool(ambiguity > 1.0 - opts.confidence_threshold),
        residual=residual,
        iterations=opts.iterations,
        converged=bool(step[keep[0]] < STEP_TOLERANCE),
        modes=reported,
        confidence=conf,
        fit=fit,
        tolerance_rotation=opts.tolerance_rotation,
        tolerance_translation=opts.tolerance_translation,
        confident=bool(conf >= opts.confidence_threshold),
        symmetry=group.to_dict(),
        free_axes=group.free_axes(estimate.rotation),
    )


def objective_without_false(
    like: Likelihood, rot: FloatArray, u: FloatArray, cost: float, outliers: FloatArray
) -> tuple[float, int]:
    """The objective at one pose over the contacts not read as false, and its degrees of freedom.

    ``cost`` is the objective there over every contact: the answer when none reads as false.

    The contacts more likely false than not leave it (the test of fit counts them apart,
    against the outlier rate); the rest keep their whole cost, a ray that misses the pose
    included, with every missed ray and the prior. At the true pose twice this is about
    χ² on one degree of freedom per contact, two more per measured normal and six for a
    Gaussian prior (:func:`~activetouch.estimation.fit.fit_test`).
    """
    data = like.data
    true = outliers <= 0.5
    if not np.all(true):
        like = Likelihood(
            like.model, like.prior, data.subset(np.flatnonzero(true)), like.opts, like.probe_radius
        )
        data = like.data
        cost = float(like.system(rot[None], u[None], use_rays=True).cost[0])
    dof = len(data) + 2 * int(np.count_nonzero(data.has_normal)) + (6 if like.prior.orientation_known else 0)
    return cost, dof


def with_confidence(
    belief: PoseBelief, modes: list[Mode], centroid: FloatArray, opts: HypothesesOptions, group: SymmetryGroup
) -> PoseBelief:
    """``belief`` with its confidence counted over ``modes`` instead (the same modes, their
    covariances widened by the slice check), if its test of fit passed; never higher."""
    if not belief.fit.ok:
        return belief
    conf = confidence(
        modes, belief.pose, centroid, opts.tolerance_rotation, opts.tolerance_translation, group=group
    )
    conf = min(conf, belief.confidence)
    return replace(belief, confidence=conf, confident=bool(conf >= opts.confidence_threshold))
