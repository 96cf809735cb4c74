"""A sweep on disk: results.csv's rows as written, the episode ledger, the versions it ran with."""

from __future__ import annotations

import csv
import io
import sys
from collections.abc import Callable, Iterable
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from ..report.rows import COLUMNS, format_value
from .config import ExperimentConfig, object_name

__all__ = ["CONFIG", "LEDGER", "csv_block", "failure_row", "sort_key", "versions"]

LEDGER = "episodes.jsonl"
CONFIG = "config.json"


def csv_block(rows: Iterable[dict[str, Any]], header: bool = False) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([format_value(row[c]) for c in COLUMNS])
    return buffer.getvalue()


def failure_row(key: tuple[str, str, str, int], seed: int, reason: str) -> dict[str, Any]:
    """The one row that records a failed episode: its key, touch 0, its reason, and nothing else."""
    name, estimator, policy, run = key
    row: dict[str, Any] = dict.fromkeys(COLUMNS, "")
    row.update(object=name, estimator=estimator, policy=policy, run=run, seed=seed, touch=0, failure=reason)
    return row


def sort_key(config: ExperimentConfig) -> Callable[[dict[str, str]], tuple[int, int, int, int, int]]:
    objects = {object_name(o): i for i, o in enumerate(config.object_specs)}
    estimators = {e: i for i, e in enumerate(config.estimators)}
    order = {p: i for i, p in enumerate(config.policies)}
    return lambda row: (
        objects.get(row["object"], len(objects)),
        estimators.get(row["estimator"], len(estimators)),
        order.get(row["policy"], len(order)),
        int(row["run"]),
        int(row["touch"]),
    )


def versions() -> dict[str, str]:
    found = {"python": sys.version.split()[0]}
    for name in (
        "activetouch",
        "numpy",
        "scipy",
        "trimesh",
        "embreex",
        "numba",
        "dask",
        "distributed",
        "matplotlib",
    ):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found
