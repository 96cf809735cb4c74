"""Symmetric parts: is the pose right up to the part's symmetry, and does the session say so?

``python benchmarks/bench_symmetry.py run OUT [--only NAME ...] [--off]`` runs paired
sweeps (one folder each, the same seed: run ``r`` of every sweep has the same true pose,
initial error and first rays), hypotheses only, 30 touches, the shapes at their own
sizes (3 to 20 cm). ``--off`` runs the estimator and planner of 0.7.0, without the group
(``HypothesesOptions(symmetry=False)``): the "before" of the same runs. Errors are up
to each part's true group in both (the detected one: the built-in shapes' groups are
known, and ``tests/unit/objects/test_symmetry.py`` checks that detection finds them).

- ``sym-{point,ball}-{global,local}``: the symmetric shapes (``cylinder``, ``bottle``,
  ``cone``, ``box``, ``hex-prism``), σ 1 mm, the point probe (30 runs) or Bullet's 5 mm
  ball (10 runs, its centre given);
- ``sym-s5-{global,local}``: the same at σ 5 mm, point probe, 15 runs;
- ``near-point-{global,local}``: the near-symmetric shapes (``notched-box``,
  ``flatted-cylinder``, ``holed-plate``) at 0.15 m, point probe, σ 1 mm, 30 runs;
- ``asym-local``: the bunny and the potato at 0.15 m, 10 runs, and ``asym-held-out``: spot
  and the teapot, 5 runs (their rows must not change: ``same AFTER BEFORE`` checks it).

Local runs use dopt from ±30° / ±50 mm, global ones mi from no orientation.

``python benchmarks/bench_symmetry.py detect`` prints the group detection finds on the
built-in shapes, a few of trimesh's primitives (a cube, a square prism, a coarse
cylinder, a sphere) and the bunny, with the seconds it took (median of 3, fresh models).

``python benchmarks/bench_symmetry.py time`` prints the median seconds per episode with and
without the group; ``plot AFTER BEFORE OUT.png`` draws the figure of ``docs/symmetry.md``;
``same AFTER BEFORE`` compares the asymmetric sweeps' rows.

``python benchmarks/bench_symmetry.py compare AFTER BEFORE`` prints one row per sweep
and shape: right up to symmetry at 30 touches, confident of those, confident and more
than 10° off (ever, and at the end), success at the first stop ≥ 0.9, and the median
touches to it. Needs the ``physics`` extra for the ball's sweeps.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from bench_stop import GLOBAL, LOCAL, episode_seconds

SYMMETRIC = ("cylinder", "bottle", "cone", "box", "hex-prism")
NEAR = ("notched-box", "flatted-cylinder", "holed-plate")
BALL = {"sensor": "bullet", "probe_radius": 0.005}
#: The estimator of 0.7.0: no group.
OFF = {"symmetry": False}


def sweeps() -> dict[str, dict[str, Any]]:
    """Every sweep's configuration, by folder name."""
    out: dict[str, dict[str, Any]] = {}
    for where, start in (("global", GLOBAL), ("local", LOCAL)):
        out[f"sym-point-{where}"] = {**start, "objects": SYMMETRIC, "runs": 30, "noise": 0.001}
        out[f"near-point-{where}"] = {**start, "objects": NEAR, "runs": 30, "noise": 0.001, "scale_to": 0.15}
        out[f"sym-s5-{where}"] = {**start, "objects": SYMMETRIC, "runs": 15, "noise": 0.005}
        out[f"sym-ball-{where}"] = {**start, **BALL, "objects": SYMMETRIC, "runs": 10, "noise": 0.001}
    asym = {**LOCAL, "runs": 10, "noise": 0.001, "scale_to": 0.15}
    out["asym-local"] = {**asym, "objects": ("bunny", "potato")}
    # Reported, never tuned on; needs ACTIVETOUCH_DATA_DIR naming a folder with spot.obj and teapot.obj.
    out["asym-held-out"] = {**asym, "objects": ("spot", "teapot"), "runs": 5}
    return out


def run(out: Path, only: list[str], workers: int, off: bool) -> None:
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.sweep import run_experiment

    for name, settings in sweeps().items():
        if only and name not in only:
            continue
        folder = out / name
        config = ExperimentConfig(
            estimators=("hypotheses",), touches=30, hypotheses_options=OFF if off else {}, **settings
        )
        start = time.perf_counter()
        report = run_experiment(config, folder, workers=workers, resume=(folder / "results.csv").exists())
        took = time.perf_counter() - start
        print(f"{name}: {report.episodes} episodes, {len(report.failures)} failed, {took:.0f} s", flush=True)


