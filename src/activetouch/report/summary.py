"""``summary.md``: the answer first, then the tables and every test in words.

Each section is a function returning its lines, from the statistics of :mod:`.statistics`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import SUCCESS_POSITION_M, SUCCESS_ROTATION_DEG
from .results import METRICS, SUMMARY_TOUCHES, Results
from .statistics import (
    CHI2_6_MEDIAN,
    CONFIDENT,
    EFFICIENT_MEDIAN_RATIO,
    EFFICIENT_MEDIAN_RATIO_1D,
    FAILURE_DEG,
    PairedTest,
    agreement,
    calibration_groups,
    estimator_tests,
    interval_rows,
    median_interval,
    paired_tests,
    rms_ratio,
    runs_for_significance,
    success_counts,
    summary_rows,
    wilson_interval,
)
from .stops import STOP_THRESHOLDS, WRONG_DEG, stop_rows

__all__ = ["summary_text", "write_summary"]


#: Estimates fewer than this cannot judge a confidence's calibration: the summary says so
#: beside the Brier scores (6 runs of the quick start are too few).
MIN_CALIBRATION_RUNS = 30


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
    wins, total = success_counts(results, policy, touch, estimator)
    _, rate_lo, rate_hi = wilson_interval(wins, total)
    lines = [
        "## Answer",
        "",
        f"- **Lowest median rotation error at {touch} touches: {estimator} with {policy}**, {median:.2f} deg "
        f"(95 % interval {lo:.2f}-{hi:.2f}), success {wins} of {total} ({rate_lo:.0%}-{rate_hi:.0%}).",
    ]
    # The lowest median need not succeed most often: say so when another did.
    by_success = max(
        ((*success_counts(results, p, touch, e), e, p) for _, e, p, _ in ranked),
        key=lambda r: r[0] / max(r[1], 1),
    )
    if by_success[0] / max(by_success[1], 1) > wins / max(total, 1):
        won, of, e_best, p_best = by_success
        lines.append(f"- By success, {e_best} with {p_best} did better: {won} of {of}.")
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
        brier = f"Brier {cal.brier:.3f} against {cal.brier_constant:.3f} for a constant predictor"
        if cal.estimates < MIN_CALIBRATION_RUNS:
            brier = (
                f"{cal.estimates} estimates are too few to judge its calibration ({brier}; "
                f"a sweep of {MIN_CALIBRATION_RUNS} runs or more can)"
            )
        lines.append(
            f"- Its confidence: {cal.confident} of {cal.estimates} estimates reached {CONFIDENT:g} and "
            f"{right} of them succeeded; {flagged}; {brier}."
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
        "Floor: the Cramér-Rao bound of the rotation at the true pose for the touches each run actually "
        "took (ray likelihood, |cos| capped at 0.3, prior included, so a Bayesian bound), reported as the "
        "root of the trace of its rotation block. It bounds the mean squared error over many runs, not "
        "the error of any one run. The test of the bound is therefore the rms error over the rms floor: "
        f"at least about 1 for any estimator, near 1 for an efficient one. Per run, an efficient "
        f"estimator's error over its floor is spread like a χ₃ over √3, with a median of "
        f"{EFFICIENT_MEDIAN_RATIO:.2f} (isotropic; down to {EFFICIENT_MEDIAN_RATIO_1D:.2f} when one axis "
        "dominates), and about one run in seven below 0.5. The touches are chosen from the data, which "
        "the bound treats as given, and the cap on grazing rays is the bound's approximation: both can "
        "move a ratio a little either way. The Fisher divergence and W2 criteria depend on the scale of "
        "the covariance; the others do not. Missed rays: planned rays that touched nothing, per touch "
        "after the first random ones, up to that touch.",
        "",
        "| touches | estimator | policy | rms rotation / rms floor | median rotation / floor "
        "| median floor (deg) | missed rays per touch |",
        "|---|---|---|---|---|---|---|",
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
                    f"| {touch} | {estimator} | {policy} | {rms_ratio(rot, floor):.2f} | "
                    f"{np.median(rot / floor):.2f} | {np.median(floor):.2f} | {misses:.2f} |"
                )
    return [*lines, ""]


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


def _stop_lines(results: Results, thresholds: tuple[float, ...]) -> list[str]:
    """Where a robot that acts on the first confident estimate would have stopped, and how right it was."""
    rows = stop_rows(results, thresholds)
    if not rows:
        return []
    lines = [
        "## Stop rule: acting on the first confident estimate",
        "",
        "A robot touches until the confidence first reaches c, then acts. Per run, the first touch "
        "whose confidence is at least c (the runs touch on, so the other tables are unchanged): "
        "**stopped**, the runs that reached c by their last touch; **touches**, median (quartiles) "
        "at the stop; **success at the stop** with its 95 % Wilson interval, which must reach c for "
        f"a calibrated confidence; **stops > {WRONG_DEG:g}°**, stops on a pose more than "
        f"{WRONG_DEG:g}° off; **ever wrong**, runs confident (≥ c) and more than {WRONG_DEG:g}° off "
        "at any touch.",
        "",
        "| object | estimator | policy | c | stopped | touches | success at the stop | "
        f"stops > {WRONG_DEG:g}° | ever wrong |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.stopped:
            rate, low, high = r.success_interval
            success_cell = f"{r.successes} of {r.stopped}, {rate:.0%} ({low:.0%}–{high:.0%})"
            if not r.calibrated:
                success_cell = f"**{success_cell}**"
            med, q1, q3 = r.touches
            touches = f"{med:g} ({q1:g}–{q3:g})"
        else:
            success_cell, touches = "–", "–"
        lines.append(
            f"| {r.object} | {r.estimator} | {r.policy} | {r.threshold:g} | {r.stopped} of {r.runs} | "
            f"{touches} | {success_cell} | {r.wrong} | {r.ever_wrong} |"
        )
    lines += ["", "In bold: success at the stop whose interval lies below c.", ""]
    return lines


def write_summary(results: Results, out: Path, config: dict[str, Any] | None = None) -> Path:
    """Write ``summary.md``."""
    path = out / "summary.md"
    path.write_text(summary_text(results, config), encoding="utf-8")
    return path


def summary_text(results: Results, config: dict[str, Any] | None = None) -> str:
    """The text of ``summary.md`` (Markdown): the Answer first, then the tables and the tests."""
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
            digest, given = mesh.get("sha256"), str(mesh.get("mesh"))
            # A named object (the shipped bunny, spot, ...) or a file the user gave by path.
            where = f"the file `{Path(given).name}`" if Path(given).suffix else "by name"
            lines.append(
                f"Mesh `{name}` ({where}): {mesh.get('faces')} faces"
                + (f", sha256 `{digest}`" if digest else ", built in")
                + (f", scaled to {mesh['scale_to']} m" if mesh.get("scale_to") else "")
                + (
                    f"; errors up to its symmetry ({mesh['symmetry']})"
                    if mesh.get("symmetry", "none") != "none"
                    else ""
                )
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
    saved = (config or {}).get("config", config or {})
    lines += _stop_lines(results, tuple(saved.get("stop_at", STOP_THRESHOLDS)))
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
    return "\n".join(lines) + "\n"


def _count(n: int, noun: str) -> str:
    """``"1 run"``, ``"6 runs"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
