"""The stop rule: where a robot that acts on the first confident estimate would have stopped.

A robot touches until the estimate's confidence first reaches a threshold ``c`` and
then acts on that pose. A sweep keeps touching to its end, so the stop is read off its
rows after the fact: for every run, the first row (in touch order) whose confidence is
at least ``c``. An exact posterior is calibrated at any stopping time (optional
stopping; docs/method.md, "The stop"), so among the stopped runs at least a fraction
``c`` must be successes; fewer means the confidence is not the posterior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .metrics import success
from .results import Results
from .statistics import wilson_interval

__all__ = ["STOP_THRESHOLDS", "WRONG_DEG", "RunStop", "StopSummary", "run_stops", "stop_rows"]

#: The thresholds the report reads by default: the confidence a robot would act on.
STOP_THRESHOLDS = (0.9, 0.95, 0.99)
#: A stop (or a confident estimate) this far off in rotation (degrees) is "confident and wrong".
WRONG_DEG = 10.0


@dataclass(frozen=True)
class RunStop:
    """One run's stop at one threshold.

    ``touch`` is the contact count of the first estimate with confidence at least the
    threshold (``None`` when the run never reached it); the errors and ``success`` are
    that row's. ``ever_wrong`` says whether any of the run's estimates at or above the
    threshold was more than :data:`WRONG_DEG` off, stopped or not.
    """

    object: str
    estimator: str
    policy: str
    run: int
    threshold: float
    touch: int | None
    rotation_error_deg: float
    position_error_m: float
    success: bool
    ever_wrong: bool

    @property
    def stopped(self) -> bool:
        return self.touch is not None

    @property
    def wrong(self) -> bool:
        """Stopped on a pose more than :data:`WRONG_DEG` off."""
        return self.stopped and self.rotation_error_deg > WRONG_DEG


@dataclass(frozen=True)
class StopSummary:
    """The stops of one (object, estimator, policy) at one threshold.

    ``success_rate`` (with its 95 % Wilson interval) is over the stopped runs;
    ``touches`` are the stopped runs' median and quartiles (NaN when none stopped).
    """

    object: str
    estimator: str
    policy: str
    threshold: float
    runs: int
    stopped: int
    touches: tuple[float, float, float]
    successes: int
    success_interval: tuple[float, float, float]
    wrong: int
    ever_wrong: int

    @property
    def stopped_share(self) -> float:
        return self.stopped / self.runs if self.runs else math.nan

    @property
    def calibrated(self) -> bool:
        """The Wilson interval of success at the stop reaches the threshold (or none stopped)."""
        return self.stopped == 0 or self.success_interval[2] >= self.threshold


def run_stops(results: Results, thresholds: tuple[float, ...] = STOP_THRESHOLDS) -> list[RunStop]:
    """Every run's stop at every threshold, in the table's order of runs, then thresholds.

    Runs of an estimator without a confidence (TIQF) never stop.
    """
    cols = results.columns
    keys = results.episode_keys
    rows_of: dict[tuple[str, str, str, int], list[int]] = {}
    for i, key in enumerate(keys):
        rows_of.setdefault(key, []).append(i)
    touch = cols["touch"].astype(np.int64)
    conf = np.nan_to_num(cols["confidence"].astype(np.float64), nan=-1.0)
    rot = cols["rotation_error_deg"].astype(np.float64)
    pos = cols["position_error_m"].astype(np.float64)
    good = success(rot, pos)
    out: list[RunStop] = []
    for key, rows in rows_of.items():
        index: NDArray[np.int64] = np.array(rows, dtype=np.int64)
        index = index[np.argsort(touch[index], kind="stable")]
        for c in thresholds:
            reached = index[conf[index] >= c]
            ever_wrong = bool(np.any(rot[reached] > WRONG_DEG))
            if len(reached) == 0:
                out.append(RunStop(*key, c, None, math.nan, math.nan, False, ever_wrong))
                continue
            first = int(reached[0])
            at_stop = (int(touch[first]), float(rot[first]), float(pos[first]), bool(good[first]))
            out.append(RunStop(*key, c, *at_stop, ever_wrong))
    return out


def stop_rows(
    results: Results, thresholds: tuple[float, ...] = STOP_THRESHOLDS, *, pooled: bool = True
) -> list[StopSummary]:
    """The stop rule's summary per object, estimator, policy and threshold.

    With ``pooled``, every (estimator, policy, threshold) also gets a row over all
    objects, ``object="all"``. Estimators without a confidence are left out.
    """
    stops = [s for s in run_stops(results, thresholds) if s.estimator != "tiqf"]
    groups: dict[tuple[str, str, str, float], list[RunStop]] = {}
    for s in stops:
        groups.setdefault((s.object, s.estimator, s.policy, s.threshold), []).append(s)
        if pooled and len(results.objects) > 1:
            groups.setdefault(("all", s.estimator, s.policy, s.threshold), []).append(s)
    out = []
    for (obj, estimator, policy, c), members in groups.items():
        stopped = [s for s in members if s.stopped]
        touches = np.array([s.touch for s in stopped], dtype=np.float64)
        quartiles = (
            tuple(float(q) for q in np.percentile(touches, [50, 25, 75]))
            if len(touches)
            else (math.nan, math.nan, math.nan)
        )
        wins = sum(s.success for s in stopped)
        out.append(
            StopSummary(
                obj,
                estimator,
                policy,
                c,
                len(members),
                len(stopped),
                (quartiles[0], quartiles[1], quartiles[2]),
                wins,
                wilson_interval(wins, len(stopped)),
                sum(s.wrong for s in stopped),
                sum(s.ever_wrong for s in members),
            )
        )
    order = {o: i for i, o in enumerate((*results.objects, "all"))}
    out.sort(key=lambda s: (order.get(s.object, len(order)), s.estimator, s.policy, s.threshold))
    return out
