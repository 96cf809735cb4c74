"""results.csv's columns, and its rows read back (a final line cut short included)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["COLUMNS", "OPTIONAL_COLUMNS", "RESULTS", "format_value", "read_rows"]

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
#: Columns added after the first release: files without them still read, with empty cells.
OPTIONAL_COLUMNS = COLUMNS[COLUMNS.index("choices") :]
RESULTS = "results.csv"


def format_value(value: Any) -> str:
    """A cell as results.csv writes it: ``true``/``false``, a float's shortest exact repr."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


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
