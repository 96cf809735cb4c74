"""Near-twins: global localization on near-symmetric parts. The sweeps and their tables.

``python benchmarks/bench_twins.py run OUT [--runs 15] [--only NAME]`` runs paired sweeps (one
folder each, the same seed): 0.15 m, σ 5 mm, the orientation unknown, the centroid
within ±50 mm, mi, dopt and random, 30 touches, the ``hypotheses`` estimator:

- ``twins``: the defaults (each mode's twins in the bank, ``mi``'s candidates drawn at
  every mode), on the three near-symmetric built-in shapes (tuning) and the teapot
  (held out);
- ``before``: the same runs with twins off and candidates at the estimate only
  (``max_twins=0``, ``mode_candidates=0``: 0.4.0);
- ``others``: the defaults on the bunny and the potato (tuning) and spot (held out).

``python benchmarks/bench_twins.py table OUT`` prints the tables of ``docs/twins.md``.
Needs the reference meshes (``ACTIVETOUCH_DATA_DIR``) for spot and the teapot.
"""

from __future__ import annotations

import argparse
import csv
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

TWINS = ("notched-box", "holed-plate", "flatted-cylinder")
GROUPS = {"near-symmetric": TWINS, "tuning": ("bunny", "potato"), "held out": ("spot", "teapot")}
POLICIES = ("mi", "dopt", "random")


def sweeps(runs: int) -> dict[str, dict[str, Any]]:
    """Every sweep's configuration, by folder name."""
    base = {
        "policies": POLICIES,
        "runs": runs,
        "touches": 30,
        "noise": 0.005,
        "init_rotation_deg": 180.0,
        "init_translation_m": 0.05,
    }
    return {
        "twins": {**base, "objects": (*TWINS, "teapot")},
        "before": {
            **base,
            "objects": (*TWINS, "teapot"),
            "hypotheses": {"max_twins": 0},
            "planner": {"mode_candidates": 0},
        },
        "others": {**base, "objects": ("bunny", "potato", "spot")},
    }


def run(out: Path, runs: int, workers: int, only: str | None) -> None:
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.sweep import run_experiment

    for name, settings in sweeps(runs).items():
        if only is not None and name != only:
            continue
        folder = out / name
        config = ExperimentConfig(scale_to=0.15, estimators=("hypotheses",), **settings)
        start = time.perf_counter()
        report = run_experiment(config, folder, workers=workers, resume=(folder / "results.csv").exists())
        print(
            f"{name}: {report.episodes} episodes, {len(report.failures)} failed, "
            f"{time.perf_counter() - start:.0f} s",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("run")
    go.add_argument("out", type=Path)
    go.add_argument("--runs", type=int, default=15)
    go.add_argument("--workers", type=int, default=2)
    go.add_argument("--only")
    show = sub.add_parser("table")
    show.add_argument("out", type=Path)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.runs, args.workers, args.only)
    else:
        table(args.out)


def table(out: Path) -> None:
    raise SystemExit("not yet")


if __name__ == "__main__":
    main()