def _runs(results: Any) -> dict[tuple[str, int], list[int]]:
    """Each (object, run)'s row indices, in touch order."""
    cols = results.columns
    runs: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(cols["object"].tolist(), cols["run"].astype(int).tolist(), strict=True)):
        runs.setdefault(key, []).append(i)
    for rows in runs.values():
        rows.sort(key=lambda i: cols["touch"][i])
    return runs


def summarise(results: Any, obj: str) -> dict[str, Any]:
    """One shape's figures: at the end, at the first stop >= 0.9, and confidently wrong."""
    from activetouch.report.metrics import success

    cols = results.columns
    ok = success(cols["rotation_error_deg"], cols["position_error_m"])
    conf = cols["confidence"].astype(float)
    rot = cols["rotation_error_deg"].astype(float)
    out = {
        "runs": 0,
        "right": 0,
        "sure_right": 0,
        "wrong_end": 0,
        "ever": 0,
        "stops": 0,
        "stop_ok": 0,
        "touches": [],
    }
    for (name, _), rows in _runs(results).items():
        if name != obj:
            continue
        last = rows[-1]
        out["runs"] += 1
        out["right"] += bool(ok[last])
        out["sure_right"] += bool(ok[last] and conf[last] >= 0.9)
        out["wrong_end"] += bool(conf[last] >= 0.9 and rot[last] > 10.0)
        out["ever"] += any(conf[i] >= 0.9 and rot[i] > 10.0 for i in rows)
        stop = next((i for i in rows if conf[i] >= 0.9), None)
        if stop is not None:
            out["stops"] += 1
            out["stop_ok"] += bool(ok[stop])
            out["touches"].append(int(cols["touch"][stop]))
    return out


def _median(values: list[int]) -> str:
    return f"{sorted(values)[len(values) // 2]}" if values else "–"


