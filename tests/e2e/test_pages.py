"""Replays beside results.csv, the display mesh, and the pages' text (the browser's side: test_browser)."""

from __future__ import annotations

import base64
import dataclasses
import gzip
import json
import re
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.cli import main
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import run_episode, simulate_episode
from activetouch.experiment.sweep import run_experiment
from activetouch.geometry.quaternion import matrix_from_quaternion
from activetouch.objects.display import display_mesh
from activetouch.report.pages import markdown_html, report_data, report_page
from activetouch.report.replay import (
    EPISODES,
    REPLAY_CANDIDATES,
    UNIT,
    read_replays,
    replay_key,
    write_replay,
)
from activetouch.report.results import load_results
from activetouch.report.rows import read_rows
from activetouch.report.summary import summary_text

CONFIG = ExperimentConfig(
    object="potato", runs=2, touches=7, estimators=("hypotheses",), policies=("mi", "random"), seed=2
)


def _decode(pose: list[int]) -> tuple[np.ndarray, np.ndarray]:
    q = np.array(pose[:4], dtype=float)
    return matrix_from_quaternion(q / np.linalg.norm(q)), np.array(pose[4:]) * UNIT


def _rows(out: Path) -> list[dict[str, str]]:
    """results.csv's rows but for the one column that is a clock's."""
    return [
        {k: v for k, v in row.items() if k != "decision_time_s"} for row in read_rows(out / "results.csv")
    ]


def test_the_display_mesh_is_small_and_on_the_surface(bunny: at.ObjectModel) -> None:
    vertices, faces = display_mesh(bunny, max_faces=2000)
    assert len(faces) <= 2000 < len(bunny.faces)
    assert faces.min() == 0 and faces.max() == len(vertices) - 1
    # Each kept vertex is a cell's mean, so within a cell's diagonal of the true surface.
    cell = np.max(np.ptp(bunny.vertices, axis=0)) / 22
    import trimesh

    _, distance, _ = trimesh.proximity.closest_point(trimesh.Trimesh(bunny.vertices, bunny.faces), vertices)
    assert np.max(distance) < np.sqrt(3) * cell

    # Its faces keep the surface: the area is within a few per cent of the full mesh's.
    def area(v: np.ndarray, f: np.ndarray) -> float:
        return float(
            np.sum(np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)) / 2
        )

    assert area(vertices, faces) == pytest.approx(area(bunny.vertices, bunny.faces), rel=0.1)
    small = at.ObjectModel.load("crystal")
    kept_vertices, kept_faces = display_mesh(small)
    assert np.array_equal(kept_faces, small.faces) and np.array_equal(kept_vertices, small.vertices)


def test_the_replay_follows_the_rows_and_leaves_them_as_they_were(potato: at.ObjectModel) -> None:
    # Noise-free contacts, so that each lies exactly on the ray that found it.
    config = dataclasses.replace(CONFIG, noise=0.0)
    rows, replay = simulate_episode(potato, config, "mi", 1, "hypotheses")

    def timeless(r: dict) -> dict:
        return {k: v for k, v in r.items() if k != "decision_time_s"}

    assert [timeless(r) for r in rows] == [
        timeless(r) for r in run_episode(potato, config, "mi", 1, "hypotheses")
    ]
    frames = replay["frames"]
    assert [f["contacts"] for f in frames] == [r["touch"] for r in rows]
    assert [f["confidence"] for f in frames] == [round(r["confidence"], 4) for r in rows]
    for frame, row in zip(frames, rows, strict=True):
        assert frame["rotation_deg"] == pytest.approx(row["rotation_error_deg"], rel=1e-3)
        assert sum(m[0] for m in frame["modes"]) == pytest.approx(1.0, abs=0.01)
    assert len(replay["contacts"]) == rows[-1]["touch"]
    # Each planned touch's contact lies on its chosen ray, from the origin towards the predicted contact.
    for frame in frames[1:]:
        ray = np.array(frame["ray"]) * UNIT
        origin, direction = ray[:3], (ray[3:] - ray[:3]) / np.linalg.norm(ray[3:] - ray[:3])
        contact = np.array(replay["contacts"][frame["contacts"] - 1]) * UNIT
        off = contact - origin
        # Within the rounding of three stored points (0.1 mm each), the ray a few cm long.
        assert np.linalg.norm(off - (off @ direction) * direction) < 5e-4
        assert 2 <= len(frame["candidates"]) <= REPLAY_CANDIDATES
        scores = [c[6] for c in frame["candidates"]]
        assert scores == sorted(scores, reverse=True)
    # The truth, decoded, is the episode's.
    rotation, translation = _decode(replay["truth"])
    assert np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-3)
    from activetouch.experiment.episode import episode_poses

    truth, _ = episode_poses(config, 1, potato)
    assert np.allclose(rotation, truth.rotation, atol=2e-4) and np.allclose(
        translation, truth.translation, atol=1e-4
    )


