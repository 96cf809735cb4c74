"""Results on disk: the columns of results.csv, the episode ledger, atomic writes."""

from __future__ import annotations

import csv
import io
import os
import sys
from collections.abc import Callable, Iterable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .config import ExperimentConfig, object_name

__all__ = [
    "COLUMNS",
    "CONFIG",
    "LEDGER",
    "RESULTS",
    "append_bytes",
    "append_text",
    "csv_block",
    "failure_row",
    "read_rows",
    "replace_bytes",
    "replace_text",
    "sort_key",
    "versions",
]

COLUMNS = (
    "object",
    "estimator",
    "policy",
    "run",
    "seed",
    "touch",
    "position_error_m",
    "rotation_error_deg",
    "add_m",
    "adi_m",
    "decision_time_s",
    "missed_rays",
    "fallback",
    "residual_m",
    "iterations",
    "converged",
    "nees",
    "ambiguous",
    "belief",
    "crb_rotation_deg",
    "crb_position_m",
    "choices",
    "failure",
    "confidence",
    "modes",
    "false_contacts",
    "outliers",
    "outliers_caught",
)
#: Columns added after the first release: files without them still read, with empty cells.
OPTIONAL_COLUMNS = COLUMNS[COLUMNS.index("choices") :]
#: Criteria whose choices are recorded at every decision on the 6-D belief (``choices``).

RESULTS = "results.csv"
LEDGER = "episodes.jsonl"
CONFIG = "config.json"


# --- storage -------------------------------------------------------------------------------


def format_value(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def csv_block(rows: Iterable[dict[str, Any]], header: bool = False) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([format_value(row[c]) for c in COLUMNS])
    return buffer.getvalue()


def append_text(path: Path, text: str) -> None:
    """Append ``text`` with one write and fsync, so a completed call is on disk whole."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def replace_text(path: Path, text: str) -> None:
    """Write ``path`` atomically (temporary file, fsync, rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def append_bytes(path: Path, data: bytes) -> None:
    """:func:`append_text` for bytes."""
    with path.open("ab") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


def replace_bytes(path: Path, data: bytes) -> None:
    """:func:`replace_text` for bytes."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, str]]:
    """Rows of a results file; a final line cut short by a crash (or a sweep in progress) is dropped.

    Files written before a column of :data:`OPTIONAL_COLUMNS` existed read with empty cells there.

    Raises
    ------
    InputError
        The file lacks columns of a results file, or has others.
    """
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text))
    found = tuple(reader.fieldnames or ())
    required = tuple(c for c in COLUMNS if c not in OPTIONAL_COLUMNS)
    if not set(required) <= set(found) or not set(found) <= set(COLUMNS):
        missing = sorted(set(required) - set(found))
        raise InputError(
            f"{path} does not have the columns of an activetouch results file"
            + (f" (it lacks {', '.join(missing)})" if missing else f": {', '.join(COLUMNS)}")
        )
    return [{c: row.get(c, "") for c in COLUMNS} for row in reader]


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