def compare(after: Path, before: Path) -> None:
    from activetouch.report.results import load_results
    from activetouch.report.statistics import wilson_interval

    print(
        "| sweep | shape | runs | right at 30 | confident of the right | confident and > 10° off (ever) "
        "| success at the first stop ≥ 0.9 (95 % Wilson of after) | median touches to it |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, settings in sweeps().items():
        if not ((after / name / "results.csv").exists() and (before / name / "results.csv").exists()):
            continue
        a_res, b_res = load_results(after / name), load_results(before / name)
        for obj in (*settings["objects"], "all"):
            objs = settings["objects"] if obj == "all" else (obj,)
            a = _sum(summarise(a_res, o) for o in objs)
            b = _sum(summarise(b_res, o) for o in objs)
            _, lo, hi = wilson_interval(a["stop_ok"], a["stops"]) if a["stops"] else (0, math.nan, math.nan)
            sure = f"{b['sure_right']}/{b['right']} → {a['sure_right']}/{a['right']}"
            interval = f"({100 * lo:.0f}-{100 * hi:.0f} %)"
            stops = f"{b['stop_ok']}/{b['stops']} → {a['stop_ok']}/{a['stops']} {interval}"
            print(
                f"| {name} | {obj} | {a['runs']} | {b['right']} → {a['right']} | {sure} "
                f"| {b['ever']} → {a['ever']} | {stops} | {_median(b['touches'])} → {_median(a['touches'])} |"
            )


def _sum(parts: Any) -> dict[str, Any]:
    total: dict[str, Any] = {}
    for part in parts:
        for key, value in part.items():
            total[key] = total.get(key, [] if isinstance(value, list) else 0) + value
    return total


def detect() -> None:
    """The detected group and its time per shape."""
    import statistics
    import warnings

    import numpy as np
    import trimesh

    from activetouch.objects.model import ObjectModel
    from activetouch.objects.shapes import BUILTIN
    from activetouch.objects.symmetry import detect_symmetry

    meshes: dict[str, Any] = {name: (lambda n=name: ObjectModel.load(n)) for name in (*BUILTIN, "bunny")}
    primitives = {
        "cube 10 cm": trimesh.creation.box(extents=(0.1, 0.1, 0.1)),
        "square prism 10 x 10 x 5 cm": trimesh.creation.box(extents=(0.1, 0.1, 0.05)),
        "cylinder, 16 sides": trimesh.creation.cylinder(radius=0.03, height=0.1, sections=16),
        "sphere 8 cm": trimesh.creation.icosphere(subdivisions=3, radius=0.04),
    }
    for label, mesh in primitives.items():
        meshes[label] = lambda m=mesh, n=label: ObjectModel(
            np.asarray(m.vertices), np.asarray(m.faces), name=n
        )
    print("| shape | group | seconds |")
    print("|---|---|---|")
    for name, build in meshes.items():
        seconds = []
        for _ in range(3):
            model = build()
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                group = detect_symmetry(model)
            seconds.append(time.perf_counter() - start)
        print(f"| {name} | {group.describe()} | {statistics.median(seconds):.2f} |")


def plot(after: Path, before: Path, out: Path) -> None:
    """Per symmetric shape: runs confident and right at 30 touches, and touches to the first stop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activetouch.report.results import load_results

    names = [
        n for n in ("sym-point-global", "sym-point-local") if (after / n).exists() and (before / n).exists()
    ]
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 3.2 * len(names)), squeeze=False)
    for row, name in zip(axes, names, strict=True):
        a_res, b_res = load_results(after / name), load_results(before / name)
        shapes = list(SYMMETRIC)
        x = range(len(shapes))
        sums = [(summarise(b_res, o), summarise(a_res, o)) for o in shapes]
        for offset, label, k in ((-0.2, "0.7.0 (no group)", 0), (0.2, "0.8.0 (up to the group)", 1)):
            share = [100.0 * s[k]["sure_right"] / max(s[k]["runs"], 1) for s in sums]
            row[0].bar([i + offset for i in x], share, width=0.4, label=label)
            touches = [
                sorted(s[k]["touches"])[len(s[k]["touches"]) // 2] if s[k]["touches"] else 0 for s in sums
            ]
            row[1].bar([i + offset for i in x], touches, width=0.4, label=label)
        for ax, title in zip(
            row,
            ("right and confident (≥ 0.9) at 30 touches, %", "median touches to 0.9 (0: never)"),
            strict=True,
        ):
            ax.set_xticks(list(x), shapes)
            ax.set_title(f"{name}: {title}", fontsize=9)
        row[0].set_ylim(0, 105)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=2, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def timing() -> None:
    """Median seconds per episode (``bench_stop.episode_seconds``) on the cylinder, the box and
    the hex prism, local and global, with and without the group."""
    import statistics

    for where, start in (("local", LOCAL), ("global", GLOBAL)):
        for label, hypotheses in (("without the group (0.7.0)", OFF), ("up to the group", {})):
            seconds = episode_seconds(("cylinder", "box", "hex-prism"), start, hypotheses_options=hypotheses)
            print(
                f"{where}, {label}: median {statistics.median(seconds):.2f} s per episode over {len(seconds)}"
            )


def same(after: Path, before: Path) -> None:
    """Whether the asymmetric sweeps' rows are identical, every column but the decision's time."""
    import csv

    for name in ("asym-local", "asym-held-out"):
        files = [folder / name / "results.csv" for folder in (after, before)]
        if not all(f.exists() for f in files):
            continue
        tables = []
        for file in files:
            with file.open(newline="") as f:
                rows = [{k: v for k, v in r.items() if k != "decision_time_s"} for r in csv.DictReader(f)]
            tables.append(
                sorted(rows, key=lambda r: (r["object"], r["policy"], int(r["run"]), int(r["touch"])))
            )
        differ = sum(a != b for a, b in zip(*tables, strict=False)) + abs(len(tables[0]) - len(tables[1]))
        print(f"{name}: {len(tables[0])} rows after, {len(tables[1])} before, {differ} differ")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--only", nargs="*", default=[])
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--off", action="store_true", help="without the symmetry group (the before)")
    sub.add_parser("detect")
    sub.add_parser("time")
    p = sub.add_parser("plot")
    p.add_argument("after", type=Path)
    p.add_argument("before", type=Path)
    p.add_argument("out", type=Path)
    d = sub.add_parser("same")
    d.add_argument("after", type=Path)
    d.add_argument("before", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("after", type=Path)
    c.add_argument("before", type=Path)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.only, args.workers, args.off)
    elif args.command == "detect":
        detect()
    elif args.command == "time":
        timing()
    elif args.command == "plot":
        plot(args.after, args.before, args.out)
    elif args.command == "same":
        same(args.after, args.before)
    else:
        compare(args.after, args.before)


if __name__ == "__main__":
    main()
