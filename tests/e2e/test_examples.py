"""Every script in examples/ runs, and does what it says."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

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
    root = Path(__file__).resolve().parents[2]
    docs = "\n".join(p.read_text(encoding="utf-8") for p in [root / "README.md", *root.glob("docs/*.md")])
    named = set(re.findall(r"examples/(\w+\.py)", docs))
    assert named, "the docs name no example"
    assert named <= {p.name for p in EXAMPLES}, named - {p.name for p in EXAMPLES}
    assert {p.name for p in EXAMPLES} <= named, {p.name for p in EXAMPLES} - named


def test_the_readme_s_robot_loop_runs_as_copied(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's first Python block, copied as a newcomer would: a part.stl and a robot.

    The part is the built-in crystal exported in metres; the robot is the simulated sensor
    at a pose 3° and a few mm from the README's initial pose. The block must run unchanged
    and end near the truth.
    """
    import numpy as np

    import activetouch as at
    from activetouch.objects.shapes import crystal
    from activetouch.sensors import SimulatedSensor

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    block = re.findall(r"```python\n(.*?)```", readme, re.S)[0]
    assert "robot.touch(" in block and '"part.stl"' in block
    import trimesh

    vertices, faces = crystal()
    trimesh.Trimesh(vertices, faces).export(tmp_path / "part.stl")
    monkeypatch.chdir(tmp_path)
    truth = at.Pose.from_rotvec([0.03, -0.04, 0.02], [0.403, -0.002, 0.104])
    model = at.ObjectModel.load(tmp_path / "part.stl")
    robot = SimulatedSensor(model, truth, 0.002, np.random.default_rng(0))
    namespace: dict = {"robot": robot}
    exec(compile(block, "README.md", "exec"), namespace)
    estimate = namespace["estimate"]
    assert (tmp_path / "session.json").is_file()
    assert np.linalg.norm(estimate.translation - truth.translation) < 0.005
