"""The package's structure: no module reaches into another's private names or attributes."""

from __future__ import annotations

import ast
from pathlib import Path

import activetouch as at

PACKAGE = Path(at.__file__).resolve().parent


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_module(package: Path, dotted: str, level: int, name: str) -> bool:
    base = package
    for _ in range(level - 1):
        base = base.parent
    for part in [p for p in dotted.split(".") if p]:
        base = base / part
    return (base / f"{name}.py").is_file() or (base / name / "__init__.py").is_file()


def _violations(file: Path) -> list[str]:
    tree = ast.parse(file.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (
            node.level > 0 or (node.module or "").startswith("activetouch")
        ):
            for alias in node.names:
                module = node.module or ""
                if _private(alias.name) and not _is_module(file.parent, module, node.level, alias.name):
                    found.append(f"{file.name}:{node.lineno} imports the private name {alias.name}")
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            owner = node.value
            if not (isinstance(owner, ast.Name) and owner.id in ("self", "cls")):
                found.append(f"{file.name}:{node.lineno} reaches into the private attribute .{node.attr}")
    return found


def test_no_module_uses_another_modules_private_parts() -> None:
    problems = [v for file in sorted(PACKAGE.rglob("*.py")) for v in _violations(file)]
    assert problems == []


def test_the_check_catches_both_kinds(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from .hypotheses import _Likelihood\nx = model._bounds\ny = self._own\n", encoding="utf-8"
    )
    assert _violations(bad) == [
        "bad.py:1 imports the private name _Likelihood",
        "bad.py:2 reaches into the private attribute ._bounds",
    ]


def test_subpackages_keep_every_public_name_flat() -> None:
    for name in at.__all__:
        assert getattr(at, name) is not None
    assert at.SimulatedSensor is at.experiment.sensor.SimulatedSensor
    assert at.PosePrior is at.estimation.PosePrior
