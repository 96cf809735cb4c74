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
