"""The report's statistics as pure functions of a :class:`~.results.Results` table.

Medians with bootstrap intervals, Wilson intervals of success rates, paired Wilcoxon
tests with Holm's correction, the agreement of the criteria, the calibration of the
confidence and the error against the floor. Nothing here draws or writes: the summary
(:mod:`.summary`) and the figures (:mod:`.figures`) render these numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .metrics import success
from .results import METRICS, SUMMARY_TOUCHES, Results

CHI2_6_MEDIAN = 5.348

__all__ = [
    "CALIBRATION_TOUCHES",
    "CHI2_6_MEDIAN",
    "CONFIDENT",
    "EFFICIENT_MEDIAN_RATIO",
    "EFFICIENT_MEDIAN_RATIO_1D",
    "FAILURE_DEG",
    "Calibration",
    "PairedTest",
    "agreement",
    "calibration",
    "calibration_groups",
    "estimator_tests",
    "holm",
    "interval_rows",
    "median_interval",
    "median_or_nan",
    "paired_tests",
    "quartile_series",
    "rms_ratio",
    "runs_for_significance",
    "success_counts",
    "summary_rows",
    "wilson_interval",
]


def success_counts(
    results: Results, policy: str, touch: int, estimator: str | None = None
) -> tuple[int, int]:
    _, rot = results.select(policy, touch, "rotation_error_deg", estimator)
    _, pos = results.select(policy, touch, "position_error_m", estimator)
    return int(np.sum(success(rot, pos))), len(rot)


def summary_rows(results: Results, touches: tuple[int, ...] = SUMMARY_TOUCHES) -> list[dict[str, Any]]:
    """Per estimator, policy and touch count: median and IQR of each metric (report
    units), success rate."""
    rows = []
    available = set(results.touches.tolist())
    for touch in touches:
        if touch not in available:
            continue
        for estimator in results.estimators:
            for policy in results.policies:
                row: dict[str, Any] = {"estimator": estimator, "policy": policy, "touch": touch}
                for column, _, _units, scale in METRICS:
                    _, values = results.select(policy, touch, column, estimator)
                    if len(values) == 0:
                        break
                    q1, med, q3 = np.percentile(values * scale, [25, 50, 75])
                    row[f"{column}_median"] = med
                    row[f"{column}_iqr"] = q3 - q1
                else:
                    hits, total = success_counts(results, policy, touch, estimator)
                    row["runs"] = total
                    row["success"] = hits / total if total else math.nan
                    rows.append(row)
    return rows


@dataclass(frozen=True)
class PairedTest:
    """A two-sided Wilcoxon signed-rank test of ``a`` against ``b`` over paired runs."""

    a: str
    b: str
    touch: int
    metric: str
    runs: int
    a_better: int
    b_better: int
    median_difference: float
    p_value: float
    p_holm: float

    @property
    def significant(self) -> bool:
        return self.p_holm < 0.05


def holm(p_values: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the input order."""
    m = len(p_values)
    order = np.argsort(p_values, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[index]))
        adjusted[index] = running
    return adjusted.tolist()


def _paired(
    a: str, b: str, runs_a: NDArray[np.int64], va: NDArray[np.float64], runs_b: NDArray[np.int64], vb: Any
) -> tuple[str, str, int, int, int, float, float]:
    from scipy.stats import wilcoxon

    common, ia, ib = np.intersect1d(runs_a, runs_b, return_indices=True)
    diff = va[ia] - vb[ib]
    if len(common) < 2 or np.all(diff == 0):
        p = 1.0
    else:
        p = float(wilcoxon(va[ia], vb[ib], zero_method="zsplit").pvalue)
    median = float(np.median(diff)) if len(diff) else math.nan
    return a, b, len(common), int(np.sum(diff < 0)), int(np.sum(diff > 0)), median, p


