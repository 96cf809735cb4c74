"""Shared fixtures: reference meshes and seeded random generators."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.errors import DataError

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / "shared" / "data" / "meshes"

if "ACTIVETOUCH_DATA_DIR" not in os.environ and SHARED_MESHES.is_dir():
    os.environ["ACTIVETOUCH_DATA_DIR"] = str(SHARED_MESHES)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep tests from reading or filling the user's cache, or downloading."""
    monkeypatch.setenv("ACTIVETOUCH_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.setenv("ACTIVETOUCH_BUNNY_URL", "http://127.0.0.1:9/unreachable.tar.gz")


@pytest.fixture(scope="session")
def bunny() -> at.ObjectModel:
    """The Stanford bunny from ACTIVETOUCH_DATA_DIR; skipped when it is not there."""
    data_dir = os.environ.get("ACTIVETOUCH_DATA_DIR")
    if not data_dir or not any(
        (Path(data_dir) / n).is_file() for n in ("bun_zipper.ply", "stanford-bunny.ply")
    ):
        pytest.skip(
            "Stanford bunny not found: set ACTIVETOUCH_DATA_DIR to a folder holding bun_zipper.ply "
            f"(looked in {data_dir or SHARED_MESHES})"
        )
    try:
        return at.ObjectModel.load("bunny")
    except DataError as exc:
        pytest.skip(f"Stanford bunny unusable: {exc}")


@pytest.fixture(scope="session")
def potato() -> at.ObjectModel:
    return at.ObjectModel.load("potato")


@pytest.fixture(scope="session")
def crystal() -> at.ObjectModel:
    return at.ObjectModel.load("crystal")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
