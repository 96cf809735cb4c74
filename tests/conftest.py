"""Shared fixtures: the test meshes in tests/data, and seeded random generators.

Every test runs from a fresh clone with nothing outside the repository: the named
reference meshes (``spot``, ``teapot``) are found in ``tests/data`` through
``ACTIVETOUCH_DATA_DIR``, and the bunny is the decimated copy the package ships
(``ObjectModel.load("bunny")``, ``src/activetouch/objects/meshes/README.md``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.objects.data import SHIPPED_BUNNY

DATA = Path(__file__).resolve().parent / "data"
#: The decimated Stanford bunny the package ships (not the original bun_zipper.ply).
BUNNY = SHIPPED_BUNNY

os.environ["ACTIVETOUCH_DATA_DIR"] = str(DATA)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep tests from reading or filling the user's cache, or downloading."""
    monkeypatch.setenv("ACTIVETOUCH_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.setenv("ACTIVETOUCH_BUNNY_URL", "http://127.0.0.1:9/unreachable.tar.gz")


@pytest.fixture(scope="session")
def bunny() -> at.ObjectModel:
    """The Stanford bunny, decimated to 20,834 faces (shipped in the package)."""
    return at.ObjectModel.load("bunny")


@pytest.fixture(scope="session")
def potato() -> at.ObjectModel:
    return at.ObjectModel.load("potato")


@pytest.fixture(scope="session")
def crystal() -> at.ObjectModel:
    return at.ObjectModel.load("crystal")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
