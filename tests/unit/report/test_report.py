"""Statistics of the report on synthetic tables with known answers."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from activetouch.report.results import load_results
from activetouch.report.rows import COLUMNS
from activetouch.report.statistics import holm, paired_tests, summary_rows
from activetouch.report.writer import write_report


def _table(path: Path, values: dict[str, np.ndarray], touches: tuple[int, ...] = (3, 5, 10, 15)) -> Path:
    """Rows for policies whose ADI at every touch is ``values[policy][run]`` scaled by 1/touch."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for policy, adi in values.items():
            for run, value in enumerate(adi):
                for touch in touches:
                    row = {
                        "object": "synthetic",
                        "policy": policy,
                        "run": run,
                        "seed": 0,
                        "touch": touch,
                        "position_error_m": 0.004 if value < 0.01 else 0.02,
                        "rotation_error_deg": 2.0 * value * 100,
                        "add_m": value,
                        "adi_m": value * 3 / touch,
                        "decision_time_s": 0.001,
                        "missed_rays": 0,
                        "fallback": "false",
                        "residual_m": 0.001,
                        "iterations": 10,
                        "converged": "true",
                        "estimator": "tiqf",
                        "nees": "",
                        "ambiguous": "",
                        "belief": "tiqf",
                        "crb_rotation_deg": 1.0,
                        "crb_position_m": 0.001,
                        "choices": "",
                        "failure": "",
                        "confidence": "",
                        "modes": "",
                        "false_contacts": 0,
                        "outliers": "",
                        "outliers_caught": "",
                    }
                    writer.writerow([row[c] for c in COLUMNS])
    return path


def test_holm_matches_a_hand_computation() -> None:
    # Sorted 0.01, 0.03, 0.04 -> 3*0.01, max(0.03, 2*0.03), max(0.06, 1*0.04).
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    assert holm([]) == []


