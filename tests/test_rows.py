"""The same seed gives the same rows as before: short episodes against rows saved in tests/data/rows.

The files were written by the code before the update's overheads were cut (commit
c662dbe with its change to the first touches undone), with the configurations
below; an optimisation that changes a single bit of any column but the wall-clock
``decision_time_s`` fails here. A change of method must
regenerate them and say so.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

import activetouch as at
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import run_episode
from activetouch.experiment.storage import csv_block

ROWS = Path(__file__).parent / "data" / "rows"
CONFIGS = {
    "local": (
        ExperimentConfig(
            object="potato", runs=1, touches=8, policies=("dopt", "mi"), estimators=("hypotheses",)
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
        ),
        "hypotheses",
    ),
}


def _rows(text: str) -> list[dict[str, str]]:
    rows = list(csv.DictReader(io.StringIO(text)))
    for row in rows:
        row.pop("decision_time_s")
    return rows


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_same_seed_gives_the_rows_saved_before(potato: at.ObjectModel, name: str) -> None:
    config, estimator = CONFIGS[name]
    rows = [r for policy in config.policies for r in run_episode(potato, config, policy, 0, estimator)]
    saved = _rows((ROWS / f"{name}.csv").read_text())
    assert len(saved) > 3
    assert _rows(csv_block(rows, header=True)) == saved
