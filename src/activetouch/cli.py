"""The ``activetouch`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from .errors import ActiveTouchError, InputError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """argparse with the package's exit code 2 and a one-line message."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _counts(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _load_model(name_or_path: str, scale_to: float | None) -> Any:
    from .model import ObjectModel

    return ObjectModel.load(name_or_path, scale_to=scale_to)


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import decision_latency

    model = _load_model(args.object, args.scale_to)
    log = (lambda text: print(text, file=sys.stderr)) if not args.json else None
    report = decision_latency(
        model,
        args.candidates,
        criterion=args.criterion,
        repetitions=args.repetitions,
        seed=args.seed,
        progress=log,
    )
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"decision latency on {report['object']} ({report['faces']} faces), criterion {report['criterion']}, "
        f"ray backend {report['ray_backend']}, {report['acceleration']}; medians of {report['repetitions']}"
    )
    header = ["candidates", "total", "sampling", "raycast", "lookahead", "scoring", "python loop", "speedup"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for count, row in report["results"].items():
        cells = [count] + [
            f"{row[key] * 1e3:.2f} ms"
            for key in (
                "median_s",
                "sampling_median_s",
                "raycast_median_s",
                "lookahead_median_s",
                "scoring_median_s",
            )
        ]
        cells += [
            f"{row['loop_median_s'] * 1e3:.1f} ms (n={row['loop_repetitions']})",
            f"{row['speedup']:.0f}x",
        ]
        print("| " + " | ".join(cells) + " |")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="activetouch", description="Active tactile pose estimation with the TIQF filter.")
    from . import __version__

    parser.add_argument("--version", action="version", version=f"activetouch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    bench = sub.add_parser("bench", help="measure next-best-touch decision latency")
    bench.add_argument("--object", default="bunny", help="object name (bunny, potato, crystal) or mesh path")
    bench.add_argument(
        "--scale-to", type=float, default=None, help="rescale the mesh: longest side in metres"
    )
    bench.add_argument(
        "--candidates", type=_counts, default=[100, 1000, 10000], help="comma-separated counts"
    )
    bench.add_argument("--criterion", default="kl")
    bench.add_argument("--repetitions", type=int, default=30)
    bench.add_argument("--seed", type=int, default=0)
    bench.add_argument("--json", action="store_true", help="print a JSON report instead of a table")
    bench.set_defaults(run=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit 0 on success, 2 on bad input, 130 on Ctrl-C."""
    parser = build_parser()
    args = parser.parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args.run
    try:
        return run(args)
    except InputError as exc:
        print(f"activetouch {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ActiveTouchError as exc:
        print(f"activetouch {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"activetouch {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
