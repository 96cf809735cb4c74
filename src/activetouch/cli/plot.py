"""``activetouch plot DIR``: the figures, summary.md and report.html again, from DIR/results.csv."""

from __future__ import annotations

import argparse
import os
from typing import Any

from ..errors import InputError
from .common import EXIT_OK

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    """Add ``plot`` to the subcommands."""
    plot = sub.add_parser(
        "plot", help="redraw the figures, summary.md and report.html from DIR/results.csv (and DIR/replay/)"
    )
    plot.add_argument("folder", metavar="DIR")
    plot.add_argument(
        "--workers", type=int, default=None, help="processes drawing the figures (default: one per core)"
    )
    plot.set_defaults(run=_cmd_plot)


def _cmd_plot(args: argparse.Namespace) -> int:
    from ..report.writer import write_report

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1; received {args.workers}")
    paths = write_report(args.folder, workers=args.workers or os.cpu_count() or 1)
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK
