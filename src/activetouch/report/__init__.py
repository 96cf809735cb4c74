"""The report: a sweep's results read back, its numbers, summary.md, figures and pages.

The results table (:mod:`.rows`, :mod:`.results`), the evaluation's metrics and success
test (:mod:`.metrics`), the statistics as pure functions (:mod:`.statistics`),
summary.md (:mod:`.summary`), the figures (:mod:`.figures`), the replays a viewer
plays back (:mod:`.replay`), the pages for a browser (:mod:`.pages`, with its
``assets/``), and :func:`write_report`, all of them side by side (:mod:`.writer`).
"""

from __future__ import annotations

from .results import Results, load_results
from .writer import write_report

__all__ = ["Results", "load_results", "write_report"]
