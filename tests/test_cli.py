from __future__ import annotations

import json

import pytest

from activetouch.cli import main


def test_bench_json_schema(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--object", "potato", "--candidates", "10,30", "--repetitions", "3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["object"] == "potato" and report["repetitions"] == 3
    assert set(report["results"]) == {"10", "30"}
    for row in report["results"].values():
        for key in (
            "median_s",
            "sampling_median_s",
            "raycast_median_s",
            "lookahead_median_s",
            "scoring_median_s",
        ):
            assert row[key] > 0
        assert row["loop_median_s"] > 0 and row["loop_repetitions"] >= 3
        assert row["median_s"] >= row["lookahead_median_s"] + row["scoring_median_s"]


def test_bench_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--object", "crystal", "--candidates", "5", "--repetitions", "2"]) == 0
    out = capsys.readouterr().out
    assert "| 5 |" in out and "python loop" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench", "--candidates", "ten"], "expected comma-separated integers"),
        (["bench", "--object", "no-such-object"], "neither a known object"),
        (
            ["bench", "--object", "potato", "--criterion", "entropy", "--repetitions", "1"],
            "unknown criterion",
        ),
    ],
)
def test_bench_bad_input(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        code = main(argv)
        raise SystemExit(code)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bench_mi_against_dopt_in_the_same_run(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "--object", "potato", "--criterion", "mi", "--candidates", "20", "--repetitions", "2"]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    row = report["results"]["20"]
    assert row["ratio"] == pytest.approx(row["mi_median_s"] / row["dopt_median_s"])
    assert report["modes"] >= 1
