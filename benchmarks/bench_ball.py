"""The ball fingertip's cost against the point probe's: per ray, and per 30-touch episode.

``python benchmarks/bench_ball.py rays OUT [--repetitions 5]`` times the swept ball
(:meth:`ObjectModel.sweep`, 5 mm) and Embree's point ray (:meth:`ObjectModel.cast`) on
the same rays in the same batches, hits and misses apart, on the bunny, the potato and the holed plate at
0.15 m. The rays are those the hypotheses estimator casts in one 30-touch episode with
the ball (local start, dopt, σ 1 mm), in its order; they are saved in ``OUT`` on the
first run and read back after, so that two versions of the package time the same rays
(``PYTHONPATH=OLD/src python benchmarks/bench_ball.py rays OUT`` for the older one).
The ball's time includes its own point cast (its bound and its side).

``python benchmarks/bench_ball.py episodes [--repetitions 5]`` times whole 30-touch
episodes (``bench_stop.episode_seconds``: local start, dopt, σ 1 mm), the same runs with
the point probe and with the 5 mm ball, on the same objects, after a warm-up episode.

Medians of the repetitions; ratios within one run, on one machine.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

OBJECTS = ("bunny", "potato", "holed-plate")
RADIUS = 0.005


def _config(obj: str, radius: float) -> Any:
    from activetouch.experiment.config import ExperimentConfig

    return ExperimentConfig(
        object=obj,
        runs=5,
        noise=0.001,
        estimators=("hypotheses",),
        policies=("dopt",),
        scale_to=0.15,
        probe_radius=radius,
    )


def _model(obj: str) -> Any:
    from activetouch.experiment.sweep import _model_for

    return _model_for(_config(obj, RADIUS), obj)


def _episode_rays(obj: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every ray the estimator sweeps the ball along in run 0 of a ball episode, in its order,
    and where each of its batches starts."""
    from activetouch.experiment.episode import run_episode

    config = _config(obj, RADIUS)
    model = _model(obj)
    origins: list[np.ndarray] = []
    directions: list[np.ndarray] = []
    sweep = model.sweep

    def record(o: np.ndarray, d: np.ndarray, radius: float) -> Any:
        origins.append(np.array(o))
        directions.append(np.array(d))
        return sweep(o, d, radius)

    model.sweep = record
    run_episode(model, config, "dopt", 0, "hypotheses")
    starts = np.cumsum([0] + [len(o) for o in origins])[:-1]
    return np.concatenate(origins), np.concatenate(directions), starts


def _median_seconds(fn: Any, repetitions: int) -> float:
    fn()  # compiled code, trees and caches
    seconds = []
    for _ in range(repetitions):
        start = time.perf_counter()
        fn()
        seconds.append(time.perf_counter() - start)
    return statistics.median(seconds)


def rays(out: Path, repetitions: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    print(
        "| object | rays | ball hits | point µs/ray | ball µs/ray | ratio "
        "| hits: point, ball, ratio | misses: point, ball, ratio |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for obj in OBJECTS:
        path = out / f"rays-{obj}.npz"
        if not path.exists():
            o, d, starts = _episode_rays(obj)
            np.savez_compressed(path, origins=o, directions=d, starts=starts)
        saved = np.load(path)
        o, d, starts = saved["origins"], saved["directions"], saved["starts"]
        model = _model(obj)
        hit = model.sweep(o, d, RADIUS).hit
        cells = [obj, f"{len(o):,}", f"{hit.mean():.0%}"]
        for rows in (np.ones(len(o), dtype=bool), hit, ~hit):
            # In the estimator's batches (a few hundred rays each), its own order within each.
            batches = [
                (np.ascontiguousarray(o[i:j][rows[i:j]]), np.ascontiguousarray(d[i:j][rows[i:j]]))
                for i, j in zip(starts, [*starts[1:], len(o)], strict=True)
            ]
            count = int(np.count_nonzero(rows))
            point = _median_seconds(lambda m=model, b=batches: [m.cast(*x) for x in b], repetitions)
            ball = _median_seconds(lambda m=model, b=batches: [m.sweep(*x, RADIUS) for x in b], repetitions)
            point, ball = point / count * 1e6, ball / count * 1e6
            if rows.all():
                cells += [f"{point:.2f}", f"{ball:.2f}", f"{ball / point:.1f}×"]
            else:
                cells.append(f"{point:.2f}, {ball:.2f}, {ball / point:.1f}×")
        print("| " + " | ".join(cells) + " |", flush=True)


def episodes(repetitions: int) -> None:
    from bench_stop import LOCAL, episode_seconds

    print("| object | point s | ball s | ratio |")
    print("|---|---|---|---|")
    for obj in OBJECTS:
        point, ball = (
            statistics.median(episode_seconds((obj,), LOCAL, repetitions, scale_to=0.15, probe_radius=r))
            for r in (0.0, RADIUS)
        )
        print(f"| {obj} | {point:.2f} | {ball:.2f} | {ball / point:.1f}× |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    one = sub.add_parser("rays")
    one.add_argument("out", type=Path)
    one.add_argument("--repetitions", type=int, default=5)
    two = sub.add_parser("episodes")
    two.add_argument("--repetitions", type=int, default=5)
    args = parser.parse_args()
    if args.command == "rays":
        rays(args.out, args.repetitions)
    else:
        episodes(args.repetitions)


if __name__ == "__main__":
    main()
