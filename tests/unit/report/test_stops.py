"""The stop rule read off a sweep's rows, against a plain loop over the same rows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from activetouch.experiment.storage import csv_block
from activetouch.report.results import load_results
from activetouch.report.rows import COLUMNS
from activetouch.report.statistics import wilson_interval
from activetouch.report.stops import WRONG_DEG, run_stops, stop_rows


def _rows(seed: int) -> list[dict]:
    """Random runs of two objects and two policies, touches 3..12 in shuffled order."""
    rng = np.random.default_rng(seed)
    rows = []
    for obj in ("a", "b"):
        for policy in ("dopt", "mi"):
            for run in range(12):
                touches = rng.permutation(np.arange(3, 13))
                for touch in touches:
                    row = dict.fromkeys(COLUMNS, "")
                    row.update(
                        object=obj,
                        estimator="hypotheses",
                        policy=policy,
                        run=run,
                        seed=0,
                        touch=int(touch),
                        rotation_error_deg=float(rng.choice([1.0, 7.0, 30.0], p=[0.7, 0.15, 0.15])),
                        position_error_m=float(rng.choice([0.001, 0.008], p=[0.85, 0.15])),
                        confidence=float(rng.uniform(0.5, 1.0)),
                    )
                    for name in ("add_m", "adi_m", "decision_time_s", "crb_rotation_deg", "crb_position_m"):
                        row[name] = 0.0
                    rows.append(row)
    return rows


def _plain(rows: list[dict], c: float) -> dict[tuple, tuple]:
    """(object, policy, run) -> (stop touch or None, success there, ever confident and > 10°)."""
    out: dict[tuple, tuple] = {}
    runs = {(r["object"], r["policy"], r["run"]) for r in rows}
    for key in runs:
        mine = sorted(
            (r for r in rows if (r["object"], r["policy"], r["run"]) == key), key=lambda r: r["touch"]
        )
        sure = [r for r in mine if r["confidence"] >= c]
        ever = any(r["rotation_error_deg"] > WRONG_DEG for r in sure)
        if not sure:
            out[key] = (None, False, ever)
        else:
            first = sure[0]
            ok = first["rotation_error_deg"] < 5.0 and first["position_error_m"] < 0.005
            out[key] = (first["touch"], ok, ever)
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_run_stops_agree_with_a_plain_loop(tmp_path: Path, seed: int) -> None:
    rows = _rows(seed)
    (tmp_path / "results.csv").write_text(csv_block(rows, header=True))
    results = load_results(tmp_path)
    for c in (0.9, 0.99):
        plain = _plain(rows, c)
        stops = [s for s in run_stops(results, (c,))]
        assert len(stops) == len(plain)
        for s in stops:
            assert (s.touch, s.success, s.ever_wrong) == plain[(s.object, s.policy, s.run)]


def test_stop_rows_count_and_interval_the_stopped_runs(tmp_path: Path) -> None:
    rows = _rows(2)
    (tmp_path / "results.csv").write_text(csv_block(rows, header=True))
    results = load_results(tmp_path)
    summaries = {(s.object, s.policy, s.threshold): s for s in stop_rows(results, (0.95,))}
    assert set(summaries) == {(o, p, 0.95) for o in ("a", "b", "all") for p in ("dopt", "mi")}
    plain = _plain(rows, 0.95)
    for (obj, policy, _), s in summaries.items():
        mine = [v for k, v in plain.items() if k[1] == policy and obj in ("all", k[0])]
        stopped = [v for v in mine if v[0] is not None]
        wins = sum(v[1] for v in stopped)
        assert (s.runs, s.stopped, s.successes) == (len(mine), len(stopped), wins)
        assert s.success_interval == wilson_interval(wins, len(stopped))
        assert s.touches[0] == pytest.approx(float(np.median([v[0] for v in stopped])))
        assert s.ever_wrong == sum(v[2] for v in mine)
        assert s.calibrated is (s.success_interval[2] >= 0.95)
    assert not math.isnan(summaries[("all", "mi", 0.95)].stopped_share)
