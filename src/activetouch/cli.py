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


def _policies(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected comma-separated policy names")
    return names


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import os
    import time

    from .experiment import ExperimentConfig, run_experiment
    from .planner import make_planner
    from .report import write_report

    config = ExperimentConfig(
        object=args.object,
        scale_to=args.scale_to,
        policies=args.policies,
        runs=args.runs,
        touches=args.touches,
        candidates=args.candidates,
        noise=args.noise,
        init_rotation_deg=args.init_rotation_deg,
        init_translation_m=args.init_translation_m,
        seed=args.seed,
        alpha=args.alpha,
        max_incidence_deg=args.max_incidence_deg,
    )
    model = _load_model(args.object, args.scale_to)
    for policy in config.policies:
        make_planner(model, policy, 1)  # unknown names fail here, before any work
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    start = time.perf_counter()
    try:
        report = run_experiment(
            config, args.out, workers=workers, scheduler=args.scheduler, resume=args.resume, model=model
        )
    except KeyboardInterrupt:
        print(
            f"activetouch reproduce: interrupted; finished episodes are saved in {args.out}: "
            "rerun with --resume to continue",
            file=sys.stderr,
        )
        return 130
    paths = write_report(args.out)
    print(
        f"{report.episodes} episodes run ({report.skipped} resumed) on {report.backend} in "
        f"{time.perf_counter() - start:.1f} s; wrote {args.out}/results.csv, config.json, summary.md "
        f"and {len(paths) - 1} figure files"
    )
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from .report import write_report

    paths = write_report(args.folder)
    print("wrote " + ", ".join(str(p) for p in paths))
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

    from .experiment import DEFAULT_POLICIES

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's simulated experiment and write results, figures and a summary",
        description="Simulated touches from a random initial pose error; errors against touches per policy.",
    )
    rep.add_argument(
        "--object", default="bunny", help="bunny, potato, crystal, or a mesh path (default bunny)"
    )
    rep.add_argument("--scale-to", type=float, default=None, help="rescale the mesh: longest side in metres")
    rep.add_argument(
        "--policies", type=_policies, default=DEFAULT_POLICIES, help="comma-separated criteria and/or random"
    )
    rep.add_argument("--runs", type=int, default=6, help="runs per policy (default 6)")
    rep.add_argument("--touches", type=int, default=30, help="touches per episode (default 30)")
    rep.add_argument(
        "--candidates", type=int, default=100, help="valid candidate rays per decision (default 100)"
    )
    rep.add_argument(
        "--noise", type=float, default=0.005, help="contact noise s.d. in metres (default 0.005)"
    )
    rep.add_argument(
        "--init-rotation-deg", type=float, default=30.0, help="initial rotation error bound (default 30)"
    )
    rep.add_argument(
        "--init-translation-m", type=float, default=0.05, help="initial translation error bound (0.05)"
    )
    rep.add_argument("--alpha", type=float, default=0.3, help="Rényi order (default 0.3)")
    rep.add_argument(
        "--max-incidence-deg", type=float, default=None, help="drop candidates more oblique than this"
    )
    rep.add_argument("--seed", type=int, default=0)
    rep.add_argument("--out", default="results", help="output folder (default ./results)")
    rep.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: one per core)"
    )
    rep.add_argument(
        "--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786"
    )
    rep.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    rep.set_defaults(run=_cmd_reproduce)

    plot = sub.add_parser("plot", help="redraw the figures and summary.md from DIR/results.csv")
    plot.add_argument("folder", metavar="DIR")
    plot.set_defaults(run=_cmd_plot)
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
