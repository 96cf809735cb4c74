"""A sweep's report: ``summary.md``, ``report.html`` and the figures from ``results.csv``, side by side.

The parts: :mod:`.results` (loading), :mod:`.statistics` (pure functions of the
table), :mod:`.summary` (the text), :mod:`.figures` and :mod:`.pages` (the page).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

from .figures import FIGURES
from .pages import write_report_page
from .results import Results, load_results
from .summary import summary_text

__all__ = ["write_figures", "write_report"]


def write_figures(results: Results, out: Path, workers: int = 1) -> list[Path]:
    """Write the figures as PNG and PDF (one row of panels per estimator), ``workers`` at a time.

    Each figure is drawn by its own function (:data:`FIGURES`); with ``workers > 1``
    they run in that many processes, since matplotlib draws in one thread.
    """
    parts = _in_processes([partial(draw, results, out) for draw in FIGURES], workers)
    return [path for part in parts for path in part]


def _in_processes(jobs: list[Callable[[], Any]], workers: int) -> list[Any]:
    """The jobs' results in order: here, or in up to ``workers`` processes."""
    if workers <= 1:
        return [job() for job in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return [future.result() for future in [pool.submit(job) for job in jobs]]


def write_report(folder: str | Path, workers: int = 1) -> list[Path]:
    """Figures, ``summary.md`` and ``report.html`` from ``folder/results.csv`` (and ``config.json`` if there).

    ``workers``: processes drawing the figures and writing the summary, side by side
    (see :func:`write_figures`); the files are the same for any number.
    """
    out = Path(folder)
    results = load_results(out)
    config_path = out / "config.json"
    config = json.loads(config_path.read_text(encoding="utf-8")) if config_path.is_file() else None
    jobs = [partial(draw, results, out) for draw in FIGURES]
    *figures, texts = _in_processes([*jobs, partial(_texts, results, out, config)], workers)
    return [*(path for part in figures for path in part), *texts]


def _texts(results: Results, out: Path, config: dict[str, Any] | None) -> list[Path]:
    """summary.md, and report.html around the same text."""
    text = summary_text(results, config)
    summary = out / "summary.md"
    summary.write_text(text, encoding="utf-8")
    return [summary, write_report_page(results, out, text)]
