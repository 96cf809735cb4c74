"""Figures, tables and paired statistics from a sweep's ``results.csv``.

``write_report(folder)`` writes, next to the results:

* ``fig1_errors.png/.pdf``: mean and spread (±1 standard deviation, clipped at 0)
  of position error, rotation error and ADI against the number of touches, one
  line per policy (the paper's Fig. 1);
* ``fig2_adi_boxes.png/.pdf``: box plots of ADI per policy at selected touch
  counts (the paper's Fig. 2);
* ``success_rate.png/.pdf``: share of runs with rotation < 5 deg and position
  < 5 mm against touches;
* ``summary.md``: medians and interquartile ranges per estimator and policy at 5,
  10, 15, 30 and 50 touches, success rates, paired Wilcoxon signed-rank tests over runs
  of rotation error between every two policies of one estimator (Holm-corrected
  per estimator and touch count), the estimators against each other per policy,
  and the calibration (NEES) and ambiguity flag of the ``hypotheses`` estimator.

With several estimators in one file, every figure has one row of panels per
estimator.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import cached_property, partial
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .metrics import SUCCESS_POSITION_M, SUCCESS_ROTATION_DEG, success
from .storage import COLUMNS, read_rows

__all__ = [
    "Calibration",
    "PairedTest",
    "Results",
    "agreement",
    "calibration",
    "calibration_groups",
    "estimator_tests",
    "holm",
    "interval_rows",
    "load_results",
    "median_interval",
    "paired_tests",
    "quartile_series",
    "summary_rows",
    "wilson_interval",
    "write_report",
]

SUMMARY_TOUCHES = (5, 10, 15, 30, 50)
RUN_STRIDE = 10**6
METRICS = (
    ("position_error_m", "position error", "mm", 1e3),
    ("rotation_error_deg", "rotation error", "deg", 1.0),
    ("adi_m", "ADI", "mm", 1e3),
    ("add_m", "ADD", "mm", 1e3),
)
TEXT_COLUMNS = ("object", "estimator", "policy", "belief", "choices", "failure")
FLAG_COLUMNS = ("converged", "fallback", "ambiguous")
CHI2_6_MEDIAN = 5.348
NUMERIC = tuple(c for c in COLUMNS if c not in TEXT_COLUMNS + FLAG_COLUMNS)


@dataclass(frozen=True)
class Results:
    """A results table as columns, with estimators and policies in their sweep order."""

    columns: dict[str, NDArray[Any]]
    policies: tuple[str, ...]
    objects: tuple[str, ...]
    estimators: tuple[str, ...] = ("tiqf",)
    #: The rows of episodes that could not go on (their ``failure`` says why).
    failures: tuple[dict[str, str], ...] = ()

    def select(
        self, policy: str, touch: int, column: str, estimator: str | None = None, obj: str | None = None
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Run ids and values of ``column`` for one policy at one touch count, sorted by id.

        ``estimator`` defaults to the first; ``obj=None`` pools every object, with
        ids ``object index * 10**6 + run`` so that pairing stays within an object.
        """
        chosen = self.estimators[0] if estimator is None else estimator
        rows = self._groups.get((chosen, policy, float(touch)), np.zeros(0, dtype=np.int64))
        if obj is not None:
            rows = rows[self.columns["object"][rows] == obj]
        runs = self.columns["run"][rows].astype(np.int64) + RUN_STRIDE * self._object_index[rows]
        order = np.argsort(runs)
        return runs[order], self.columns[column][rows][order].astype(np.float64)

    @cached_property
    def _groups(self) -> dict[tuple[str, str, float], NDArray[np.int64]]:
        """Row indices of every (estimator, policy, touch), in row order: the report selects
        thousands of times from one table."""
        groups: dict[tuple[str, str, float], list[int]] = {}
        keys = zip(
            self.columns["estimator"].tolist(),
            self.columns["policy"].tolist(),
            self.columns["touch"].astype(np.float64).tolist(),
            strict=True,
        )
        for row, key in enumerate(keys):
            groups.setdefault(key, []).append(row)
        return {key: np.array(rows, dtype=np.int64) for key, rows in groups.items()}

    @cached_property
    def _object_index(self) -> NDArray[np.int64]:
        """Each row's object, as its index in :attr:`objects`."""
        index = {o: i for i, o in enumerate(self.objects)}
        return np.array([index[o] for o in self.columns["object"].tolist()], dtype=np.int64)

    @property
    def touches(self) -> NDArray[np.int64]:
        return np.unique(self.columns["touch"].astype(np.int64))


