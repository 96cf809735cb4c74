"""The test of fit: do the touches fit the mesh at the estimate at all?

The mixture of modes says nothing about poses the search never found. A test of fit
does: at the estimate the noise-normalised squared residuals of ``n`` contacts sum
to about ``χ²_n`` under the sensor model (along each executed ray, or point-to-plane
where the ray grazes or misses the surface there). A sum far above its ``χ²_n``
quantile, or contacts whose median distance to the posed surface is many noise
standard deviations, means that no pose found explains the touches: the object, the
mesh, its units or the frame is wrong (or the noise is far larger than stated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry.pose import Pose
from ..objects.model import ObjectModel
from .evidence import Touches

__all__ = ["Fit", "fit_test", "residuals"]

FloatArray = NDArray[np.float64]

#: The reason given when the test fails.
NO_FIT = "the touches do not fit the mesh at any pose found: wrong mesh, units or frame?"


@dataclass(frozen=True)
class Fit:
    """Outcome of the test of fit.

    Attributes
    ----------
    statistic : float
        ``Σ (r_i / σ_i)²`` over the contacts at the estimate.
    dof : int
        Degrees of freedom, the number of contacts.
    p_value : float
        ``P(χ²_dof ≥ statistic)``.
    median_distance_sd : float
        Median distance of the contacts to the posed surface, in noise s.d.
    ok : bool
        Whether the touches fit: ``p_value >= alpha`` and the median distance is
        within ``max_distance_sd``.
    reason : str or None
        Why not, in words (``None`` when ``ok``).
    """

    statistic: float
    dof: int
    p_value: float
    median_distance_sd: float
    ok: bool
    reason: str | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; an infinite median distance (no contact hit) is ``null``."""
        return {
            "ok": self.ok,
            "reason": self.reason,
            "chi2": self.statistic if math.isfinite(self.statistic) else None,
            "dof": self.dof,
            "p_value": self.p_value,
            "median_distance_sd": self.median_distance_sd if math.isfinite(self.median_distance_sd) else None,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Fit:
        """Inverse of :meth:`to_dict`."""
        chi2, distance = data["chi2"], data["median_distance_sd"]
        return cls(
            math.inf if chi2 is None else float(chi2),
            int(data["dof"]),
            float(data["p_value"]),
            math.inf if distance is None else float(distance),
            bool(data["ok"]),
            data["reason"],
        )


def residuals(
    model: ObjectModel, touches: Touches, pose: Pose, min_cos: float, probe_radius: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Residuals of the contacts at ``pose``, metres, and their distances to the surface, shape (n,) each.

    Along the executed ray, ``d . (s - o) - λ`` with ``λ`` the first hit at ``pose``,
    where that hit exists and meets the surface at ``|cos| >= min_cos``; otherwise
    (no ray, a grazing hit, a miss) the point-to-plane offset, as in the likelihood.
    With a ball probe (``probe_radius`` > 0, metres) the contact is the ball's
    centre: ``λ`` is the swept ball's and the offsets are the centre's less the radius.
    """
    local = pose.inverse_apply(touches.contacts)
    plane = model.plane_offsets(local)
    if probe_radius > 0:
        plane = plane - np.where(plane >= 0, probe_radius, -probe_radius)
    out = plane.copy()
    rays = touches.has_ray
    if np.any(rays):
        origins, directions = touches.origins[rays], touches.directions[rays]
        hits = model.cast(origins, directions, pose, radius=probe_radius)
        normals = model.hit_normals(hits, pose)
        cos = np.abs(np.einsum("ij,ij->i", normals, directions))
        usable = hits.hit & (cos >= min_cos)
        observed = np.einsum("ij,ij->i", touches.contacts[rays] - origins, directions)
        along = np.where(usable, observed - np.where(usable, hits.distances, 0.0), plane[rays])
        out[rays] = along
    return out, np.abs(plane)


def fit_test(
    model: ObjectModel,
    touches: Touches,
    pose: Pose,
    *,
    min_cos: float = 0.3,
    alpha: float = 1e-3,
    max_distance_sd: float = 5.0,
    probe_radius: float = 0.0,
) -> Fit:
    """Test whether the touches fit the mesh at ``pose`` (a χ² test and a distance test).

    Parameters
    ----------
    model : ObjectModel
    touches : Touches
    pose : Pose
        The estimate (or, in a test, the truth).
    min_cos : float
        Grazing threshold of the ray residual (the likelihood's).
    alpha : float
        Significance of the χ² test: at the true pose and with the stated noise it
        fails this often.
    max_distance_sd : float
        Largest median distance of the contacts to the surface, in noise s.d.
    probe_radius : float
        The fingertip's radius, metres (0: a point probe), as in the likelihood.
    """
    # chi2.sf is this function behind scipy.stats' dispatch, which costs more than the test.
    from scipy.special import chdtrc

    r, distance = residuals(model, touches, pose, min_cos, probe_radius)
    z = r / touches.noise
    statistic = float(z @ z)
    dof = len(z)
    p_value = float(chdtrc(dof, statistic))
    median_sd = float(np.median(distance / touches.noise))
    problems = []
    if median_sd > max_distance_sd:
        problems.append(f"the contacts lie {median_sd:.3g} noise s.d. from the surface on median")
    if p_value < alpha:
        problems.append(
            f"their residuals fail the χ² test (χ² = {statistic:.4g} on {dof} contacts, p = {p_value:.2g})"
        )
    reason = None if not problems else f"{NO_FIT} ({'; '.join(problems)})"
    return Fit(
        statistic, dof, p_value, median_sd if math.isfinite(median_sd) else math.inf, not problems, reason
    )
