"""TIQF's 4x4 quaternion belief at the bank's estimate, for the paper's criteria."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import NumericalError
from ..objects.model import ObjectModel
from . import quaternion_filter
from .belief import PoseBelief
from .quaternion_filter import pseudo_measurement_matrix
from .tiqf import RegistrationResult, TIQFOptions, pair_indices

__all__ = ["as_registration"]

FloatArray = NDArray[np.float64]


def as_registration(
    model: ObjectModel, belief: PoseBelief, contacts: FloatArray, options: Any = None
) -> RegistrationResult:
    """The TIQF 4x4 belief at a :class:`PoseBelief`, for the paper's criteria.

    The mean stays the bank's estimate; the covariance is one TIQF information
    update from the registration prior with the contacts' correspondences at that
    estimate (closest points, tangent-plane projected), so the planner's look-ahead
    works exactly as it does after a TIQF registration.

    Parameters
    ----------
    model : ObjectModel
    belief : PoseBelief
    contacts : ndarray, shape (n, 3)
        The contacts the belief was estimated from, in acquisition order.
    options : TIQFOptions, optional
        Pairing, rho and the registration prior.
    """
    opts = options if options is not None else TIQFOptions()
    pose = belief.pose
    matched, _ = model.closest_points(pose.inverse_apply(contacts), method="plane")
    i, j = pair_indices(len(contacts), opts)
    h = pseudo_measurement_matrix(contacts[j] - contacts[i], matched[j] - matched[i])
    _, cov, norm = quaternion_filter.update_information(
        belief.quaternion, opts.prior_covariance * np.eye(4), h, opts.rho
    )
    if not np.isfinite(norm) or norm < quaternion_filter.MIN_STATE_NORM:
        raise NumericalError("the TIQF belief at the hypothesis estimate collapsed; increase rho")
    return RegistrationResult(
        quaternion=belief.quaternion,
        translation=belief.translation,
        quaternion_covariance=cov,
        iterations=belief.iterations,
        converged=belief.converged,
        residual=belief.residual,
        model_points=matched,
    )