def paired_tests(
    results: Results, touch: int, metric: str = "rotation_error_deg", estimator: str | None = None
) -> list[PairedTest]:
    """Every pair of policies of one estimator (default the first) at one touch count,
    Holm-corrected within that family."""
    raw = []
    policies = results.policies
    for i, a in enumerate(policies):
        for b in policies[i + 1 :]:
            raw.append(
                _paired(
                    a,
                    b,
                    *results.select(a, touch, metric, estimator),
                    *results.select(b, touch, metric, estimator),
                )
            )
    return _holm_tests(raw, touch, metric)


def estimator_tests(
    results: Results, touch: int, a: str, b: str, metric: str = "rotation_error_deg"
) -> list[PairedTest]:
    """Estimator ``a`` against ``b`` for every policy at one touch count, Holm-corrected over policies.

    The test labels are ``"policy (estimator)"``.
    """
    raw = [
        _paired(
            f"{p} ({a})",
            f"{p} ({b})",
            *results.select(p, touch, metric, a),
            *results.select(p, touch, metric, b),
        )
        for p in results.policies
    ]
    return _holm_tests(raw, touch, metric)


def _holm_tests(
    raw: list[tuple[str, str, int, int, int, float, float]], touch: int, metric: str
) -> list[PairedTest]:
    adjusted = holm([r[-1] for r in raw])
    return [
        PairedTest(a, b, touch, metric, n, a_better, b_better, median, p, q)
        for (a, b, n, a_better, b_better, median, p), q in zip(raw, adjusted, strict=True)
    ]


def median_interval(values: NDArray[np.float64], confidence: float = 0.95) -> tuple[float, float, float]:
    """Median and its percentile-bootstrap interval (``scipy.stats.bootstrap``, seeded).

    A sample of one value, or of identical values, has a degenerate interval at that value.
    """
    from scipy.stats import bootstrap

    data = np.asarray(values, dtype=np.float64)
    median = float(np.median(data))
    if len(data) < 2 or np.all(data == data[0]):
        return median, median, median
    result = bootstrap(
        (data,),
        lambda x, axis: np.median(x, axis=axis),
        confidence_level=confidence,
        n_resamples=1000,
        method="percentile",
        vectorized=True,
        rng=np.random.default_rng(0),
    )
    return median, float(result.confidence_interval.low), float(result.confidence_interval.high)


