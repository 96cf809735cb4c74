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
        # Each phase is part of its decision, so its median cannot exceed the decisions' median
        # (the sum of the medians can: a median is not additive).
        for key in ("sampling", "raycast", "lookahead", "scoring", "hits"):
            assert row[f"{key}_median_s"] <= row["median_s"]


def test_bench_dense(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["bench", "--object", "potato", "--dense", "5,40", "--repetitions", "1", "--probe-radius", "0.004"]
    assert main([*args, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["results"]) == {"5", "40"} and report["probe_radius"] == 0.004
    assert all(row["worst_s"] >= row["median_s"] > 0 for row in report["results"].values())
    assert main(args) == 0
    assert "| 40 |" in capsys.readouterr().out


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


def test_ray_accounting_counts_the_rays_and_the_bare_cast_agrees(capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np

    import activetouch as at
    from activetouch.cli.latency import BareEmbree, RayRecorder

    model = at.ObjectModel.load("potato")
    rng = np.random.default_rng(0)
    origins = rng.uniform(-0.1, 0.1, (200, 3)) + np.array([0.0, 0.0, 0.3])
    directions = rng.normal(size=(200, 3)) * [0.2, 0.2, 1.0] - [0.0, 0.0, 3.0]
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    pose = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.01, 0.0, 0.02])
    with RayRecorder(model) as recorder:
        hits = model.cast(origins, directions, pose)
        model.first_triangles(origins[:50], directions[:50])
    assert recorder.rays("cast") == 200 and recorder.rays("first_triangles") == 50 and recorder.rays() == 250
    assert "cast" not in vars(model)  # the model's own methods are back
    # The bare scene and the model's caster agree on the recorded (object-frame) rays.
    ((local_o, local_d),) = recorder.batches["cast"]
    bare = BareEmbree(model).first_triangles(local_o, local_d)
    assert np.mean(bare == hits.triangles) > 0.99 and np.count_nonzero(hits.hit) > 20
    # The benches report them.
    argv = [
        "bench",
        "--object",
        "potato",
        "--estimator",
        "hypotheses",
        "--contacts",
        "6",
        "--repetitions",
        "2",
    ]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["rays_per_update"] > 0 and report["bare_embree_median_s"] > 0
    assert report["bare_ratio"] == pytest.approx(
        report["hypotheses_median_s"] / report["bare_embree_median_s"]
    )
    argv = ["bench", "--object", "potato", "--criterion", "dopt", "--candidates", "50", "--repetitions", "2"]
    assert main([*argv, "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["results"]["50"]
    assert row["raycast_rays"] >= 50 and row["raycast_bare_s"] > 0
