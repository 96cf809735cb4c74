"""``activetouch serve``: touch sessions over HTTP/JSON (:mod:`activetouch.service`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import EXIT_OK

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    """Add ``serve`` to the subcommands."""
    from ..service import IDLE_TIMEOUT_S, MAX_SESSIONS, READ_TIMEOUT_S, WORKERS

    srv = sub.add_parser(
        "serve",
        help="serve touch sessions over HTTP/JSON (needs the serve extra)",
        description=(
            "Touch sessions over HTTP/JSON for robot stacks: create a session, post contacts and missed "
            "rays, get the estimate and the next touch. Sessions survive a crash (--state-dir). Prints one "
            "line with its URL when it is ready."
        ),
    )
    srv.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    srv.add_argument("--port", type=int, default=8750, help="port (default 8750; 0: any free port)")
    srv.add_argument(
        "--state-dir", default="activetouch-state", help="session logs (default ./activetouch-state)"
    )
    srv.add_argument("--data-dir", default=None, help="folder of the mesh files sessions may name")
    srv.add_argument("--token-file", default=None, help="require Authorization: Bearer <the file's token>")
    srv.add_argument(
        "--max-sessions",
        type=int,
        default=MAX_SESSIONS,
        help=f"live sessions held in memory at most (default {MAX_SESSIONS}); more are refused with 503",
    )
    srv.add_argument(
        "--idle-timeout",
        type=float,
        default=IDLE_TIMEOUT_S,
        help=f"seconds after which an unused session leaves memory (default {IDLE_TIMEOUT_S:g}); its log "
        "stays on disk and the next request to it reopens it",
    )
    srv.add_argument(
        "--read-timeout",
        type=float,
        default=READ_TIMEOUT_S,
        help=f"seconds a request body may take to arrive (default {READ_TIMEOUT_S:g}); slower ones get 408",
    )
    srv.add_argument(
        "--workers",
        type=int,
        default=WORKERS,
        help=f"requests that compute at once (default {WORKERS}: the cores); the others wait their "
        "turn in order",
    )
    srv.set_defaults(run=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    from ..service import ServiceLimits, serve

    serve(
        args.host,
        args.port,
        Path(args.state_dir),
        None if args.data_dir is None else Path(args.data_dir),
        None if args.token_file is None else Path(args.token_file),
        limits=ServiceLimits(
            max_sessions=args.max_sessions,
            idle_timeout_s=args.idle_timeout,
            read_timeout_s=args.read_timeout,
            workers=args.workers,
        ),
    )
    return EXIT_OK
