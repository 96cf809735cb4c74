"""The same seed gives the same rows as before: short episodes against rows saved in tests/data/rows.

An optimisation that changes a single bit of any column but the wall-clock
``decision_time_s`` fails here; a change of method must regenerate the rows it
changes and say so. ``tiqf.csv`` was written by the code before the update's
overheads were cut (commit c662dbe with its change to the first touches undone);
``local.csv`` and ``global.csv`` were regenerated when the bank's refinement began
to settle hypotheses (``HypothesesOptions.patience``), the only change of method
since; with ``patience=0`` the code gives the earlier rows (``*_unsettled.csv``) bit for bit.
In version 0.2.0 the ``ambiguous`` column changed meaning on purpose (other modes weigh
more than 0.1, where it was "confidence below 0.9", which contradicted a single mode):
only that column was rewritten in these files, every other column is as it was.
On a machine without AVX-512 the same code gives other last bits, and the rows drift
apart; ``tests/data/avx2/rows`` holds the same files written there (``helpers.saved_data``).
"""

from __future__ import annotations

import csv
import dataclasses
import io

import pytest

import activetouch as at
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import run_episode
from activetouch.experiment.storage import csv_block
from tests.helpers import saved_data

ROWS = saved_data("rows")
#: The options that came after the rows were saved, off: the outlier model (0.4.0 turned it
#: on), the twins and mi's candidates at every mode (0.5.0), the objective's test, the
#: renewed search and the soft miss (0.7.0), the slice check (0.10.0).
OFF = {
    "outlier_rate": 0.0,
    "max_twins": 0,
    "objective_test": False,
    "recheck_draws": 0,
    "soft_miss": False,
    "slice_search": False,
    "slice_confidence": False,
}
PLANNER_OFF = {"mode_candidates": 0}
CONFIGS = {
    "local": (
        ExperimentConfig(
            object="potato",
            runs=1,
            touches=8,
            policies=("dopt", "mi"),
            estimators=("hypotheses",),
            hypotheses_options=OFF,
            planner_options=PLANNER_OFF,
        ),
        "hypotheses",
    ),
    "tiqf": (
        ExperimentConfig(object="potato", runs=1, touches=8, policies=("kl", "random"), estimators=("tiqf",)),
        "tiqf",
    ),
    "global": (
        ExperimentConfig(
            object="potato",
            runs=1,
            touches=9,
            random_touches=5,
            init_rotation_deg=180.0,
            policies=("mi",),
            estimators=("hypotheses",),
            hypotheses_options=OFF,
            planner_options=PLANNER_OFF,
        ),
        "hypotheses",
    ),
}


#: Columns added after the rows were saved, and their values with the new options off.
ADDED = {"false_contacts": "0", "outliers": ("0", ""), "outliers_caught": ("0", "")}


def _rows(text: str) -> list[dict[str, str]]:
    rows = list(csv.DictReader(io.StringIO(text)))
    for row in rows:
        row.pop("decision_time_s")
        for name, off in ADDED.items():
            if name in row:
                assert row.pop(name) in off, f"{name} is not off"
    return rows


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_same_seed_gives_the_rows_saved_before(potato: at.ObjectModel, name: str) -> None:
    config, estimator = CONFIGS[name]
    rows = [r for policy in config.policies for r in run_episode(potato, config, policy, 0, estimator)]
    saved = _rows((ROWS / f"{name}.csv").read_text())
    assert len(saved) > 3
    assert _rows(csv_block(rows, header=True)) == saved


@pytest.mark.parametrize("name", ["local", "global"])
def test_without_settling_the_rows_are_those_before_it(potato: at.ObjectModel, name: str) -> None:
    # Settling hypotheses is the one change of method since the first rows were saved.
    config, estimator = CONFIGS[name]
    config = dataclasses.replace(config, hypotheses_options={**OFF, "patience": 0})
    rows = [r for policy in config.policies for r in run_episode(potato, config, policy, 0, estimator)]
    saved = _rows((ROWS / f"{name}_unsettled.csv").read_text())
    assert _rows(csv_block(rows, header=True)) == saved


def test_settling_changes_the_saved_rows() -> None:
    # The two tests above compare different rows: settling changed at least one episode
    # (on the AVX2 arithmetic the global one settles to the same rows).
    assert any(
        _rows((ROWS / f"{name}_unsettled.csv").read_text()) != _rows((ROWS / f"{name}.csv").read_text())
        for name in ("local", "global")
    )