def load_results(path: str | Path) -> Results:
    """Read ``results.csv`` (or a folder holding it); a sweep in progress reads too.

    Rows that record a failed episode (a non-empty ``failure``) go to
    :attr:`Results.failures`, not into the statistics.
    """
    file = Path(path)
    if file.is_dir():
        file = file / "results.csv"
    if not file.is_file():
        raise InputError(f"no results file at {file}")
    everything = read_rows(file)
    failures = tuple(row for row in everything if row["failure"])
    rows = [row for row in everything if not row["failure"]]
    if not rows:
        raise InputError(f"{file} holds no rows of a finished episode yet")
    columns: dict[str, NDArray[Any]] = {}
    for name in rows[0]:
        values = [row[name] for row in rows]
        if name in NUMERIC:
            try:
                # An empty cell is a value the row's estimator does not have (NEES of TIQF).
                columns[name] = np.array([v if v != "" else "nan" for v in values], dtype=np.float64)
            except ValueError:
                raise InputError(f"{file}: column {name} holds a non-number") from None
        elif name in FLAG_COLUMNS:
            columns[name] = np.array([v == "true" for v in values])
        else:
            columns[name] = np.array(values)
    policies = tuple(dict.fromkeys(columns["policy"].tolist()))
    objects = tuple(dict.fromkeys(columns["object"].tolist()))
    estimators = tuple(dict.fromkeys(columns["estimator"].tolist()))
    return Results(columns, policies, objects, estimators, failures)


def _success(results: Results, policy: str, touch: int, estimator: str | None = None) -> tuple[int, int]:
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
                    hits, total = _success(results, policy, touch, estimator)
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


def _sentence(test: PairedTest) -> str:
    unit, scale = ("mm", 1e3) if test.metric.endswith("_m") else ("deg", 1.0)
    verdict = "significant" if test.significant else "not significant"
    if test.a_better == test.b_better == 0:
        return f"{test.a} and {test.b}: no difference in {_count(test.runs, 'run')}; {verdict}."
    a_lower = test.median_difference < 0 or (test.median_difference == 0 and test.a_better > test.b_better)
    lower, other = (test.a, test.b) if a_lower else (test.b, test.a)
    wins = test.a_better if a_lower else test.b_better
    return (
        f"{lower} vs {other}: {lower} lower in {wins} of {_count(test.runs, 'run')}, median paired "
        "difference "
        f"{abs(test.median_difference) * scale:.2f} {unit}; p = {test.p_value:.3g}, "
        f"Holm p = {test.p_holm:.3g}: {verdict}."
    )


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


def _agreement_lines(results: Results) -> list[str]:
    shares = agreement(results)
    if not shares:
        return []
    lines = [
        "## How often the criteria choose the same ray",
        "",
        "At every decision on the 6-D belief, each criterion's choice among the same candidates by the same "
        "rule was recorded. With equal means and a rank-1 update, KL, Rényi and Bhattacharyya are monotone "
        "in the gain that D-optimality maximises, so they should agree with it (docs/planning.md); the "
        "Fisher divergence and W2 depend on the covariance's scale and need not.",
        "",
        "| criterion | same choice as dopt |",
        "|---|---|",
    ]
    for name, (same, total) in shares.items():
        lines.append(f"| {name} | {same / total:.0%} of {total} |")
    return [*lines, ""]


