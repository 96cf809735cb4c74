"""``activetouch bench``: decision latency of the planner, or the estimator's per-touch update.

The measurements are :mod:`activetouch.cli.latency`'s; this module parses the
command and prints their tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..errors import InputError
from ..planning.planner import DEFAULT_CRITERION
from .common import load_model, positive_counts

__all__ = ["add_parser"]

#: The objects of the standard benchmark, which ``bench --object`` names too.
BENCHMARK_OBJECTS = ("bunny", "spot", "teapot", "potato", "crystal")


def add_parser(sub: Any) -> None:
    """Add ``bench`` to the subcommands."""
    bench = sub.add_parser(
        "bench", help="measure next-best-touch decision latency, or the estimator's per-touch update"
    )
    bench.add_argument(
        "--object",
        default="bunny",
        help=f"object name ({', '.join(BENCHMARK_OBJECTS)}) or mesh path (default bunny)",
    )
    bench.add_argument(
        "--scale-to", type=float, default=None, help="rescale the mesh: longest side in metres"
    )
    bench.add_argument(
        "--candidates", type=positive_counts, default=[100, 1000, 10000], help="comma-separated counts"
    )
    bench.add_argument(
        "--criterion", default=DEFAULT_CRITERION, help=f"dopt, kl, mi, ... (default {DEFAULT_CRITERION})"
    )
    bench.add_argument(
        "--belief",
        choices=("tiqf", "6d"),
        default=None,
        help="belief the criterion scores (default: 6d for dopt, tiqf otherwise)",
    )
    bench.add_argument(
        "--estimator",
        choices=("hypotheses",),
        default=None,
        help="time the per-touch estimator update instead (hypotheses against tiqf, same run)",
    )
    bench.add_argument("--contacts", type=int, default=15, help="contacts at the timed update (default 15)")
    bench.add_argument(
        "--global",
        dest="global_search",
        action="store_true",
        help="with --estimator: the update with an unknown orientation (±50 mm box) at 5, 15 and 30 "
        "contacts, beside the ±30 deg prior in the same run",
    )
    bench.add_argument(
        "--dense",
        type=positive_counts,
        default=None,
        metavar="COUNTS",
        help="time one batch update of this many contacts instead (comma-separated, e.g. 10,100,1000,10000; "
        "3 repetitions unless --repetitions)",
    )
    bench.add_argument(
        "--probe-radius", type=float, default=0.0, metavar="METRES", help="with --dense: a ball's contacts"
    )
    bench.add_argument("--repetitions", type=int, default=30)
    bench.add_argument("--seed", type=int, default=0)
    bench.add_argument("--json", action="store_true", help="print a JSON report instead of a table")
    bench.set_defaults(run=_cmd_bench)


def _bench_global(args: argparse.Namespace, model: Any) -> int:
    from .update_latency import global_update_latency

    result = global_update_latency(model, repetitions=args.repetitions, seed=args.seed)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"per-touch hypotheses update on {result['object']}, "
        f"orientation unknown (±{result['half_extent_m']} m "
        f"box) beside the ±30 deg prior, ray backend {result['ray_backend']}, {result['acceleration']}; "
        f"{result['repetitions']} runs each"
    )
    print("| prior | contacts | median | worst |")
    print("|---|---|---|---|")
    for kind, label in (("global", "unknown orientation"), ("local", "±30 deg")):
        rows = result["results"][kind]
        for n, row in rows.items():
            if n != "worst_s":
                print(f"| {label} | {n} | {row['median_s'] * 1e3:.1f} ms | {row['worst_s'] * 1e3:.1f} ms |")
        print(f"| {label} | any | | {rows['worst_s'] * 1e3:.1f} ms |")
    return 0


def _bench_dense(args: argparse.Namespace, model: Any) -> int:
    from .._validation import check_probe_radius
    from .update_latency import dense_update_latency

    repetitions = 3 if args.repetitions == 30 else args.repetitions  # 30 is the latency default
    result = dense_update_latency(
        model,
        tuple(args.dense),
        repetitions=repetitions,
        seed=args.seed,
        probe_radius=check_probe_radius(args.probe_radius),
    )
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    ball = f", a ball of radius {result['probe_radius'] * 1e3:g} mm" if result["probe_radius"] else ""
    print(
        f"one batch update of a fresh session on {result['object']}{ball}, ray backend "
        f"{result['ray_backend']}, {result['acceleration']}; {result['repetitions']} runs each"
    )
    print("| contacts | median | worst |")
    print("|---|---|---|")
    for n, row in result["results"].items():
        print(f"| {n} | {row['median_s']:.3f} s | {row['worst_s']:.3f} s |")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .latency import decision_latency
    from .update_latency import update_latency

    if args.repetitions < 1:
        raise InputError(f"--repetitions must be at least 1; received {args.repetitions}")
    model = load_model(args.object, args.scale_to)
    if args.dense is not None:
        return _bench_dense(args, model)
    if args.global_search:
        if args.estimator is None:
            raise InputError("--global times the estimator's update: add --estimator hypotheses")
        return _bench_global(args, model)
    if args.estimator is not None:
        result = update_latency(model, args.contacts, repetitions=args.repetitions, seed=args.seed)
        if args.json:
            print(json.dumps(result, indent=2))
            return 0
        print(
            f"per-touch estimator update on {result['object']} at {result['contacts']} contacts, "
            f"ray backend {result['ray_backend']}, {result['acceleration']}; "
            f"medians of {result['repetitions']}"
        )
        print(f"hypotheses  {result['hypotheses_median_s'] * 1e3:.2f} ms")
        print(
            f"tiqf        {result['tiqf_median_s'] * 1e3:.2f} ms  (hypotheses / tiqf = {result['ratio']:.1f})"
        )
        if "rays_per_update" in result:
            print(
                f"rays        {result['rays_per_update']:.0f} per update "
                f"in {result['ray_calls_per_update']:.0f} calls; "
                f"a bare Embree cast of them {result['bare_embree_median_s'] * 1e3:.2f} ms "
                f"(update / bare = {result['bare_ratio']:.1f})"
            )
        return 0
    from tqdm import tqdm

    if args.criterion == "mi":
        return _bench_mixture(args, model)
    # Progress only where a person watches: the table below is the result.
    bar = tqdm(total=len(args.candidates), disable=args.json or not sys.stderr.isatty(), file=sys.stderr)
    log = lambda text: (bar.set_postfix_str(text), bar.update(1))  # noqa: E731
    report = decision_latency(
        model,
        args.candidates,
        criterion=args.criterion,
        belief=args.belief or ("6d" if args.criterion == "dopt" else "tiqf"),
        repetitions=args.repetitions,
        seed=args.seed,
        progress=log,
    )
    bar.close()
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"decision latency on {report['object']} ({report['faces']} faces), criterion {report['criterion']} "
        f"on the {report['belief']} belief, "
        f"ray backend {report['ray_backend']}, {report['acceleration']}; medians of {report['repetitions']}"
    )
    header = [
        "candidates",
        "total",
        "sampling",
        "raycast",
        "lookahead",
        "scoring",
        "hits",
        "python loop",
        "speedup",
    ]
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
                "hits_median_s",
            )
        ]
        cells += [
            f"{row['loop_median_s'] * 1e3:.1f} ms (n={row['loop_repetitions']})",
            f"{row['speedup']:.0f}x",
        ]
        print("| " + " | ".join(cells) + " |")
    rays = [(count, row) for count, row in report["results"].items() if "raycast_rays" in row]
    if rays:
        print()
        print("rays each phase casts, and a bare Embree cast of the same batches (the limit):")
        print("| candidates | raycast: rays | phase / bare | hits: rays | phase / bare |")
        print("|---|---|---|---|---|")
        for count, row in rays:
            cells = [count]
            for phase in ("raycast", "hits"):
                bare = row[f"{phase}_bare_s"]
                ratio = f"{row[f'{phase}_median_s'] / bare:.1f} ({bare * 1e3:.2f} ms bare)" if bare else "–"
                cells += [str(row[f"{phase}_rays"]), ratio]
            print("| " + " | ".join(cells) + " |")
    return 0


def _bench_mixture(args: argparse.Namespace, model: Any) -> int:
    """``bench --criterion mi``: mi against dopt on the same belief, in the same run."""
    from .latency import mixture_latency

    report = mixture_latency(model, args.candidates, repetitions=args.repetitions, seed=args.seed)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    state = f"{report['modes']} mode(s), {report['contacts']} contacts"
    print(
        f"decision latency of mi against dopt on {report['object']}, the same belief ({state}), "
        f"{report['acceleration']}; medians of {report['repetitions']}"
    )
    print("| candidates | mi | dopt | mi / dopt |")
    print("|---|---|---|---|")
    for count, row in report["results"].items():
        mi, dopt = row["mi_median_s"] * 1e3, row["dopt_median_s"] * 1e3
        print(f"| {count} | {mi:.2f} ms | {dopt:.2f} ms | {row['ratio']:.2f} |")
    return 0
