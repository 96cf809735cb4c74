"""End-to-end tests: sweeps, servers, browsers and Bullet episodes, all marked slow by this folder.

``pytest -m "not slow"`` leaves them out (the fast loop); CI runs everything.
"""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.slow)