def test_consistent_difference_is_significant(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(0.01, 0.03, 10)
    path = _table(tmp_path / "results.csv", {"good": base * 0.5, "bad": base, "same": base.copy()})
    results = load_results(path)
    tests = {(t.a, t.b): t for t in paired_tests(results, 15)}
    good_bad = tests[("good", "bad")]
    # All 10 differences negative: exact two-sided p = 2 / 2**10.
    assert good_bad.p_value == pytest.approx(2 / 1024)
    # Three comparisons; good-same has the same p, so Holm gives both 3 * p.
    assert good_bad.p_holm == pytest.approx(3 * 2 / 1024)
    assert good_bad.significant and good_bad.a_better == 10
    same = tests[("bad", "same")]
    assert same.p_value == 1.0 and not same.significant
    write_report(tmp_path)
    summary = (tmp_path / "summary.md").read_text()
    assert (
        "good vs bad: good lower in 10 of 10 runs" in summary and "Holm p = 0.00586: significant." in summary
    )
    assert "bad and same: no difference in 10 runs" in summary


def test_summary_medians_iqr_and_success(tmp_path: Path) -> None:
    values = np.array([0.002, 0.004, 0.006, 0.02, 0.05])
    results = load_results(_table(tmp_path / "results.csv", {"only": values}))
    rows = {row["touch"]: row for row in summary_rows(results)}
    assert set(rows) == {5, 10, 15}
    adi = values * 3 / 10 * 1e3
    q1, med, q3 = np.percentile(adi, [25, 50, 75])
    assert rows[10]["adi_m_median"] == pytest.approx(med)
    assert rows[10]["adi_m_iqr"] == pytest.approx(q3 - q1)
    # Success needs rotation < 5 deg (200 * value) and position < 5 mm (value < 0.01): 3 of 5.
    assert rows[10]["success"] == pytest.approx(3 / 5)


def test_bad_results_files(tmp_path: Path) -> None:
    from activetouch import InputError

    with pytest.raises(InputError, match="no results file"):
        load_results(tmp_path)
    (tmp_path / "results.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="it lacks add_m"):
        load_results(tmp_path)


def test_wilson_interval_is_scipys(rng: np.random.Generator) -> None:
    from scipy.stats import binomtest

    from activetouch.report.statistics import wilson_interval

    cases = [(0, 1), (1, 1), (0, 30), (30, 30), (1, 2), (7, 300)]
    cases += [(int(k), int(n)) for n in rng.integers(1, 500, 40) for k in (0, rng.integers(0, n + 1), n)]
    for confidence in (0.8, 0.95, 0.99):
        for k, n in cases:
            ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
            rate, lo, hi = wilson_interval(k, n, confidence)
            assert rate == k / n
            assert lo == pytest.approx(ci.low, abs=1e-13) and hi == pytest.approx(ci.high, abs=1e-13)


def test_wilson_interval_matches_a_hand_computation() -> None:
    from activetouch.report.statistics import wilson_interval

    # Wilson score interval for 5 of 10 at 95 %: 0.5 ± 1.96 sqrt(0.025 + 0.96 / 400) / (1 + 0.384)
    z = 1.959963984540054
    n, p = 10, 0.5
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    rate, lo, hi = wilson_interval(5, 10)
    assert rate == 0.5 and lo == pytest.approx(centre - half, abs=1e-9) and hi == pytest.approx(centre + half)
    assert wilson_interval(0, 20)[1] == 0.0 and wilson_interval(0, 20)[2] > 0.1
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_bootstrap_median_interval_matches_the_asymptotic_width() -> None:
    from activetouch.report.statistics import median_interval

    values = np.random.default_rng(3).normal(size=2000)
    median, lo, hi = median_interval(values)
    # Asymptotic s.e. of a normal median: sqrt(pi / 2) / sqrt(n).
    half = 1.959964 * math.sqrt(math.pi / 2) / math.sqrt(2000)
    assert lo < median < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.25)
    assert median_interval(np.full(5, 2.0)) == (2.0, 2.0, 2.0)


def test_the_summary_opens_with_its_answer(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    base = rng.uniform(0.01, 0.03, 10)
    _table(tmp_path / "results.csv", {"bad": base, "good": base * 0.5, "same": base.copy()})
    write_report(tmp_path)
    summary = (tmp_path / "summary.md").read_text()
    answer = summary.split("## Answer")[1].split("##")[0]
    assert summary.index("## Answer") < summary.index("## Errors and success")
    # Rotation error is 200 * value: the median of 'good' at the last summary touch count (15).
    median = float(np.median(2.0 * base * 0.5 * 100))
    assert f"**Lowest median rotation error at 15 touches: tiqf with good**, {median:.2f} deg" in answer
    assert "By success" not in answer  # good also succeeds most often
    # Against the runner-up (bad and same tie; the first in sweep order), all 10 runs better.
    assert "Against the runner-up policy bad (tiqf)" in answer and "significant." in answer
    assert 3 <= len([line for line in answer.splitlines() if line.startswith("- ")]) <= 5
    # The policy matrix: row minus column, bold where significant.
    assert "| good | **" in summary and "| row − column | bad | good | same |" in summary


def test_the_answer_says_when_the_lowest_median_is_not_the_most_successful(tmp_path: Path) -> None:
    # narrow: every rotation 2.4 deg but every position 20 mm (no success); wide: half the
    # runs at 1 deg and 4 mm (successes), half at 8 deg (a higher median).
    wide = np.array([0.005] * 5 + [0.04] * 5)
    _table(tmp_path / "results.csv", {"narrow": np.full(10, 0.012), "wide": wide})
    write_report(tmp_path)
    answer = (tmp_path / "summary.md").read_text().split("## Answer")[1].split("##")[0]
    assert "**Lowest median rotation error at 15 touches: tiqf with narrow**" in answer
    assert "success 0 of 10" in answer and "- By success, tiqf with wide did better: 5 of 10." in answer


@pytest.mark.parametrize(("comparisons", "runs"), [(1, 6), (3, 7), (15, 10), (21, 10)])
def test_runs_for_significance_matches_the_exact_wilcoxon_floor(comparisons: int, runs: int) -> None:
    from activetouch.report.statistics import runs_for_significance

    # The smallest two-sided exact p over n runs is 2 / 2**n; Holm's first bar is 0.05 / m.
    assert runs_for_significance(comparisons) == runs
    assert 2 / 2**runs < 0.05 / comparisons <= 2 / 2 ** (runs - 1)


def test_calibration_against_a_hand_computation() -> None:
    from activetouch.report.statistics import calibration

    conf = np.array([0.05, 0.15, 0.95, 0.92, 0.91, 0.55, 0.99, 0.3])
    ok = np.array([False, False, True, True, False, True, True, False])
    rot = np.array([40.0, 12.0, 1.0, 2.0, 6.0, 3.0, 0.5, 8.0])
    cal = calibration(conf, ok, rot, np.arange(8.0))
    # confidence >= 0.9: four estimates, three succeeded; two are more than 10 deg off, neither
    # confident; four successes, three of them confident.
    assert (cal.confident, cal.precision) == (4, 0.75)
    assert (cal.failures, cal.failure_recall) == (2, 1.0)
    assert (cal.successes, cal.coverage) == (4, 0.75)
    assert cal.brier == pytest.approx(np.mean((conf - ok) ** 2))
    assert cal.brier_constant == pytest.approx(np.mean((0.5 - ok) ** 2))
    # Deciles: 0.0-0.1, 0.1-0.2, 0.3-0.4, 0.5-0.6, 0.9-1.0 (four estimates, three successes).
    assert [(b[0], b[2]) for b in cal.bins] == [(0.0, 1), (0.1, 1), (0.3, 1), (0.5, 1), (0.9, 4)]
    assert cal.bins[-1][3] == pytest.approx(np.mean([0.95, 0.92, 0.91, 0.99])) and cal.bins[-1][4] == 0.75
    assert cal.nees_median == 3.5


def test_the_summary_reports_the_calibration_of_the_confidence(tmp_path: Path) -> None:
    # Ten runs of one policy at 10, 15 and 30 touches: the confidence is 0.95 on the four
    # successes and 0.2 on six failures, one of them 20 deg off.
    path = tmp_path / "results.csv"
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for run in range(10):
            good = run < 4
            for touch in (10, 15, 30):
                row = dict.fromkeys(COLUMNS, "")
                rotation = 1.0 if good else (20.0 if run == 9 else 7.0)
                row.update(
                    object="synthetic",
                    estimator="hypotheses",
                    policy="dopt",
                    run=run,
                    seed=0,
                    touch=touch,
                    position_error_m=0.001 if good else 0.02,
                    rotation_error_deg=rotation,
                    add_m=0.01,
                    adi_m=0.01,
                    decision_time_s=0.0,
                    missed_rays=0,
                    fallback="false",
                    residual_m=0.001,
                    iterations=10,
                    converged="false",
                    nees=float(run),
                    ambiguous="false",
                    belief="6d",
                    crb_rotation_deg=1.0,
                    crb_position_m=0.001,
                    confidence=0.95 if good else 0.2,
                    modes=1,
                )
                writer.writerow([row[c] for c in COLUMNS])
    write_report(tmp_path)
    summary = (tmp_path / "summary.md").read_text()
    brier = np.mean([0.05**2] * 4 + [0.2**2] * 6)
    assert (
        f"| all | dopt | 30 | 10 | 100% of 4 | 100% of 1 | 100% of 4 | {brier:.3f} (0.240) | 4.50 |"
        in summary
    )
    assert "| dopt | 30 | 0.9-1.0 | 4 | 0.95 | 1.00 | -0.05 |" in summary
    # Ten estimates cannot judge a calibration, and the answer says so beside the Brier scores.
    answer = summary.split("## Answer")[1].split("##")[0]
    assert f"10 estimates are too few to judge its calibration (Brier {brier:.3f} against 0.240" in answer
    assert (tmp_path / "reliability.png").is_file()
    # The stop: the four runs at 0.95 stop at their first row, all successes; Wilson's
    # interval of 4 of 4 by hand: centre (1 + z²/8) / (1 + z²/4), half-width
    # z / (1 + z²/4) sqrt(z²/64), z = 1.96: 0.510 to 1. None reaches 0.99.
    assert "## Stop rule" in summary
    assert (
        "| synthetic | hypotheses | dopt | 0.9 | 4 of 10 | 10 (10–10) | 4 of 4, 100% (51%–100%) | 0 | 0 |"
        in summary
    )
    assert "| synthetic | hypotheses | dopt | 0.99 | 0 of 10 | – | – | 0 | 0 |" in summary


def test_a_report_drawn_in_two_processes_is_the_serial_one(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    base = rng.uniform(0.01, 0.03, 8)
    for name in ("serial", "parallel"):
        (tmp_path / name).mkdir()
        _table(tmp_path / name / "results.csv", {"dopt": base * 0.6, "random": base})
    serial = write_report(tmp_path / "serial")
    parallel = write_report(tmp_path / "parallel", workers=2)
    assert [p.name for p in serial] == [p.name for p in parallel]
    # Five figures as PNG and PDF (no reliability figure without confidences), the summary, the page.
    assert len(serial) == 5 * 2 + 2 and [p.name for p in serial[-2:]] == ["summary.md", "report.html"]
    for a, b in zip(serial, parallel, strict=True):
        if a.suffix != ".pdf":  # a PDF carries its creation time
            assert a.read_bytes() == b.read_bytes(), a.name


def test_the_statistics_need_no_figures() -> None:
    # The numbers of the report are pure functions: importing them draws nothing and loads no plotting.
    import subprocess
    import sys

    code = (
        "import sys; import activetouch.report.statistics, activetouch.report.summary; "
        "sys.exit('matplotlib' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_the_efficient_ratio_of_error_to_floor() -> None:
    from scipy.stats import chi2

    from activetouch.report.statistics import EFFICIENT_MEDIAN_RATIO, EFFICIENT_MEDIAN_RATIO_1D, rms_ratio

    # Closed forms: the median of chi_3 / sqrt(3), and of |z|.
    assert pytest.approx(np.sqrt(chi2.ppf(0.5, 3) / 3), abs=1e-4) == EFFICIENT_MEDIAN_RATIO
    assert pytest.approx(np.sqrt(chi2.ppf(0.5, 1)), abs=1e-4) == EFFICIENT_MEDIAN_RATIO_1D
    # An efficient estimator, simulated: Gaussian rotation errors whose covariance is the bound.
    rng = np.random.default_rng(0)
    sigma = rng.uniform(0.5, 2.0, size=(20000, 1))
    errors = np.linalg.norm(sigma * rng.normal(size=(20000, 3)), axis=1)
    floors = np.sqrt(3.0) * sigma[:, 0]
    assert np.median(errors / floors) == pytest.approx(EFFICIENT_MEDIAN_RATIO, abs=0.01)
    assert rms_ratio(errors, floors) == pytest.approx(1.0, abs=0.02)
    assert np.mean(errors / floors < 0.5) == pytest.approx(chi2.cdf(0.75, 3), abs=0.01)
    # An estimator twice as far off is twice the ratio.
    assert rms_ratio(2 * errors, floors) == pytest.approx(2 * rms_ratio(errors, floors))


def test_the_summary_names_a_mesh_by_its_whole_sha256(tmp_path: Path) -> None:
    import json

    _table(tmp_path / "results.csv", {"a": np.full(4, 0.01), "b": np.full(4, 0.02)})
    digest = "0123456789abcdef" * 4
    meshes = {"part": {"mesh": "/data/part.stl", "faces": 12, "sha256": digest}}
    (tmp_path / "config.json").write_text(json.dumps({"meshes": meshes}))
    write_report(tmp_path)
    assert f"sha256 `{digest}`" in (tmp_path / "summary.md").read_text()
