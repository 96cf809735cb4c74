"""A sweep's configuration: the stop thresholds, and what a folder lets resume."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from activetouch.errors import ActiveTouchError, InputError
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.sweep import run_experiment

SMALL = ExperimentConfig(
    object="potato", runs=1, touches=3, estimators=("hypotheses",), policies=("random",), noise=0.002
)


def test_stop_thresholds_are_checked_sorted_and_saved() -> None:
    config = dataclasses.replace(SMALL, stop_at=(0.99, 0.9, 0.9))
    assert config.stop_at == (0.9, 0.99) and config.to_dict()["stop_at"] == [0.9, 0.99]
    for bad in ((), (0.0,), (1.5,), ("high",)):
        with pytest.raises(InputError, match="stop_at"):
            dataclasses.replace(SMALL, stop_at=bad)


def test_a_missing_mesh_leaves_no_folder_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ACTIVETOUCH_DATA_DIR", str(tmp_path / "nowhere"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(ActiveTouchError):
        run_experiment(dataclasses.replace(SMALL, object="spot"), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_sweep_resumes_with_other_stops_but_not_across_releases(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_experiment(SMALL, out, progress=False, replay=False)
    # The stops change the report, not the rows: the finished sweep resumes with nothing to do.
    report = run_experiment(dataclasses.replace(SMALL, stop_at=(0.5,)), out, resume=True, progress=False)
    assert report.episodes == 0
    saved = json.loads((out / "config.json").read_text())
    saved["versions"]["activetouch"] = "0.6.1"
    (out / "config.json").write_text(json.dumps(saved))
    with pytest.raises(InputError, match=r"ran with activetouch 0\.6\.1"):
        run_experiment(SMALL, out, resume=True, progress=False)
