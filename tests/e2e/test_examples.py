"""Every script in examples/ runs, and does what it says."""

from __future__ import annotations

import json
import math
import os
import re
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import touch_randomly
from tests.server import Server

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.py"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    namespace = runpy.run_path(str(path))
    result = namespace["main"]()
    assert capsys.readouterr().out.strip()
    if path.name == "touch_loop.py":
        assert result[-1] < result[0] and result[-1] < 3.0
    if path.name == "robot_session.py":
        # 12 touches from 25 degrees off: a quarter of the error or less (on AVX2 it ends at 5.2 degrees).
        assert result[-1] < 0.25 * result[0]
    if path.name == "service_client.py":
        assert result[-1] < 5.0 and result[-1] < result[0]


def test_every_example_is_named_in_the_docs_and_every_named_one_exists() -> None:
    # The docs point newcomers at examples: a renamed or removed script breaks a promise there.
    docs = "\n".join(p.read_text(encoding="utf-8") for p in [ROOT / "README.md", *ROOT.glob("docs/*.md")])
    named = set(re.findall(r"examples/(\w+\.py)", docs))
    assert named, "the docs name no example"
    assert named <= {p.name for p in EXAMPLES}, named - {p.name for p in EXAMPLES}
    assert {p.name for p in EXAMPLES} <= named, {p.name for p in EXAMPLES} - named


ROOT = Path(__file__).resolve().parents[2]


def _blocks(language: str, *pages: str) -> list[str]:
    """The ``language`` code blocks of ``pages`` (paths from the repository's root), in order."""
    text = "\n".join((ROOT / page).read_text(encoding="utf-8") for page in pages)
    return re.findall(rf"```{language}\n(.*?)```", text, re.S)


def _readme_blocks() -> list[str]:
    """The README's Python, then docs/robot.md's, which goes on from the README's loop."""
    return _blocks("python", "README.md", "docs/robot.md")


