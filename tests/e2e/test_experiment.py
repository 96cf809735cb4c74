"""The simulated experiment: files, schema, pairing, determinism across backends, resume."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import run_episode
from activetouch.experiment.sweep import run_experiment
from activetouch.report.results import load_results
from activetouch.report.rows import COLUMNS, read_rows
from activetouch.report.statistics import agreement, quartile_series
from activetouch.report.writer import write_report


def _rows(folder: Path) -> list[tuple[str, ...]]:
    """The rows without decision_time_s, the one column that is wall-clock time."""
    return [
        tuple(v for k, v in r.items() if k != "decision_time_s") for r in read_rows(folder / "results.csv")
    ]


SMALL = ExperimentConfig(object="potato", policies=("kl", "random"), runs=3, touches=8, candidates=30, seed=5)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory: pytest.TempPathFactory, potato: at.ObjectModel) -> Path:
    out = tmp_path_factory.mktemp("serial")
    run_experiment(SMALL, out, workers=1, model=potato, progress=False)
    return out


def test_files_and_schema(serial_run: Path) -> None:
    rows = read_rows(serial_run / "results.csv")
    assert len(rows) == 2 * 2 * 3 * (8 - 2)
    assert tuple(rows[0]) == COLUMNS
    assert {(r["estimator"], r["policy"], int(r["run"])) for r in rows} == {
        (e, p, r) for e in ("tiqf", "hypotheses") for p in ("kl", "random") for r in range(3)
    }
    for row in rows:
        if row["estimator"] == "tiqf":
            assert row["nees"] == row["ambiguous"] == "" and row["belief"] == "tiqf"
        else:
            assert float(row["nees"]) >= 0 and row["ambiguous"] in ("true", "false") and row["belief"] == "6d"
        assert float(row["crb_rotation_deg"]) > 0 and float(row["crb_position_m"]) > 0
    for row in rows:
        assert (
            float(row["adi_m"]) >= 0 and float(row["position_error_m"]) >= 0 and int(row["missed_rays"]) >= 0
        )
        assert row["converged"] in ("true", "false") and row["object"] == "potato"
    config = json.loads((serial_run / "config.json").read_text())
    assert config["config"]["runs"] == 3 and config["config"]["policies"] == ["kl", "random"]
    assert config["versions"]["numpy"] == np.__version__ and "activetouch" in config["versions"]


def test_seeds_are_paired(serial_run: Path) -> None:
    rows = read_rows(serial_run / "results.csv")
    for estimator in ("tiqf", "hypotheses"):
        for run in range(3):
            mine = [r for r in rows if int(r["run"]) == run and r["estimator"] == estimator]
            first = [r for r in mine if r["touch"] == "3"]
            assert len(first) == 2
            assert (
                first[0]["adi_m"] == first[1]["adi_m"]
                and first[0]["rotation_error_deg"] == first[1]["rotation_error_deg"]
            )
            later = [r for r in mine if r["touch"] == "8"]
            assert later[0]["adi_m"] != later[1]["adi_m"]


def test_errors_shrink_with_touches(potato: at.ObjectModel) -> None:
    config = ExperimentConfig(
        object="potato",
        policies=("kl",),
        runs=6,
        touches=15,
        candidates=50,
        noise=0.002,
        init_rotation_deg=15,
        init_translation_m=0.02,
        seed=1,
    )
    first, last = [], []
    for run in range(config.runs):
        rows = run_episode(potato, config, "kl", run)
        first.append(rows[0]["adi_m"])
        last.append(rows[-1]["adi_m"])
        assert [r["touch"] for r in rows] == list(range(3, 16))
    assert np.median(last) < 0.5 * np.median(first)


def test_parallel_equals_serial(serial_run: Path, tmp_path: Path, potato: at.ObjectModel) -> None:
    run_experiment(SMALL, tmp_path, workers=2, model=potato, progress=False)
    assert _rows(tmp_path) == _rows(serial_run)


def test_refuses_to_mix_sweeps(serial_run: Path, tmp_path: Path, potato: at.ObjectModel) -> None:
    with pytest.raises(at.InputError, match="already holds results"):
        run_experiment(SMALL, serial_run, model=potato)
    copy = tmp_path / "copy"
    shutil.copytree(serial_run, copy)
    other = ExperimentConfig(**{**SMALL.to_dict(), "policies": ("kl", "random"), "noise": 0.001})
    with pytest.raises(at.InputError, match=r"different noise \(noise=0\.005\)"):
        run_experiment(other, copy, resume=True, model=potato)
    with pytest.raises(at.InputError, match="nothing to resume"):
        run_experiment(SMALL, tmp_path / "empty", resume=True, model=potato)


def test_resume_drops_unfinished_rows(serial_run: Path, tmp_path: Path, potato: at.ObjectModel) -> None:
    out = tmp_path / "crashed"
    shutil.copytree(serial_run, out)
    ledger = (out / "episodes.jsonl").read_text().splitlines()
    # As if the sweep died after 2 episodes, in the middle of writing the third's rows.
    (out / "episodes.jsonl").write_text("\n".join(ledger[:2]) + "\n")
    text = (out / "results.csv").read_text()
    (out / "results.csv").write_text(text[: len(text) - 40])
    report = run_experiment(SMALL, out, resume=True, model=potato, progress=False)
    assert report.skipped == 2 and report.episodes == 10
    assert _rows(out) == _rows(serial_run)


@pytest.mark.slow
def test_ctrl_c_then_resume_gives_the_same_rows(
    serial_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from activetouch.cli import main
    from activetouch.experiment import sweep

    out = tmp_path / "interrupted"
    argv = ["reproduce", "--object", "potato", "--policies", "kl,random", "--runs", "3", "--touches", "8"]
    argv += ["--candidates", "30", "--seed", "5", "--workers", "1", "--out", str(out)]
    ledger = out / "episodes.jsonl"
    write = sweep.append_text

    def append_then_ctrl_c(path: Path, text: str) -> None:
        # A real SIGINT, sent when the second episode is on record: the same moment on any machine.
        write(path, text)
        if path == ledger and len(ledger.read_text().splitlines()) == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(sweep, "append_text", append_then_ctrl_c)
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "--resume" in err and "Traceback" not in err
    # The episode in flight when the signal came is not saved; the two before it are.
    assert len(ledger.read_text().splitlines()) == 2
    monkeypatch.setattr(sweep, "append_text", write)
    assert main([*argv, "--resume"]) == 0
    assert "(2 resumed)" in capsys.readouterr().out
    assert _rows(out) == _rows(serial_run)
    assert (out / "summary.md").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def dask_cluster() -> Iterator[str]:
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip(f"the dask command is not installed next to {sys.executable}")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = [
        subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
    ]
    try:
        from distributed import Client

        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        str(dask),
                        "worker",
                        address,
                        "--nworkers",
                        "1",
                        "--nthreads",
                        "1",
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                )
            )
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


@pytest.mark.slow
def test_dask_cluster_equals_serial(
    serial_run: Path, tmp_path: Path, potato: at.ObjectModel, dask_cluster: str
) -> None:
    report = run_experiment(SMALL, tmp_path, scheduler=dask_cluster, model=potato, progress=False)
    assert report.backend.startswith("dask") and report.episodes == 12
    assert _rows(tmp_path) == _rows(serial_run)


def test_report_files(serial_run: Path) -> None:
    paths = write_report(serial_run)
    names = {p.name for p in paths}
    for stem in ("fig1_errors", "fig2_adi_boxes", "success_rate"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    import matplotlib.image

    for path in paths:
        if path.suffix == ".png":
            image = matplotlib.image.imread(path)
            assert image.shape[0] > 300 and image.shape[1] > 300 and image.std() > 0.01  # not blank
    # The drawn medians and quartiles are those of the rows, computed here independently.
    rows = read_rows(serial_run / "results.csv")
    results = load_results(serial_run)
    series = quartile_series(results, "rotation_error_deg", "kl", "hypotheses")
    for k, touch in enumerate(results.touches):
        values = sorted(
            float(r["rotation_error_deg"])
            for r in rows
            if r["policy"] == "kl" and r["estimator"] == "hypotheses" and int(r["touch"]) == touch
        )
        assert len(values) == 3 and series[1, k] == values[1]  # the median of three runs
        assert series[0, k] == pytest.approx((values[0] + values[1]) / 2)  # linear interpolation
        assert series[2, k] == pytest.approx((values[1] + values[2]) / 2)
    summary = (serial_run / "summary.md").read_text()
    assert "| 5 | tiqf | kl |" in summary and "| 5 | hypotheses | kl |" in summary and "Wilcoxon" in summary
    # 8 touches: none of the calibration's touch counts (10, 15, 30), so no calibration section.
    assert "## Calibration of the hypotheses estimator" not in summary
    assert load_results(serial_run).policies == ("kl", "random")


def test_floor_falls_with_touches_and_equals_the_bound_of_the_rays(
    serial_run: Path, potato: at.ObjectModel
) -> None:
    rows = [r for r in read_rows(serial_run / "results.csv") if r["estimator"] == "tiqf" and r["run"] == "0"]
    floors = [float(r["crb_rotation_deg"]) for r in rows if r["policy"] == "random"]
    assert floors[-1] < floors[0]
    # Independently: replay run 0's first (shared) touches, then bound them with a Fisher
    # information from finite differences of the hit distances, not with cramer_rao.
    from activetouch.estimation.log import EvidenceLog
    from activetouch.experiment.episode import Stream, _stream, episode_poses
    from activetouch.planning.candidates import CandidateSampler
    from activetouch.sensors import SimulatedSensor, random_touch

    truth, initial = episode_poses(SMALL, 0)
    rng = _stream(SMALL, 0, Stream.FIRST_TOUCHES)
    sensor = SimulatedSensor(potato, truth, SMALL.noise, rng)
    sampler, log = CandidateSampler(potato, 1), EvidenceLog()
    prior = at.PosePrior.uniform(initial, np.radians(SMALL.init_rotation_deg), SMALL.init_translation_m)
    while len(log.contacts) < 3:
        random_touch(sensor, sampler, prior, rng, log)
    rays = log.rays
    normals = potato.face_normals[potato.intersect(rays[:, :3], rays[:, 3:], truth).triangles]
    assert np.all(np.abs(np.einsum("ij,ij->i", normals @ truth.rotation.T, rays[:, 3:])) > 0.3)  # no cap
    fisher = _finite_difference_fisher(potato, truth, rays, SMALL.noise, prior)
    cov = np.linalg.inv(fisher)
    floor = math.degrees(math.sqrt(np.trace(cov[:3, :3])))
    assert floor == pytest.approx(float(rows[0]["crb_rotation_deg"]), rel=1e-4)


def _finite_difference_fisher(
    model: at.ObjectModel, pose: at.Pose, rays: np.ndarray, noise: float, prior: at.PosePrior
) -> np.ndarray:
    """Fisher information (6, 6), centroid coordinates: hit distances and prior by central differences."""
    from activetouch.geometry import so3
    from activetouch.geometry.quaternion import quaternion_from_matrix

    u = pose.translation + pose.rotation @ model.centroid
    h = 1e-6

    def moved(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot = so3.exp(delta[:3]) @ pose.rotation
        posed = at.Pose(quaternion_from_matrix(rot), u + delta[3:] - rot @ model.centroid)
        distances = model.intersect(rays[:, :3], rays[:, 3:], posed).distances
        e = np.concatenate([so3.log(rot @ prior.pose.rotation.T), posed.translation - prior.pose.translation])
        return distances / noise, prior.whitening @ e

    jac_rays, jac_prior = np.empty((len(rays), 6)), np.empty((6, 6))
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        (plus_r, plus_p), (minus_r, minus_p) = moved(step), moved(-step)
        jac_rays[:, k] = (plus_r - minus_r) / (2 * h)
        jac_prior[:, k] = (plus_p - minus_p) / (2 * h)
    return jac_rays.T @ jac_rays + jac_prior.T @ jac_prior


def test_bad_config() -> None:
    with pytest.raises(at.InputError, match="runs must be an integer >= 1"):
        ExperimentConfig(runs=0)
    with pytest.raises(at.InputError, match="policies must not repeat"):
        ExperimentConfig(policies=("kl", "kl"))
    with pytest.raises(at.InputError, match="noise must be a non-negative number"):
        ExperimentConfig(noise=-1.0)
    with pytest.raises(at.InputError, match="unknown TIQF option"):
        ExperimentConfig(tiqf_options={"rh0": 1})


def test_scheduler_without_dask_names_the_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, potato: at.ObjectModel
) -> None:
    import builtins

    real_import = builtins.__import__

    def no_distributed(name: str, *args: object, **kwargs: object) -> object:
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_distributed)
    with pytest.raises(at.BackendError, match=r'pip install "activetouch\[dask\]"'):
        run_experiment(SMALL, tmp_path, scheduler="tcp://127.0.0.1:1", model=potato, progress=False)


MULTI = ExperimentConfig(
    objects=("potato", "crystal"),
    policies=("dopt", "random"),
    estimators=("tiqf", "hypotheses"),
    runs=2,
    touches=6,
    candidates=30,
    seed=5,
)


@pytest.fixture(scope="module")
def multi_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("multi")
    run_experiment(MULTI, out, workers=2, progress=False)
    return out


def test_multi_object_rows_equal_single_object_sweeps(multi_run: Path, tmp_path: Path) -> None:
    rows = _rows(multi_run)
    single: list[tuple[str, ...]] = []
    for name in MULTI.objects:
        config = ExperimentConfig(**{**MULTI.to_dict(), "objects": (), "object": name})
        run_experiment(config, tmp_path / name, workers=1, progress=False)
        single += _rows(tmp_path / name)
    assert rows == single
    assert {r[0] for r in rows} == {"potato", "crystal"}
    ledger = (multi_run / "episodes.jsonl").read_text().splitlines()
    assert len(ledger) == 2 * 2 * 2 * 2 and all('"object"' in line for line in ledger)


def test_multi_object_resume_after_a_crash(multi_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "crashed"
    shutil.copytree(multi_run, out)
    ledger = (out / "episodes.jsonl").read_text().splitlines()
    (out / "episodes.jsonl").write_text("\n".join(ledger[:5]) + "\n")  # died after 5 episodes
    text = (out / "results.csv").read_text()
    (out / "results.csv").write_text(text[: len(text) - 100])
    report = run_experiment(MULTI, out, resume=True, workers=2, progress=False)
    assert report.skipped == 5 and report.episodes == 11
    assert _rows(out) == _rows(multi_run)


def test_report_of_a_multi_object_sweep(multi_run: Path) -> None:
    paths = {p.name for p in write_report(multi_run)}
    assert {"success_by_object.png", "error_floor.png", "summary.md"} <= paths
    summary = (multi_run / "summary.md").read_text()
    assert "| all | 5 | hypotheses | dopt |" in summary and "| crystal | 5 | tiqf | random |" in summary
    results = load_results(multi_run)
    shares = agreement(results)
    same, total = shares["kl, renyi, bhattacharyya, dopt"]
    assert total == 2 * 2 * (6 - 3) * 2 and same >= 0.9 * total  # every 6-D decision, both policies
    ids, _ = results.select("dopt", 5, "rotation_error_deg", "hypotheses")
    assert len(ids) == 4 and len(set(ids)) == 4  # two runs on each of two objects, paired by (object, run)


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(c) for c in text]
    return found


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc to find worker processes")
def test_a_killed_worker_is_replaced_and_no_row_is_lost(multi_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    script = (
        "import sys; from activetouch.experiment import ExperimentConfig, run_experiment; "
        f"run_experiment(ExperimentConfig(**{MULTI.to_dict()!r}), sys.argv[1], workers=2, progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], stderr=subprocess.PIPE, text=True)
    ledger = out / "episodes.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not ledger.exists() or len(ledger.read_text().splitlines()) < 2):
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert workers, "no worker process found"
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "worker process died" in err
    assert _rows(out) == _rows(multi_run)
    keys = [json.loads(line) for line in ledger.read_text().splitlines()]
    assert len(keys) == len({(k["object"], k["estimator"], k["policy"], k["run"]) for k in keys}) == 16


@pytest.mark.slow
def test_dask_multi_object_equals_processes(multi_run: Path, tmp_path: Path, dask_cluster: str) -> None:
    report = run_experiment(MULTI, tmp_path, scheduler=dask_cluster, progress=False)
    assert report.backend.startswith("dask") and report.episodes == 16
    assert _rows(tmp_path) == _rows(multi_run)


def test_a_sweep_survives_episodes_that_cannot_go_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import trimesh

    from activetouch.cli import main
    from activetouch.experiment.episode import EpisodeError
    from activetouch.experiment.storage import csv_block

    # A needle 6 mm thick known only within ±0.15 m: random touches aimed at the prior
    # hit it about once in a thousand, so some runs give up.
    path = tmp_path / "needle.stl"
    trimesh.creation.box(extents=(0.006, 0.006, 0.05)).export(path)
    config = ExperimentConfig(
        object=str(path),
        runs=4,
        touches=4,
        policies=("random",),
        estimators=("tiqf",),
        init_translation_m=0.15,
    )
    model = at.ObjectModel.load(path)
    expected: dict[int, list[dict[str, object]] | None] = {}
    for run in range(config.runs):
        try:
            expected[run] = run_episode(model, config, "random", run, "tiqf")
        except EpisodeError:
            expected[run] = None
    failed = {run for run, rows in expected.items() if rows is None}
    assert failed and len(failed) < config.runs  # the case needs both kinds

    out = tmp_path / "sweep"
    report = run_experiment(config, out, workers=1, progress=False)
    assert {key[3] for key in report.failures} == failed
    rows = read_rows(out / "results.csv")
    for run in failed:
        (row,) = [r for r in rows if int(r["run"]) == run]
        assert row["touch"] == "0" and "random rays missed the object" in row["failure"]
        assert row["rotation_error_deg"] == ""
    # The rows of the episodes that succeed are exactly those of the episodes run alone.
    ok = [r for r in rows if not r["failure"]]
    alone = [row for run in sorted(set(expected) - failed) for row in expected[run] or []]
    strip = {"decision_time_s"}
    written = read_rows_from_text(csv_block(alone, header=True), tmp_path)
    assert [{k: v for k, v in r.items() if k not in strip} for r in ok] == [
        {k: v for k, v in r.items() if k not in strip} for r in written
    ]
    ledger = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert {e["run"] for e in ledger if "failed" in e} == failed and len(ledger) == config.runs
    # Resuming does not rerun a recorded failure; asking does, and it fails the same way.
    again = run_experiment(config, out, resume=True, progress=False)
    assert again.episodes == 0 and set(again.failures) == set(report.failures)
    retried = run_experiment(config, out, resume=True, retry_failed=True, progress=False)
    assert retried.episodes == len(failed) and retried.failures == report.failures
    assert read_rows(out / "results.csv") == rows
    # The report counts them, and the statistics leave them out.
    write_report(out)
    summary = (out / "summary.md").read_text()
    assert "## Failed episodes" in summary and f"| random | {len(failed)} |" in summary
    assert len(load_results(out).failures) == len(failed)
    # The command line exits non-zero with one line naming how many failed.
    capsys.readouterr()
    argv = ["reproduce", "--object", str(path), "--runs", "4", "--touches", "4", "--policies", "random"]
    argv += [
        "--estimators",
        "tiqf",
        "--init-translation-m",
        "0.15",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "c"),
    ]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"activetouch reproduce: {len(failed)} of 4 episodes failed")


def read_rows_from_text(text: str, folder: Path) -> list[dict[str, str]]:
    file = folder / "alone.csv"
    file.write_text(text, encoding="utf-8")
    return read_rows(file)
