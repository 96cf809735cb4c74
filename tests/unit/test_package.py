"""The package as users get it: its licence, its changelog and version, the data it ships."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import activetouch as at
from activetouch.objects.data import SHIPPED_BUNNY, file_sha256

ROOT = Path(__file__).resolve().parents[2]


def test_the_changelog_opens_with_the_version_of_pyproject() -> None:
    # A release that changes behaviour says so in the changelog, under the version it ships as.
    version = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    headings = re.findall(r"^## (\d+\.\d+\.\d+)", (ROOT / "CHANGELOG.md").read_text(encoding="utf-8"), re.M)
    assert headings and headings[0] == version, (headings[:1], version)


def test_the_licence_and_the_shipped_datas_terms_are_there() -> None:
    assert "BSD 3-Clause License" in (ROOT / "LICENSE").read_text(encoding="utf-8")
    terms = (SHIPPED_BUNNY.parent / "README.md").read_text(encoding="utf-8")
    # The README beside the shipped mesh names its source, its licence and its exact file.
    assert "Stanford Computer Graphics Laboratory" in terms and file_sha256(SHIPPED_BUNNY) in terms
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    shipped = pyproject["tool"]["setuptools"]["package-data"]["activetouch.objects"]
    assert {"meshes/bunny.ply", "meshes/README.md"} <= set(shipped)


def test_the_default_object_is_the_shipped_file() -> None:
    model = at.ObjectModel.load("bunny")
    assert model.source["sha256"] == file_sha256(SHIPPED_BUNNY) and len(model.faces) == 20834