def test_every_python_block_of_the_readme_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's Python, as a newcomer copies it: a part.stl, a robot, and block after block.

    The first block, the README's, is the whole robot loop and runs unchanged; the others,
    docs/robot.md's, continue it,
    with only the names their prose assumes (a ball's centre, a measured normal, a false
    contact to take back, arrays of contacts and rays) given here. The part is the
    built-in crystal exported in metres; the robot is the simulated sensor at a pose 3°
    and a few mm from the README's initial pose.
    """
    import trimesh

    import activetouch as at
    from activetouch.objects.shapes import crystal
    from activetouch.sensors import SimulatedSensor

    blocks = _readme_blocks()
    assert len(blocks) == 7 and "robot.touch(" in blocks[0] and '"part.stl"' in blocks[0]
    vertices, faces = crystal()
    trimesh.Trimesh(vertices, faces).export(tmp_path / "part.stl")
    monkeypatch.chdir(tmp_path)
    truth = at.Pose.from_rotvec([0.03, -0.04, 0.02], [0.403, -0.002, 0.104])
    part = at.ObjectModel.load(tmp_path / "part.stl")
    robot = SimulatedSensor(part, truth, 0.002, np.random.default_rng(0))
    ns: dict = {"robot": robot}
    run = lambda k: exec(compile(blocks[k], f"README.md, Python block {k + 1}", "exec"), ns)  # noqa: E731
    run(0)
    first = ns["session"]
    assert (tmp_path / "session.json").is_file()
    assert np.linalg.norm(ns["estimate"].translation - truth.translation) < 0.005
    # A ball fingertip: its centre at first contact, and a measured normal.
    ball = SimulatedSensor(part, truth, 0.001, np.random.default_rng(1), probe_radius=0.005)
    touch = ns["session"].propose()
    ns.update(math=math, touch=touch, centre=ball.touch(touch.origin, touch.direction))
    assert ns["centre"] is not None
    ns["n"] = -touch.direction  # a unit normal, out of the object: roughly against the ray
    run(1)
    run(2)
    # A false contact on the first block's session, 2 cm short of the surface along a ray
    # that hits: then it is taken back.
    session = ns["session"] = first
    hits, origins, directions, _ = touch_randomly(part, truth, 1, 0.002, 1)
    session.add_contact(
        hits[0] - 0.02 * directions[0], noise=0.001, origin=origins[0], direction=directions[0]
    )
    ns["estimate"] = session.estimate
    assert ns["estimate"].likely_outliers
    run(3)
    run(4)
    run(5)
    contacts, origins, directions, _ = touch_randomly(part, truth, 12, 0.002, 12)
    ns.update(
        np=np,
        model=part,
        initial=at.Pose([1, 0, 0, 0], [0.4, 0.0, 0.1]),
        contacts=contacts,
        origins=origins,
        directions=directions,
        mo=np.array([[0.4, 0.3, 0.1]]),
        md=np.array([[0.0, 1.0, 0.0]]),
        model_points=part.surface_points[:20],
        scene_points=truth.apply(part.surface_points[:20]),
    )
    run(6)
    assert ns["proposal"].origin.shape == (3,)


def _bash_block(page: str, marker: str) -> str:
    (block,) = [b for b in _blocks("bash", page) if marker in b]
    return block


@pytest.mark.slow
def test_the_curl_loop_of_the_docs_runs_against_a_real_server(tmp_path: Path) -> None:
    """docs/service.md's loop, as written, in bash against ``activetouch serve`` (a free port
    instead of 8750): every reply is JSON, and the estimate says what the page says of it."""
    import activetouch as at
    from activetouch.geometry.so3 import angle

    block = _bash_block("docs/service.md", "curl -s -X POST $U")
    server = Server(tmp_path / "state").start()
    script = block.replace("localhost:8750", f"127.0.0.1:{server.port}")
    assert script != block
    try:
        # The README's `python -c` is this environment's Python, as in an activated venv.
        path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
        done = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", script],
            capture_output=True,
            text=True,
            timeout=600,
            env={**os.environ, "PATH": path},
        )
    finally:
        server.kill()
    assert done.returncode == 0, done.stderr
    decoder, text, replies = json.JSONDecoder(), done.stdout.strip(), []
    while text:
        value, end = decoder.raw_decode(text)
        replies.append(value)
        text = text[end:].lstrip()
    # next-touch, the miss, the estimate, next-touch again, the retraction, the session, health.
    assert len(replies) == 7, replies
    first, _, summary, planned, retracted, session, health = replies
    assert {"origin", "direction", "hit_probability"} <= set(first)
    assert (summary["contacts"], summary["misses"], summary["stop_at"], summary["done"]) == (6, 1, 0.9, False)
    estimate = summary["estimate"]
    assert estimate["confident"] is False and len(estimate["modes"]) == 1 and estimate["fit"]["ok"]
    # The potato lies 4°, -3° and 8° (x, y, z) off the guess: "6.5° and 0.3 mm from the truth".
    truth = at.Pose.from_euler("xyz", np.radians([4.0, -3.0, 8.0]), [0.3, 0.1, 0.05])
    pose = at.Pose.from_dict(estimate["pose"])
    assert math.degrees(float(angle(pose.rotation.T @ truth.rotation))) < 10.0
    assert np.linalg.norm(pose.translation - truth.translation) < 0.003
    assert planned["criterion"] == "dopt" and planned["hit_probability"] > 0.9
    assert retracted["contacts"] == 5
    assert session["spec"]["mesh"] == "potato"
    assert health["version"] == at.__version__


def _readme_commands() -> list[list[str]]:
    """Every ``activetouch`` command in the bash blocks of the README and docs/, as arguments: its
    comment cut off and its optional ``[...]`` parts left out. A ``...`` stands for the arguments
    of the last command of the same subcommand, as the prose means it."""
    import shlex

    pages = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]
    commands: list[list[str]] = []
    last: dict[str, list[str]] = {}
    for block in _blocks("bash", *pages):
        for line in block.splitlines():
            for command in line.split(" #")[0].split("&&"):
                command = re.sub(r"\[[^\]]*\]", "", command).strip()
                if not command.startswith("activetouch "):
                    continue
                words = shlex.split(command.replace("...", ""))[1:]
                # Options given twice: argparse keeps the later, the command's own.
                args = [*last.get(words[0], [words[0]]), *words[1:]] if "..." in command else words
                last[words[0]] = args
                commands.append(args)
    return commands


def test_every_command_the_docs_show_is_one_the_cli_takes() -> None:
    """The commands too long to run in CI (hours of benchmark, a Dask cluster) and those on the
    reader's own files: each is parsed by the CLI as written, so a renamed flag or subcommand
    breaks this test instead of a newcomer's first try."""
    from activetouch.cli import build_parser

    commands = _readme_commands()
    assert len(commands) >= 15, commands
    parser = build_parser()
    # As written: argparse would take a flag's unambiguous prefix, a renamed flag's old name too.
    for sub in [parser, *parser._subparsers._group_actions[0].choices.values()]:  # type: ignore[union-attr]
        sub.allow_abbrev = False
    for args in commands:
        try:
            parser.parse_args(args)
        except SystemExit as exc:  # argparse's way of refusing
            raise AssertionError(f"a command of the docs is refused: activetouch {' '.join(args)}") from exc
