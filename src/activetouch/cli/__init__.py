"""The ``activetouch`` command line: one module per command, each with its parser and its run function.

| command | module |
|---|---|
| ``reproduce``, ``benchmark`` | :mod:`~activetouch.cli.sweep` |
| ``plot`` | :mod:`~activetouch.cli.plot` |
| ``view`` | :mod:`~activetouch.cli.view` |
| ``bench`` | :mod:`~activetouch.cli.bench` |
| ``estimate``, ``next-touch`` | :mod:`~activetouch.cli.robot` |
| ``serve`` | :mod:`~activetouch.cli.serve` |

Exit statuses (:mod:`~activetouch.cli.common`): 0 done; 1 a sweep with failed
episodes; 2 bad input, with one line saying what; 3 an estimate whose touches fail
the test of fit (the answer is still printed); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Callable, Sequence

from ..errors import ActiveTouchError
from . import bench, plot, robot, serve, sweep, view
from .common import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, Parser

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from .. import __version__

    parser = Parser(
        prog="activetouch",
        description=(
            "Active tactile pose estimation: estimate a known object's 6-D pose from a few touches (the "
            "'hypotheses' bank by default, or the paper's TIQF filter), propose the next most informative "
            "touch, and run the simulated experiments."
        ),
    )
    parser.add_argument("--version", action="version", version=f"activetouch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    bench.add_parser(sub)
    sweep.add_parsers(sub)
    serve.add_parser(sub)
    plot.add_parser(sub)
    view.add_parser(sub)
    robot.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: the exit statuses are listed in the module's docstring."""
    parser = build_parser()
    args = parser.parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args.run

    def one_line(message: Warning | str, category: type[Warning], *_: object, **__: object) -> None:
        print(f"activetouch {args.command}: warning: {message}", file=sys.stderr)

    previous = warnings.showwarning
    warnings.showwarning = one_line
    try:
        return run(args)
    except ActiveTouchError as exc:
        print(f"activetouch {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"activetouch {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader left (``| head``): the output it wanted was written; say nothing more.
        # Python would report the pipe again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    finally:
        warnings.showwarning = previous
