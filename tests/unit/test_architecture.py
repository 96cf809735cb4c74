"""The package's structure: no module reaches into another's private names or attributes."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import activetouch as at

PACKAGE = Path(at.__file__).resolve().parent
ARCHITECTURE = Path(__file__).resolve().parents[2] / "docs" / "architecture.md"
#: The layers in the order they may import: a module imports only from its own layer or below.
ORDER = ("0", "1", "2", "3", "4", "5", "6", "top")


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
    from activetouch import estimation, sensors

    assert at.SimulatedSensor is sensors.SimulatedSensor
    assert at.PosePrior is estimation.PosePrior
    assert at.SessionSpec is at.TouchSession(at.ObjectModel.load("potato"), at.Pose.identity()).spec.__class__


def _layer_table(text: str) -> dict[str, str]:
    """Module (dotted, under the package) to layer, read from the table of docs/architecture.md."""
    layers = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or cells[0] not in ORDER:
            continue
        package = cells[1].strip("`")
        prefix = "" if package == "activetouch" else f"{package}."
        # Each entry opens with its module's name in backticks, then its idea in parentheses.
        for name in re.findall(r"(?:^|\), )`(\w+)` \(", cells[2]):
            layers[prefix + name] = cells[0]
    return layers


def _module_of(file: Path) -> str:
    parts = list(file.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _layer_of(module: str, table: dict[str, str]) -> str | None:
    """The layer of a module: its own entry, or that of the package it belongs to.

    A layer's subpackage (``geometry``) takes the layer of its modules, each of which
    must have its own entry; a package listed as one entry (``cli``) lends its layer
    to its modules (``cli.robot``).
    """
    if module in table:
        return table[module]
    subpackages = {m.split(".")[0]: layer for m, layer in table.items() if "." in m}
    if module in subpackages:  # a layer's __init__: it re-exports its own modules
        return subpackages[module]
    package = module.rpartition(".")[0]
    while package:
        if package in table:
            return table[package]
        package = package.rpartition(".")[0]
    return None


def _imports(file: Path) -> list[tuple[int, str]]:
    """The package modules a file imports, dotted under the package, with their lines."""
    tree = ast.parse(file.read_text(encoding="utf-8"))
    here = _module_of(file).split(".") if _module_of(file) else []
    package = here if file.name == "__init__.py" else here[:-1]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                target = ".".join([*base, *(node.module.split(".") if node.module else [])])
            elif (node.module or "").startswith("activetouch"):
                target = node.module.removeprefix("activetouch").lstrip(".")  # type: ignore[union-attr]
            else:
                continue
            names = [f"{target}.{a.name}" if target else a.name for a in node.names]
            for name in names:
                # "from . import kernels" names a module; "from .pose import Pose" a name in one.
                found.append((node.lineno, name if _is_module_path(name) else target))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("activetouch."):
                    found.append((node.lineno, alias.name.removeprefix("activetouch.")))
    return [(line, target) for line, target in found if target]


def _is_module_path(dotted: str) -> bool:
    path = PACKAGE.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _direction_problems(table: dict[str, str]) -> list[str]:
    problems = []
    for file in sorted(PACKAGE.rglob("*.py")):
        module = _module_of(file)
        if module in ("", "__main__"):
            continue  # the package's face re-exports every layer
        own = _layer_of(module, table)
        if own is None:
            problems.append(f"{module} is not in docs/architecture.md's table")
            continue
        for line, target in _imports(file):
            layer = _layer_of(target, table)
            if layer is None:
                problems.append(f"{module}:{line} imports {target}, which the table does not list")
            elif ORDER.index(layer) > ORDER.index(own):
                problems.append(f"{module} (layer {own}):{line} imports {target} (layer {layer})")
    return problems


def test_imports_point_down_the_layers_of_docs_architecture() -> None:
    table = _layer_table(ARCHITECTURE.read_text(encoding="utf-8"))
    assert {"errors", "geometry.pose", "estimation.hypotheses", "spec", "cli"} <= set(table)
    assert _direction_problems(table) == []


def test_the_direction_check_fails_on_an_upward_import() -> None:
    table = _layer_table(ARCHITECTURE.read_text(encoding="utf-8"))
    # Moving the pose up to the planning layer makes every lower import of it an upward one.
    moved = {**table, "geometry.pose": "4"}
    problems = _direction_problems(moved)
    assert any(p.startswith("objects.model (layer 2)") and "geometry.pose (layer 4)" in p for p in problems)
    # A module left out of the table is named, at the top and inside a layer's subpackage.
    for left_out in ("spec", "estimation.modes"):
        assert f"{left_out} is not in docs/architecture.md's table" in _direction_problems(
            {k: v for k, v in table.items() if k != left_out}
        )


def test_dir_shows_only_the_public_api() -> None:
    assert sorted(dir(at)) == sorted(at.__all__)
    for name in at.__all__:
        assert name in vars(at), name


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of a graph (module to the modules it imports): its strongly connected
    components of more than one module, or of one that imports itself (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in sorted(edges.get(node, ())):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                component.append(top)
                if top == node:
                    break
            if len(component) > 1 or node in edges.get(node, ()):
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def _import_graph() -> dict[str, set[str]]:
    """Every module of the package and the package modules it imports, lazily or not."""
    graph: dict[str, set[str]] = {}
    for file in sorted(PACKAGE.rglob("*.py")):
        module = _module_of(file)
        graph[module] = {target for _, target in _imports(file) if _is_module_path(target)} - {module}
    return graph


def test_no_import_cycle_anywhere() -> None:
    # An import inside a function counts too: a cycle broken by importing late is still one.
    graph = _import_graph()
    assert len(graph) > 80 and "session.touch" in graph["session"]
    assert _cycles(graph) == []


def test_the_cycle_check_finds_a_cycle() -> None:
    graph = _import_graph()
    # The old cycle of the sensors: the simulated sensor's module importing Bullet's, and back.
    graph["sensors.bullet"] = graph["sensors.bullet"] | {"sensors.factory"}
    assert ["sensors.bullet", "sensors.factory"] in _cycles(graph)
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _unresolved(file: Path) -> list[str]:
    """The package imports of a file that name no module of the package (a lazy one included)."""
    return [
        f"{_module_of(file)}:{line} imports {target}"
        for line, target in _imports(file)
        if not _is_module_path(target)
    ]


def test_every_import_names_a_module_of_the_package(tmp_path: Path) -> None:
    # A relative import inside a function is only run when that function is: a wrong one
    # (left behind when its module moved) would pass every other test until then.
    assert [u for file in sorted(PACKAGE.rglob("*.py")) for u in _unresolved(file)] == []
    moved = PACKAGE / "service" / "_moved_for_the_test.py"
    moved.write_text("def f():\n    from .objects import shapes\n", encoding="utf-8")
    try:
        assert _unresolved(moved) == ["service._moved_for_the_test:2 imports service.objects"]
    finally:
        moved.unlink()