def wilson_interval(successes: int, total: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """Success rate and its Wilson score interval (Wilson 1927; Newcombe 1998, method 3).

    The interval holds the rates ``p`` whose score test does not reject
    ``successes`` of ``total``: centre ``(p̂ + z²/2n) / (1 + z²/n)``, half-width
    ``z / (1 + z²/n) · sqrt(p̂(1 - p̂)/n + z²/4n²)``, with the ends at 0 and 1 exact
    when no trial, or every trial, succeeded. In closed form here: SciPy's
    ``binomtest(...).proportion_ci(method="wilson")`` gives the same to rounding
    (tests) at hundreds of times the cost, and the report draws thousands.
    """
    from scipy.special import ndtri

    if total == 0:
        return math.nan, math.nan, math.nan
    rate, n = successes / total, float(total)
    z = float(ndtri(0.5 + 0.5 * confidence))
    shrink = 1.0 + z * z / n
    centre = (rate + z * z / (2.0 * n)) / shrink
    half = z / shrink * math.sqrt(rate * (1.0 - rate) / n + z * z / (4.0 * n * n))
    low = 0.0 if successes == 0 else centre - half
    high = 1.0 if successes == total else centre + half
    return rate, low, high


def interval_rows(results: Results, touches: tuple[int, ...] = SUMMARY_TOUCHES) -> list[dict[str, Any]]:
    """Per object (and pooled, ``object="all"``), touch count, estimator and policy:
    medians with 95 % bootstrap intervals of rotation, position (mm) and ADI (mm), and
    the success rate with its Wilson interval."""
    rows = []
    available = set(results.touches.tolist())
    scopes: list[str | None] = [None, *results.objects] if len(results.objects) > 1 else [None]
    for scope in scopes:
        for touch in (t for t in touches if t in available):
            for estimator in results.estimators:
                for policy in results.policies:
                    _, rot = results.select(policy, touch, "rotation_error_deg", estimator, scope)
                    if len(rot) == 0:
                        continue
                    _, pos = results.select(policy, touch, "position_error_m", estimator, scope)
                    _, adi = results.select(policy, touch, "adi_m", estimator, scope)
                    hits = int(np.sum(success(rot, pos)))
                    rows.append(
                        {
                            "object": "all" if scope is None else scope,
                            "touch": touch,
                            "estimator": estimator,
                            "policy": policy,
                            "runs": len(rot),
                            "rotation_deg": median_interval(rot),
                            "position_mm": median_interval(pos * 1e3),
                            "adi_mm": median_interval(adi * 1e3),
                            "success": wilson_interval(hits, len(rot)),
                        }
                    )
    return rows


def agreement(results: Results) -> dict[str, tuple[int, int]]:
    """How often criteria choose the same ray on the same states (the ``choices`` column).

    Returns, per criterion, (decisions where it chose as ``dopt`` did, decisions),
    and under ``"kl, renyi, bhattacharyya, dopt"`` the decisions where all four agreed.
    """
    decisions = [
        dict(part.split("=") for part in cell.split(";")) for cell in results.columns["choices"] if cell
    ]
    out: dict[str, tuple[int, int]] = {}
    if not decisions:
        return out
    for name in decisions[0]:
        if name != "dopt":
            out[name] = (sum(d[name] == d["dopt"] for d in decisions), len(decisions))
    group = ("kl", "renyi", "bhattacharyya", "dopt")
    if all(g in decisions[0] for g in group):
        out[", ".join(group)] = (sum(len({d[g] for g in group}) == 1 for d in decisions), len(decisions))
    return out


def runs_for_significance(comparisons: int, alpha: float = 0.05) -> int:
    """Fewest paired runs at which a two-sided Wilcoxon test can reach ``alpha / comparisons``.

    The smallest two-sided p of the exact signed-rank test over ``n`` runs is
    ``2 / 2**n`` (one policy better in every run); Holm's first step compares the
    smallest p with ``alpha / comparisons``.
    """
    n = 1
    while 2.0 / 2**n >= alpha / max(comparisons, 1):
        n += 1
    return n


#: The median of an efficient estimator's rotation error over the floor ``sqrt(tr Σ)`` when the
#: bound is isotropic: ``|φ| / sqrt(3 σ²)`` is ``χ₃ / √3``, whose median is ``sqrt(χ²₃ median / 3)``.
EFFICIENT_MEDIAN_RATIO = 0.8881


#: The same with one axis carrying all of the bound: ``|z|``, median 0.6745.
EFFICIENT_MEDIAN_RATIO_1D = 0.6745


def rms_ratio(errors: NDArray[np.float64], floors: NDArray[np.float64]) -> float:
    """Root-mean-square error over root-mean-square floor: the ratio the bound speaks of (≥ ~1)."""
    return float(np.sqrt(np.mean(np.square(errors))) / np.sqrt(np.mean(np.square(floors))))


CALIBRATION_TOUCHES = (10, 15, 30, 50)


#: The decision rule the calibration report judges: act on an estimate whose confidence is at least this.
CONFIDENT = 0.9


#: An estimate this far off (degrees) is a failure the rule must not call confident.
FAILURE_DEG = 10.0


@dataclass(frozen=True)
class Calibration:
    """How well the confidence of one group of estimates predicted their success.

    Attributes
    ----------
    estimates : int
    bins : list of (low, high, count, mean confidence, success rate)
        Deciles of confidence; empty bins are left out.
    brier, brier_constant : float
        Mean squared error of the confidence as a prediction of success, and that of
        the constant predictor (the group's success rate).
    precision : float
        Share of the estimates with confidence >= 0.9 that succeeded (NaN if none).
    failure_recall : float
        Share of the estimates more than 10 deg off whose confidence was < 0.9 (NaN if none).
    coverage : float
        Share of the successes whose confidence was >= 0.9 (NaN if none).
    confident, failures, successes : int
        The counts behind the three shares.
    nees_median : float
    """

    estimates: int
    bins: list[tuple[float, float, int, float, float]]
    brier: float
    brier_constant: float
    precision: float
    failure_recall: float
    coverage: float
    confident: int
    failures: int
    successes: int
    nees_median: float


def calibration(
    confidence: NDArray[np.float64],
    succeeded: NDArray[np.bool_],
    rotation_deg: NDArray[np.float64],
    nees: NDArray[np.float64],
) -> Calibration:
    """The reliability table, Brier scores and the ``confidence >= 0.9`` rule of one group."""
    c, ok = np.asarray(confidence, dtype=np.float64), np.asarray(succeeded, dtype=bool)
    edges = np.arange(11) / 10.0  # exact tenths: 0.3 belongs to 0.3-0.4
    index = np.clip(np.digitize(c, edges[1:-1]), 0, 9)
    bins = [
        (
            float(edges[k]),
            float(edges[k + 1]),
            int(np.sum(index == k)),
            float(np.mean(c[index == k])),
            float(np.mean(ok[index == k])),
        )
        for k in range(10)
        if np.any(index == k)
    ]
    rate = float(np.mean(ok)) if len(ok) else math.nan
    sure = c >= CONFIDENT
    far = np.asarray(rotation_deg) > FAILURE_DEG
    return Calibration(
        estimates=len(c),
        bins=bins,
        brier=float(np.mean((c - ok) ** 2)) if len(c) else math.nan,
        brier_constant=float(np.mean((rate - ok) ** 2)) if len(c) else math.nan,
        precision=float(np.mean(ok[sure])) if np.any(sure) else math.nan,
        failure_recall=float(np.mean(~sure[far])) if np.any(far) else math.nan,
        coverage=float(np.mean(sure[ok])) if np.any(ok) else math.nan,
        confident=int(np.sum(sure)),
        failures=int(np.sum(far)),
        successes=int(np.sum(ok)),
        nees_median=float(np.nanmedian(nees)) if np.any(np.isfinite(nees)) else math.nan,
    )


def calibration_groups(results: Results) -> dict[tuple[str, str, int], Calibration]:
    """:func:`calibration` per (object or ``"all"``, policy, touch count) of the hypotheses estimator."""
    out: dict[tuple[str, str, int], Calibration] = {}
    if "hypotheses" not in results.estimators or "confidence" not in results.columns:
        return out
    for scope in (None, *results.objects) if len(results.objects) > 1 else (None,):
        for policy in results.policies:
            for touch in CALIBRATION_TOUCHES:
                pick = partial(results.select, policy, touch, estimator="hypotheses", obj=scope)
                _, conf = pick("confidence")
                if len(conf) == 0 or not np.all(np.isfinite(conf)):
                    continue
                _, rot = pick("rotation_error_deg")
                _, pos = pick("position_error_m")
                _, nees = pick("nees")
                out[("all" if scope is None else scope, policy, touch)] = calibration(
                    conf, success(rot, pos), rot, nees
                )
    return out


def quartile_series(results: Results, column: str, policy: str, estimator: str) -> NDArray[np.float64]:
    """First quartile, median and third quartile of ``column`` over runs at every touch count, (3, T).

    The lines and bands of ``fig1_errors``; NaN at a touch count without rows.
    """
    series = []
    for touch in results.touches:
        _, values = results.select(policy, int(touch), column, estimator)
        series.append(np.percentile(values, [25, 50, 75]) if len(values) else [math.nan] * 3)
    return np.asarray(np.array(series).T, dtype=np.float64)


def median_or_nan(values: NDArray[np.float64]) -> float:
    return float(np.median(values)) if len(values) else math.nan