def _interval_lines(results: Results) -> list[str]:
    def cell(v: tuple[float, float, float], fmt: str = ".2f") -> str:
        return f"{v[0]:{fmt}} [{v[1]:{fmt}}, {v[2]:{fmt}}]"

    lines = [
        "## Medians and success with 95 % intervals"
        + (" (pooled over objects, then per object)" if len(results.objects) > 1 else ""),
        "",
        "Medians with percentile-bootstrap intervals; success rate with its Wilson interval.",
        "",
        "| object | touches | estimator | policy | rotation (deg) | position (mm) | ADI (mm) | success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in interval_rows(results):
        rate = row["success"]
        lines.append(
            f"| {row['object']} | {row['touch']} | {row['estimator']} | {row['policy']} | "
            f"{cell(row['rotation_deg'])} | {cell(row['position_mm'])} | {cell(row['adi_mm'])} | "
            f"{rate[0]:.0%} [{rate[1]:.0%}, {rate[2]:.0%}] of {row['runs']} |"
        )
    return [*lines, ""]


def _test_lines(tests: list[PairedTest], what: str) -> list[str]:
    significant = [t for t in tests if t.significant]
    if significant:
        lines = [f"{len(significant)} of {len(tests)} {what} are significant at 0.05 after Holm correction:"]
    else:
        runs = max(t.runs for t in tests)
        floor = 2.0 / 2**runs if runs else 1.0
        lines = [
            f"No difference is significant at 0.05 after Holm correction ({len(tests)} comparisons; "
            f"with {_count(runs, 'run')} the smallest possible two-sided p is {floor:.3g})."
        ]
    return [*lines, "", *(f"- {_sentence(t)}" for t in sorted(tests, key=lambda t: t.p_value)), ""]


def _section(title: str, available: set[int], tests: Callable[[int], list[PairedTest]]) -> list[str]:
    """Every paired test of one family, in words, one subsection per summary touch count."""
    lines = [
        f"### {title} (rotation error; Wilcoxon signed-rank over paired runs, Holm per touch count)",
        "",
    ]
    for touch in SUMMARY_TOUCHES:
        if touch in available:
            lines += [f"#### {touch} touches", "", *_test_lines(tests(touch), "differences")]
    return lines


def _matrix(tests: list[PairedTest], policies: tuple[str, ...]) -> list[str]:
    """Paired tests of every two policies as one matrix: row minus column, median paired difference."""
    cell: dict[tuple[str, str], str] = {}
    for t in tests:
        mark = "**" if t.significant else ""
        for row, col, sign in ((t.a, t.b, 1.0), (t.b, t.a, -1.0)):
            cell[(row, col)] = f"{mark}{sign * t.median_difference:+.2f} (p {t.p_holm:.2g}){mark}"
    header = "| row − column | " + " | ".join(policies) + " |"
    lines = [header, "|---" * (len(policies) + 1) + "|"]
    for row in policies:
        lines.append(f"| {row} | " + " | ".join(cell.get((row, col), "–") for col in policies) + " |")
    return lines


def _matrix_lines(results: Results, available: set[int]) -> list[str]:
    """One compact matrix of policy comparisons per estimator and summary touch count."""
    if len(results.policies) < 2:
        return []
    lines = [
        "## Policies against each other",
        "",
        "Median paired difference of rotation error (deg), row policy minus column policy, over the runs "
        "both have; negative: the row policy is better. p: Wilcoxon signed-rank, Holm-corrected over the "
        "pairs of one estimator and touch count; **bold**: significant at 0.05.",
        "",
    ]
    for estimator in results.estimators:
        for touch in SUMMARY_TOUCHES:
            if touch in available:
                tests = paired_tests(results, touch, estimator=estimator)
                lines += [f"### {estimator}, {touch} touches", "", *_matrix(tests, results.policies), ""]
    return lines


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


def _headline(results: Results, available: set[int]) -> list[str]:
    """Three to five lines: who wins, by how much, with intervals, and whether it is significant."""
    touch = (
        max(t for t in available if t in SUMMARY_TOUCHES)
        if available & set(SUMMARY_TOUCHES)
        else max(available)
    )
    ranked = []
    for estimator in results.estimators:
        for policy in results.policies:
            _, rot = results.select(policy, touch, "rotation_error_deg", estimator)
            if len(rot):
                ranked.append((float(np.median(rot)), estimator, policy, rot))
    ranked.sort(key=lambda r: r[0])
    _, estimator, policy, rot = ranked[0]
    median, lo, hi = median_interval(rot)
    wins, total = _success(results, policy, touch, estimator)
    _, rate_lo, rate_hi = wilson_interval(wins, total)
    lines = [
        "## Answer",
        "",
        f"- **Best at {touch} touches: {estimator} with {policy}**, median rotation error {median:.2f} deg "
        f"(95 % interval {lo:.2f}-{hi:.2f}), success {wins} of {total} ({rate_lo:.0%}-{rate_hi:.0%}).",
    ]
    others = [r for r in ranked[1:] if r[1] == estimator]
    if others:
        tests = paired_tests(results, touch, estimator=estimator)
        runner = others[0][2]
        test = next(t for t in tests if {t.a, t.b} == {policy, runner})
        sign = 1.0 if test.a == policy else -1.0
        verdict = "significant" if test.significant else "not significant"
        lines.append(
            f"- Against the runner-up policy {runner} ({estimator}): median paired difference "
            f"{sign * test.median_difference:+.2f} deg over {_count(test.runs, 'run')}, "
            f"Holm p = {test.p_holm:.2g}: "
            f"{verdict}."
        )
        comparisons = len(tests)
        needed = runs_for_significance(comparisons)
        runs = test.runs
        bar = f"Holm over {comparisons} pairs needs p < {0.05 / comparisons:.2g}"
        if runs < needed:
            lines.append(
                f"- With {_count(runs, 'paired run')} no policy difference can be significant: the smallest "
                f"two-sided p is {2.0 / 2**runs:.3g} and {bar}, i.e. at least {needed} runs (more where "
                "the policies do not differ in every run)."
            )
        else:
            lines.append(
                f"- With {_count(runs, 'paired run')} a difference can be significant ({bar}; the smallest "
                f"two-sided p is {2.0 / 2**runs:.3g}); {needed} runs is the least at which it can."
            )
    if len(results.estimators) >= 2:
        other = next(e for e in results.estimators if e != estimator)
        test = next(
            t for t in estimator_tests(results, touch, estimator, other) if t.a.startswith(f"{policy} (")
        )
        _, other_rot = results.select(policy, touch, "rotation_error_deg", other)
        verdict = "significant" if test.significant else "not significant"
        lines.append(
            f"- {estimator} against {other} with {policy}: median {median:.2f} vs "
            f"{float(np.median(other_rot)):.2f} deg, Holm p = {test.p_holm:.2g}: {verdict}."
        )
    cal = calibration_groups(results).get(("all", policy, touch)) if estimator == "hypotheses" else None
    if cal is not None:
        right = "none" if math.isnan(cal.precision) else f"{cal.precision:.0%}"
        flagged = (
            f"no estimate was more than {FAILURE_DEG:g} deg off"
            if cal.failures == 0
            else f"{round(cal.failure_recall * cal.failures)} of the {cal.failures} estimates more than "
            f"{FAILURE_DEG:g} deg off were not"
        )
        lines.append(
            f"- Its confidence: {cal.confident} of {cal.estimates} estimates reached {CONFIDENT:g} and "
            f"{right} of them succeeded; {flagged}; Brier {cal.brier:.3f} against "
            f"{cal.brier_constant:.3f} for a constant predictor."
        )
    if results.failures:
        lines.append(
            f"- {len(results.failures)} episode(s) could not go on and are left out of every statistic "
            "(see 'Failed episodes')."
        )
    return [*lines, ""]


def _failure_lines(results: Results) -> list[str]:
    """Failed episodes, counted per object, estimator and policy, with their reasons."""
    if not results.failures:
        return []
    counts: dict[tuple[str, str, str], list[str]] = {}
    for row in results.failures:
        counts.setdefault((row["object"], row["estimator"], row["policy"]), []).append(
            f"run {row['run']}: {row['failure']}"
        )
    lines = [
        "## Failed episodes",
        "",
        "| object | estimator | policy | failed | reasons |",
        "|---|---|---|---|---|",
    ]
    for (obj, estimator, policy), reasons in sorted(counts.items()):
        lines.append(f"| {obj} | {estimator} | {policy} | {len(reasons)} | {'; '.join(reasons)} |")
    return [*lines, ""]


def _floor_lines(results: Results, available: set[int]) -> list[str]:
    """Error against the Cramér-Rao floor of the touches taken, and missed rays per touch."""
    lines = [
        "## Error against the floor, and missed rays",
        "",
        "Floor: the root-mean-square Cramér-Rao bound of the rotation at the true pose for the touches "
        "each run actually took (ray likelihood, |cos| capped at 0.3, prior included). A ratio near 1 "
        "means the touches allowed no better; far above 1, the estimator lost information (the ratio of "
        "a median error to an rms floor can be a little below 1). The Fisher divergence and W2 "
        "criteria depend on the scale of the covariance; the others do not. Missed rays: planned rays "
        "that touched nothing, per touch after the first random ones, up to that touch.",
        "",
        "| touches | estimator | policy | median rotation / floor | median floor (deg) "
        "| missed rays per touch |",
        "|---|---|---|---|---|---|",
    ]
    cols = results.columns
    for touch in SUMMARY_TOUCHES:
        if touch not in available:
            continue
        for estimator in results.estimators:
            for policy in results.policies:
                _, rot = results.select(policy, touch, "rotation_error_deg", estimator)
                _, floor = results.select(policy, touch, "crb_rotation_deg", estimator)
                if len(rot) == 0:
                    continue
                mask = (cols["policy"] == policy) & (cols["estimator"] == estimator)
                mask &= (cols["touch"] > cols["touch"][mask].min()) & (cols["touch"] <= touch)
                misses = float(np.mean(cols["missed_rays"][mask])) if np.any(mask) else math.nan
                lines.append(
                    f"| {touch} | {estimator} | {policy} | {np.median(rot / floor):.2f} | "
                    f"{np.median(floor):.2f} | {misses:.2f} |"
                )
    return [*lines, ""]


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


def _share(value: float, count: int) -> str:
    return "–" if math.isnan(value) else f"{value:.0%} of {count}"


def _calibration_lines(results: Results, available: set[int]) -> list[str]:
    """The confidence of the hypotheses estimator against what happened."""
    groups = calibration_groups(results)
    if not groups:
        return []
    lines = [
        "## Calibration of the hypotheses estimator",
        "",
        "`confidence`: the estimate's own probability of success (rotation < 5 deg and position < 5 mm). "
        f"The rule `confidence >= {CONFIDENT:g}`: **precision** is the share of confident estimates that "
        f"succeeded, **failure recall** the share of estimates more than {FAILURE_DEG:g} deg off that were "
        "not confident, **coverage** the share of successes that were confident. Brier: mean squared error "
        "of the confidence, beside that of a constant predictor (the success rate). NEES: the 6-D "
        f"normalised error of the truth under the estimate's covariance (χ²₆ median {CHI2_6_MEDIAN:.2f}).",
        "",
        "| object | policy | touches | estimates | precision | failure recall | coverage "
        "| Brier (constant) | median NEES |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (obj, policy, touch), cal in groups.items():
        lines.append(
            f"| {obj} | {policy} | {touch} | {cal.estimates} | {_share(cal.precision, cal.confident)} | "
            f"{_share(cal.failure_recall, cal.failures)} | {_share(cal.coverage, cal.successes)} | "
            f"{cal.brier:.3f} ({cal.brier_constant:.3f}) | {cal.nees_median:.2f} |"
        )
    lines += [
        "",
        "### Reliability (all objects): confidence deciles against the observed success rate",
        "",
        "| policy | touches | decile | estimates | mean confidence | success rate | gap |",
        "|---|---|---|---|---|---|---|",
    ]
    for (obj, policy, touch), cal in groups.items():
        if obj != "all":
            continue
        for low, high, count, mean_c, rate in cal.bins:
            lines.append(
                f"| {policy} | {touch} | {low:.1f}-{high:.1f} | {count} | {mean_c:.2f} | {rate:.2f} | "
                f"{mean_c - rate:+.2f} |"
            )
    return [*lines, ""]


def write_summary(results: Results, out: Path, config: dict[str, Any] | None = None) -> Path:
    """Write ``summary.md``."""
    lines = [f"# Results: {', '.join(results.objects)}", ""]
    if config:
        c = config.get("config", config)
        if float(c.get("init_rotation_deg", 0)) >= 180:
            start = (
                "orientation unknown (uniform on SO(3)), "
                f"centroid uniform in ±{c.get('init_translation_m')} m, "
                f"{c.get('random_touches')} random touches first"
            )
        else:
            start = f"initial error ±{c.get('init_rotation_deg')} deg / ±{c.get('init_translation_m')} m"
        lines += [
            f"{_count(c.get('runs', 0), 'run')} per policy, {c.get('touches')} touches, "
            f"{c.get('candidates')} candidates, "
            f"noise {c.get('noise')} m, {start}, seed {c.get('seed')}; estimators "
            f"{', '.join(results.estimators)}.",
            "",
        ]
        for name, mesh in config.get("meshes", {}).items():
            digest = mesh.get("sha256")
            where = f"`{Path(str(mesh.get('mesh'))).name}`" if digest else "built in"
            lines.append(
                f"Mesh `{name}`: {where}, {mesh.get('faces')} faces"
                + (f", sha256 `{digest[:16]}`" if digest else "")
                + (f", scaled to {mesh['scale_to']} m" if mesh.get("scale_to") else "")
                + "."
            )
        if config.get("meshes"):
            lines.append("")
    available = set(results.touches.tolist())
    lines += _headline(results, available)
    lines += [
        "## Errors and success",
        "",
        f"Success: rotation error < {SUCCESS_ROTATION_DEG:g} deg and position error < "
        f"{SUCCESS_POSITION_M * 1e3:g} mm. Cells: median (interquartile range).",
        "",
        "| touches | estimator | policy | rotation error (deg) | position error (mm) | ADI (mm) | ADD (mm) "
        "| success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    order = (1, 0, 2, 3)  # rotation error first
    for row in summary_rows(results):
        cells = [f"{row[f'{METRICS[k][0]}_median']:.2f} ({row[f'{METRICS[k][0]}_iqr']:.2f})" for k in order]
        lines.append(
            f"| {row['touch']} | {row['estimator']} | {row['policy']} | "
            + " | ".join(cells)
            + f" | {row['success']:.0%} of {row['runs']} |"
        )
    cols = results.columns
    fallbacks = cols["fallback"]
    max_misses = (config or {}).get("config", config or {}).get("max_misses", 10)
    if np.any(fallbacks):
        lines += [
            "",
            f"Touches taken by the random fallback after {max_misses} planned rays missed, per estimator and "
            "policy: "
            + ", ".join(
                f"{p} ({e}) {int(np.sum(fallbacks & (cols['policy'] == p) & (cols['estimator'] == e)))}"
                for e in results.estimators
                for p in results.policies
            )
            + ".",
        ]
    lines.append("")
    lines += _failure_lines(results)
    lines += _matrix_lines(results, available)
    lines += _interval_lines(results)
    lines += _floor_lines(results, available)
    lines += _calibration_lines(results, available)
    lines += _agreement_lines(results)
    lines += ["## Details: every paired test in words", ""]
    if len(results.estimators) >= 2:
        a, b = results.estimators[-1], results.estimators[0]
        lines += _section(
            f"{a} against {b}, per policy", available, lambda touch: estimator_tests(results, touch, a, b)
        )
    if len(results.policies) >= 2:
        for estimator in results.estimators:
            lines += _section(
                f"Policies, {estimator} estimator",
                available,
                partial(paired_tests, results, estimator=estimator),
            )
    path = out / "summary.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _count(n: int, noun: str) -> str:
    """``"1 run"``, ``"6 runs"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _median(values: NDArray[np.float64]) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _save(fig: Any, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=150, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    return paths


def write_figures(results: Results, out: Path, workers: int = 1) -> list[Path]:
    """Write the figures as PNG and PDF (one row of panels per estimator), ``workers`` at a time.

    Each figure is drawn by its own function (:data:`FIGURES`); with ``workers > 1``
    they run in that many processes, since matplotlib draws in one thread.
    """
    parts = _in_processes([partial(draw, results, out) for draw in FIGURES], workers)
    return [path for part in parts for path in part]


def _in_processes(jobs: list[Callable[[], Any]], workers: int) -> list[Any]:
    """The jobs' results in order: here, or in up to ``workers`` processes."""
    if workers <= 1:
        return [job() for job in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return [future.result() for future in [pool.submit(job) for job in jobs]]


class _Style(NamedTuple):
    """What the figures share: pyplot (on Agg), the touch counts, a colour per policy, a
    row of panels per estimator, and the policies whose spread is shaded."""

    plt: Any
    touches: NDArray[np.int64]
    colours: dict[str, Any]
    rows: int
    banded: list[str]


def _figure_setup(results: Results) -> _Style:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    palette = plt.get_cmap("tab10")
    colours = {policy: palette(i % 10) for i, policy in enumerate(results.policies)}
    touches = results.touches
    return _Style(plt, touches, colours, len(results.estimators), _banded_policies(results, touches))


def _errors_figure(results: Results, out: Path) -> list[Path]:
    """``fig1_errors``: median errors against touches, interquartile bands, the median floor."""
    plt, touches, colours, rows, banded = _figure_setup(results)
    written: list[Path] = []
    fig, axes = plt.subplots(rows, 3, figsize=(15, 4.2 * rows), squeeze=False)
    for line, estimator in zip(axes, results.estimators, strict=True):
        for ax, (column, label, units, scale) in zip(line, METRICS[:3], strict=False):
            for policy in results.policies:
                q1, median, q3 = quartile_series(results, column, policy, estimator) * scale
                style = "--" if policy == "random" else "-"
                ax.plot(touches, median, style, color=colours[policy], label=policy, lw=1.8, zorder=3)
                if policy in banded:
                    ax.fill_between(touches, q1, q3, color=colours[policy], alpha=0.15, lw=0, zorder=1)
                if column == "rotation_error_deg":
                    floor = [
                        _median(results.select(policy, int(t), "crb_rotation_deg", estimator)[1])
                        for t in touches
                    ]
                    ax.plot(touches, floor, ":", color=colours[policy], lw=1.2)
            ax.set_xlabel("number of touches")
            ax.set_ylabel(f"{label} ({units})")
            ax.set_title(
                f"{estimator} (dotted: median floor)" if column == "rotation_error_deg" else estimator
            )
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
        line[0].legend(frameon=False)
    fig.suptitle(
        f"{', '.join(results.objects)}: median over runs; bands: interquartile range of "
        f"{' and '.join(banded)}"
    )
    fig.tight_layout()
    written += _save(fig, out, "fig1_errors")
    plt.close(fig)
    return written


def _adi_figure(results: Results, out: Path) -> list[Path]:
    """``fig2_adi_boxes``: ADI per policy at the summary touch counts."""
    plt, touches, colours, rows, _ = _figure_setup(results)
    written: list[Path] = []
    selected = [t for t in SUMMARY_TOUCHES if t in set(touches.tolist())] or [int(touches[-1])]
    fig, axes = plt.subplots(
        rows, len(selected), figsize=(4.2 * len(selected), 4.2 * rows), squeeze=False, sharey="row"
    )
    for line, estimator in zip(axes, results.estimators, strict=True):
        for ax, touch in zip(line, selected, strict=False):
            data = [results.select(p, touch, "adi_m", estimator)[1] * 1e3 for p in results.policies]
            box = ax.boxplot(data, patch_artist=True)
            for patch, policy in zip(box["boxes"], results.policies, strict=False):
                patch.set_facecolor(colours[policy])
                patch.set_alpha(0.5)
            ax.set_xticks(range(1, len(results.policies) + 1), results.policies, rotation=35, ha="right")
            ax.axhline(10, color="grey", lw=0.8, ls=":")
            ax.set_title(f"{estimator}, {touch} touches")
            ax.set_ylabel("ADI (mm)")
            ax.grid(alpha=0.3, axis="y")
    fig.suptitle("ADI per policy (dotted: 1 cm)")
    fig.tight_layout()
    written += _save(fig, out, "fig2_adi_boxes")
    plt.close(fig)
    return written


def _success_figure(results: Results, out: Path) -> list[Path]:
    """``success_rate``: the success rate against touches."""
    plt, touches, colours, rows, _ = _figure_setup(results)
    written: list[Path] = []
    fig, axes = plt.subplots(1, rows, figsize=(6 * rows, 4.2), squeeze=False)
    for ax, estimator in zip(axes[0], results.estimators, strict=True):
        for policy in results.policies:
            rate = []
            for touch in touches:
                hits, total = _success(results, policy, int(touch), estimator)
                rate.append(100 * hits / total if total else math.nan)
            style = "--" if policy == "random" else "-"
            ax.plot(touches, rate, style, color=colours[policy], label=policy, lw=1.8)
        ax.set_xlabel("number of touches")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-2, 102)
        ax.set_title(
            f"{estimator}: rotation < {SUCCESS_ROTATION_DEG:g} deg and position < "
            f"{SUCCESS_POSITION_M * 1e3:g} mm"
        )
        ax.grid(alpha=0.3)
        ax.legend(frameon=False)
    fig.tight_layout()
    written += _save(fig, out, "success_rate")
    plt.close(fig)
    return written


def _success_by_object_figure(results: Results, out: Path) -> list[Path]:
    """``success_by_object``: success against touches per object, with Wilson 95 % bands."""
    plt, touches, colours, rows, banded = _figure_setup(results)
    written: list[Path] = []
    objects = results.objects
    fig, axes = plt.subplots(
        rows, len(objects), figsize=(4.2 * len(objects), 3.8 * rows), squeeze=False, sharey=True
    )
    for line, estimator in zip(axes, results.estimators, strict=True):
        for ax, obj in zip(line, objects, strict=True):
            for policy in results.policies:
                bands = []
                for touch in touches:
                    _, rot = results.select(policy, int(touch), "rotation_error_deg", estimator, obj)
                    _, pos = results.select(policy, int(touch), "position_error_m", estimator, obj)
                    hits = int(np.sum(success(rot, pos)))
                    bands.append(wilson_interval(hits, len(rot)))
                share, lo, hi = (100 * np.array(b) for b in zip(*bands, strict=True))
                style = "--" if policy == "random" else "-"
                ax.plot(touches, share, style, color=colours[policy], label=policy, lw=1.8, zorder=3)
                if policy in banded:
                    ax.fill_between(touches, lo, hi, color=colours[policy], alpha=0.15, lw=0, zorder=1)
            ax.set_title(f"{obj}, {estimator}")
            ax.set_xlabel("number of touches")
            ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
        line[0].set_ylabel("success rate (%)")
    axes[0][0].legend(frameon=False, fontsize=8)
    fig.suptitle(
        f"success (rotation < {SUCCESS_ROTATION_DEG:g} deg and position < {SUCCESS_POSITION_M * 1e3:g} mm); "
        f"bands: Wilson 95 % intervals of {' and '.join(banded)}"
    )
    fig.tight_layout()
    written += _save(fig, out, "success_by_object")
    plt.close(fig)
    return written


def _floor_figure(results: Results, out: Path) -> list[Path]:
    """``error_floor``: the error against the floor of the touches taken, pooled over objects."""
    plt, touches, colours, rows, _ = _figure_setup(results)
    from matplotlib.ticker import FuncFormatter, LogLocator

    written: list[Path] = []
    fig, axes = plt.subplots(1, rows, figsize=(6 * rows, 4.2), squeeze=False)
    for ax, estimator in zip(axes[0], results.estimators, strict=True):
        for policy in results.policies:
            to_floor = []
            for touch in touches:
                _, rot = results.select(policy, int(touch), "rotation_error_deg", estimator)
                _, bound = results.select(policy, int(touch), "crb_rotation_deg", estimator)
                to_floor.append(_median(rot / bound) if len(rot) else math.nan)
            style = "--" if policy == "random" else "-"
            ax.plot(touches, to_floor, style, color=colours[policy], label=policy, lw=1.5)
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_yscale("log")
        # Plain numbers on the log axis (1, 2, 5, 10), not 2x10^0.
        plain = FuncFormatter(lambda value, _: f"{value:g}")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        ax.yaxis.set_minor_formatter(plain)
        ax.set_xlabel("number of touches")
        ax.set_ylabel("median rotation error / Cramér-Rao floor")
        ax.set_title(estimator)
        ax.grid(alpha=0.3, which="both")
        ax.legend(frameon=False, fontsize=8)
    fig.suptitle("how close each policy came to what its touches allowed (1: at the floor)")
    fig.tight_layout()
    written += _save(fig, out, "error_floor")
    plt.close(fig)
    return written


def _reliability_figure(results: Results, out: Path) -> list[Path]:
    """``reliability``: the confidence's deciles against the observed success rate (none without one)."""
    plt, _, colours, _, _ = _figure_setup(results)
    written: list[Path] = []
    groups = calibration_groups(results)
    touches_with = [t for t in CALIBRATION_TOUCHES if any(k[2] == t for k in groups)]
    if touches_with:
        fig, axes = plt.subplots(1, len(touches_with), figsize=(4.6 * len(touches_with), 4.4), squeeze=False)
        for ax, touch in zip(axes[0], touches_with, strict=True):
            ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":", label="calibrated")
            for policy in results.policies:
                cal = groups.get(("all", policy, touch))
                if cal is None:
                    continue
                mean_c = [b[3] for b in cal.bins]
                rate = [b[4] for b in cal.bins]
                sizes = [12 + 4 * b[2] ** 0.5 for b in cal.bins]
                style = "--" if policy == "random" else "-"
                ax.plot(mean_c, rate, style, color=colours[policy], lw=1.4, label=policy)
                ax.scatter(mean_c, rate, s=sizes, color=colours[policy], zorder=3)
            ax.axvline(CONFIDENT, color="grey", lw=0.6)
            ax.set_xlim(0, 1)
            ax.set_ylim(-0.02, 1.02)
            ax.set_aspect("equal")
            ax.set_xlabel("mean confidence in the decile")
            ax.set_ylabel("observed success rate")
            ax.set_title(f"{touch} touches")
            ax.grid(alpha=0.3)
        axes[0][0].legend(frameon=False, fontsize=8)
        fig.suptitle("reliability of the confidence (hypotheses; marker area: estimates in the decile)")
        fig.tight_layout()
        written += _save(fig, out, "reliability")
        plt.close(fig)
    return written


#: The figures of a report, in the order their files are listed.
FIGURES: tuple[Callable[[Results, Path], list[Path]], ...] = (
    _errors_figure,
    _adi_figure,
    _success_figure,
    _success_by_object_figure,
    _floor_figure,
    _reliability_figure,
)


def quartile_series(results: Results, column: str, policy: str, estimator: str) -> NDArray[np.float64]:
    """First quartile, median and third quartile of ``column`` over runs at every touch count, (3, T).

    The lines and bands of ``fig1_errors``; NaN at a touch count without rows.
    """
    series = []
    for touch in results.touches:
        _, values = results.select(policy, int(touch), column, estimator)
        series.append(np.percentile(values, [25, 50, 75]) if len(values) else [math.nan] * 3)
    return np.asarray(np.array(series).T, dtype=np.float64)


def _banded_policies(results: Results, touches: NDArray[np.int64]) -> list[str]:
    """The policies whose spread a figure shades: random and the best at the last touch count.

    Shading every policy's band makes overlapping mud; the lines still show them all.
    """
    last = int(touches[-1])
    ranked = sorted(
        (
            _median(results.select(p, last, "rotation_error_deg", results.estimators[-1])[1]),
            p,
        )
        for p in results.policies
        if p != "random"
    )
    chosen = [ranked[0][1]] if ranked else []
    return chosen + (["random"] if "random" in results.policies else [])


def write_report(folder: str | Path, workers: int = 1) -> list[Path]:
    """Figures and ``summary.md`` from ``folder/results.csv`` (and ``config.json`` if there).

    ``workers``: processes drawing the figures and writing the summary, side by side
    (see :func:`write_figures`); the files are the same for any number.
    """
    out = Path(folder)
    results = load_results(out)
    config_path = out / "config.json"
    config = json.loads(config_path.read_text(encoding="utf-8")) if config_path.is_file() else None
    jobs = [partial(draw, results, out) for draw in FIGURES]
    *figures, summary = _in_processes([*jobs, partial(write_summary, results, out, config)], workers)
    return [*(path for part in figures for path in part), summary]