def test_a_sweep_stores_its_replays_the_same_serially_and_in_processes(tmp_path: Path) -> None:
    serial = run_experiment(CONFIG, tmp_path / "serial").out
    parallel = run_experiment(CONFIG, tmp_path / "parallel", workers=2).out
    for name in (EPISODES, "meshes.json"):
        assert (serial / "replay" / name).read_bytes() == (parallel / "replay" / name).read_bytes()
    assert _rows(serial) == _rows(parallel)
    replays = read_replays(serial)
    keys = [("potato", "hypotheses", p, r) for p in CONFIG.policies for r in range(CONFIG.runs)]
    assert list(replays) == keys
    # Without replays the rows are the same.
    bare = run_experiment(CONFIG, tmp_path / "bare", replay=False).out
    assert not (bare / "replay").exists()
    assert _rows(bare) == _rows(serial)


def test_a_resumed_sweep_keeps_only_the_replays_of_finished_episodes(tmp_path: Path) -> None:
    out = run_experiment(CONFIG, tmp_path / "s").out
    ledger = out / "episodes.jsonl"
    lines = ledger.read_text().splitlines()
    ledger.write_text("\n".join(lines[:2]) + "\n")  # two episodes were in flight when it stopped
    before = read_replays(out)
    run_experiment(CONFIG, out, resume=True)
    after = read_replays(out)
    assert list(after) == list(before) and after == before
    # A crash in the middle of appending a replay: the ones before it read, the cut one does not.
    path = out / "replay" / EPISODES
    first = dict(list(after.items())[:1])
    path.unlink()
    for replay in [*first.values(), *list(after.values())[1:2]]:
        write_replay(out, replay)
    path.write_bytes(path.read_bytes()[:-25])
    assert read_replays(out) == first


def test_the_report_embeds_its_data_compressed_and_the_worst_runs_first(tmp_path: Path) -> None:
    out = run_experiment(CONFIG, tmp_path / "s").out
    results = load_results(out)
    text = summary_text(results)
    page = report_page(results, out, text)
    packed = re.search(r'id="at-data" data-encoding="gzip\+base64">([^<]+)</script>', page)
    assert packed is not None
    data = json.loads(gzip.decompress(base64.b64decode(packed.group(1))))
    assert data == json.loads(json.dumps(report_data(results, out)))
    assert len(data["runs"]) == 4 and set(data["replays"]) == {
        "/".join(map(str, k)) for k in read_replays(out)
    }
    # No address outside the page: no src=, no href= to anywhere, no URL but the test's own text.
    assert not re.search(r"\b(src|href)=", page)
    assert "http://" not in page.replace("http://www.w3.org/2000/svg", "")

    # Over the limit the page holds the runs that went worst: a wrong stop first, then the
    # confidently wrong, then the failed by their rotation error.
    def rank(r: dict) -> tuple:
        stopped_wrong = r.get("stop_success") is False
        if stopped_wrong or r["confident_wrong"]:
            return (2, stopped_wrong, r["confident_wrong"], 0.0)
        return (1, False, 0, r["rotation_deg"]) if not r["success"] else (0, False, 0, 0.0)

    worst = max(data["runs"], key=rank)
    one = report_data(results, out, limit=1)
    assert list(one["replays"]) == ["/".join(str(worst[k]) for k in ("object", "estimator", "policy", "run"))]
    assert page.index('id="answer"') < page.index('id="figures"') < page.index('id="details"')


def test_markdown_becomes_escaped_html_with_tables() -> None:
    html = markdown_html(
        "## A <b>\n\nsome **bold** and `code`\n\n| a | b |\n|---|---|\n| 1 | x<y |\n\n- one\n- two\n"
    )
    assert '<h2 id="s-a-b">A &lt;b&gt;</h2>' in html
    assert "<p>some <b>bold</b> and <code>code</code></p>" in html
    assert (
        "<thead><tr><th>a</th><th>b</th></tr></thead><tbody><tr><td>1</td><td>x&lt;y</td></tr></tbody>"
        in html
    )
    assert "<ul><li>one</li><li>two</li></ul>" in html


def test_view_names_what_the_sweep_has_when_asked_for_what_it_has_not(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = run_experiment(CONFIG, tmp_path / "s").out
    assert main(["view", str(out), "--policy", "dopt", "--run", "0"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "policies mi, random" in error and "runs 0-1" in error
    assert main(["view", str(out), "--run", "0"]) == 2
    assert "pass --policy, one of mi, random" in capsys.readouterr().err
    assert main(["view", str(out), "--policy", "mi", "--run", "1"]) == 0
    page = out / "replay" / "potato-hypotheses-mi-1.html"
    assert page.is_file() and "potato · hypotheses · mi · run 1" in page.read_text()
    bare = run_experiment(CONFIG, tmp_path / "bare", replay=False).out
    assert main(["view", str(bare), "--policy", "mi", "--run", "0"]) == 2
    assert "stored no replays" in capsys.readouterr().err
    assert replay_key({"object": "a", "estimator": "b", "policy": "c", "run": "3"}) == ("a", "b", "c", 3)
