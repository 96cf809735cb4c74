"""A sweep's ``results.csv`` as columns: :class:`Results` and :func:`load_results`."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .rows import COLUMNS, read_rows

SUMMARY_TOUCHES = (5, 10, 15, 30, 50)

__all__ = [
    "FLAG_COLUMNS",
    "METRICS",
    "NUMERIC",
    "RUN_STRIDE",
    "SUMMARY_TOUCHES",
    "TEXT_COLUMNS",
    "Results",
    "load_results",
]


RUN_STRIDE = 10**6


METRICS = (
    ("position_error_m", "position error", "mm", 1e3),
    ("rotation_error_deg", "rotation error", "deg", 1.0),
    ("adi_m", "ADI", "mm", 1e3),
    ("add_m", "ADD", "mm", 1e3),
)


TEXT_COLUMNS = ("object", "estimator", "policy", "belief", "choices", "failure")


FLAG_COLUMNS = ("converged", "fallback", "ambiguous")


NUMERIC = tuple(c for c in COLUMNS if c not in TEXT_COLUMNS + FLAG_COLUMNS)


@dataclass(frozen=True)
class Results:
    """A results table as columns, with estimators and policies in their sweep order."""

    columns: dict[str, NDArray[Any]]
    policies: tuple[str, ...]
    objects: tuple[str, ...]
    estimators: tuple[str, ...] = ("tiqf",)
    #: The rows of episodes that could not go on (their ``failure`` says why).
    failures: tuple[dict[str, str], ...] = ()

    def select(
        self, policy: str, touch: int, column: str, estimator: str | None = None, obj: str | None = None
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Run ids and values of ``column`` for one policy at one touch count, sorted by id.

        ``estimator`` defaults to the first; ``obj=None`` pools every object, with
        ids ``object index * 10**6 + run`` so that pairing stays within an object.
        """
        chosen = self.estimators[0] if estimator is None else estimator
        rows = self._groups.get((chosen, policy, float(touch)), np.zeros(0, dtype=np.int64))
        if obj is not None:
            rows = rows[self.columns["object"][rows] == obj]
        runs = self.columns["run"][rows].astype(np.int64) + RUN_STRIDE * self._object_index[rows]
        order = np.argsort(runs)
        return runs[order], self.columns[column][rows][order].astype(np.float64)

    @cached_property
    def _groups(self) -> dict[tuple[str, str, float], NDArray[np.int64]]:
        """Row indices of every (estimator, policy, touch), in row order: the report selects
        thousands of times from one table."""
        groups: dict[tuple[str, str, float], list[int]] = {}
        keys = zip(
            self.columns["estimator"].tolist(),
            self.columns["policy"].tolist(),
            self.columns["touch"].astype(np.float64).tolist(),
            strict=True,
        )
        for row, key in enumerate(keys):
            groups.setdefault(key, []).append(row)
        return {key: np.array(rows, dtype=np.int64) for key, rows in groups.items()}

    @cached_property
    def _object_index(self) -> NDArray[np.int64]:
        """Each row's object, as its index in :attr:`objects`."""
        index = {o: i for i, o in enumerate(self.objects)}
        return np.array([index[o] for o in self.columns["object"].tolist()], dtype=np.int64)

    @cached_property
    def episode_keys(self) -> list[tuple[str, str, str, int]]:
        """Each row's episode: ``(object, estimator, policy, run)``."""
        cols = self.columns
        return list(
            zip(
                cols["object"].tolist(),
                cols["estimator"].tolist(),
                cols["policy"].tolist(),
                cols["run"].astype(np.int64).tolist(),
                strict=True,
            )
        )

    @property
    def touches(self) -> NDArray[np.int64]:
        return np.unique(self.columns["touch"].astype(np.int64))


def load_results(path: str | Path) -> Results:
    """Read ``results.csv`` (or a folder holding it); a sweep in progress reads too.

    Rows that record a failed episode (a non-empty ``failure``) go to
    :attr:`Results.failures`, not into the statistics.
    """
    file = Path(path)
    if file.is_dir():
        file = file / "results.csv"
    if not file.is_file():
        raise InputError(f"no results file at {file}")
    everything = read_rows(file)
    failures = tuple(row for row in everything if row["failure"])
    rows = [row for row in everything if not row["failure"]]
    if not rows:
        raise InputError(f"{file} holds no rows of a finished episode yet")
    columns: dict[str, NDArray[Any]] = {}
    for name in rows[0]:
        values = [row[name] for row in rows]
        if name in NUMERIC:
            try:
                # An empty cell is a value the row's estimator does not have (NEES of TIQF).
                columns[name] = np.array([v if v != "" else "nan" for v in values], dtype=np.float64)
            except ValueError:
                raise InputError(f"{file}: column {name} holds a non-number") from None
        elif name in FLAG_COLUMNS:
            columns[name] = np.array([v == "true" for v in values])
        else:
            columns[name] = np.array(values)
    policies = tuple(dict.fromkeys(columns["policy"].tolist()))
    objects = tuple(dict.fromkeys(columns["object"].tolist()))
    estimators = tuple(dict.fromkeys(columns["estimator"].tolist()))
    return Results(columns, policies, objects, estimators, failures)
