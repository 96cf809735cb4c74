"""A sweep's configuration: the stop thresholds, and what a folder lets resume."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

import activetouch as at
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


def test_the_options_are_typed_groups_with_a_sessions_names() -> None:
    config = dataclasses.replace(
        SMALL,
        hypotheses_options={"keep": 32},
        tiqf_options={"max_iterations": 50},
        planner_options={"alpha": 0.5, "max_incidence_deg": 70},
    )
    assert (
        isinstance(config.hypotheses_options, at.HypothesesOptions) and config.hypotheses_options.keep == 32
    )
    assert isinstance(config.tiqf_options, at.TIQFOptions) and config.tiqf_options.max_iterations == 50
    assert config.planner_options == at.PlannerOptions.build(alpha=0.5, max_incidence_deg=70)
    # The session contract takes the same three groups under the same names.
    names = {f.name for f in dataclasses.fields(ExperimentConfig)}
    assert {"tiqf_options", "hypotheses_options", "planner_options"} <= names
    assert {"tiqf_options", "hypotheses_options", "planner_options"} <= set(
        at.SessionSpec.__dataclass_fields__
    )
    # config.json holds them in full, as JSON gives them back: a resumed sweep compares equal.
    data = config.to_dict()
    assert json.loads(json.dumps(data)) == data
    assert data["planner_options"]["sampler"]["max_incidence_deg"] == 70
    assert data["hypotheses_options"]["keep"] == 32
    with pytest.raises(InputError, match="probe_radius is not a hypotheses option"):
        dataclasses.replace(SMALL, hypotheses_options={"probe_radius": 0.005})
    with pytest.raises(InputError, match="unknown hypotheses option"):
        dataclasses.replace(SMALL, hypotheses_options={"kep": 32})
    with pytest.raises(InputError, match="planner_options must be a PlannerOptions"):
        dataclasses.replace(SMALL, planner_options=3)


def test_the_sweep_flags_fill_the_same_options() -> None:
    from activetouch.cli import build_parser
    from activetouch.cli.sweep import sweep_config

    parser = build_parser()
    args = parser.parse_args(
        [
            "reproduce",
            "--hypotheses-option",
            "keep=32",
            "--planner-option",
            "mode_candidates=40",
            "--planner-option",
            "workspace=[[-1, -1, -1], [1, 1, 1]]",
            "--alpha",
            "0.5",
            "--outlier-rate",
            "0",
        ]
    )
    config = sweep_config(args)
    assert config.hypotheses_options == at.HypothesesOptions(keep=32, outlier_rate=0.0)
    assert config.planner_options == at.PlannerOptions.build(
        mode_candidates=40, alpha=0.5, workspace=((-1, -1, -1), (1, 1, 1))
    )
    twice = parser.parse_args(["reproduce", "--planner-option", "alpha=0.4", "--alpha", "0.5"])
    with pytest.raises(InputError, match="alpha is given twice: by --alpha and --planner-option alpha="):
        sweep_config(twice)


def test_identify_refuses_the_option_flags_it_would_ignore(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from activetouch.cli import main

    argv = ["reproduce", "--identify", "--out", str(tmp_path / "ident"), "--planner-option", "alpha=0.5"]
    assert main([*argv, "--outlier-rate", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "leave out --planner-option, --outlier-rate" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "ident").exists()
