"""``activetouch view DIR``: one episode of a sweep as a page, replayed touch by touch."""

from __future__ import annotations

import argparse
from typing import Any

from ..errors import InputError
from .common import EXIT_OK

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    """Add ``view`` to the subcommands."""
    view = sub.add_parser(
        "view",
        help="replay one episode of a sweep in a browser page: DIR/replay/OBJECT-ESTIMATOR-POLICY-RUN.html",
        description=(
            "Write one episode of the sweep in DIR as a self-contained page: the mesh at the truth, the "
            "estimate and its modes, contacts and misses as they came, each chosen ray with its "
            "candidates coloured by score, and a slider over the touches. Options left out are taken "
            "from the sweep when it has only one choice."
        ),
    )
    view.add_argument("folder", metavar="DIR", help="a sweep's output folder (with results.csv)")
    view.add_argument("--object", default=None, help="the object (default: the sweep's only one)")
    view.add_argument("--estimator", default=None, help="the estimator (default: the sweep's only one)")
    view.add_argument("--policy", default=None, help="the policy (default: the sweep's only one)")
    view.add_argument("--run", dest="run_index", type=int, required=True, help="the run")
    view.add_argument("--out", default=None, metavar="FILE", help="where to write the page (an .html file)")
    view.set_defaults(run=_cmd_view)


def _cmd_view(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..report.pages import write_episode_page
    from ..report.replay import stored_episodes

    folder = Path(args.folder)
    if not folder.is_dir():
        raise InputError(f"no folder {str(folder)!r}: give the folder a sweep wrote")
    if args.out is not None and not str(args.out).lower().endswith(".html"):
        raise InputError(f"--out takes an .html file; received {args.out!r}")
    stored = stored_episodes(folder) if (folder / "results.csv").is_file() else []
    picked = []
    for position, (name, given) in enumerate(
        (("--object", args.object), ("--estimator", args.estimator), ("--policy", args.policy))
    ):
        if given is not None:
            picked.append(given)
            continue
        choices = sorted({str(key[position]) for key in stored})
        if len(choices) > 1:
            raise InputError(f"the sweep has several: pass {name}, one of {', '.join(choices)}")
        picked.append(choices[0] if choices else "")
    path = write_episode_page(folder, (picked[0], picked[1], picked[2], args.run_index), args.out)
    print(f"wrote {path}")
    return EXIT_OK
