"""Dense contacts: the cost of one batch update against the contacts, and batch against one by one.

``python benchmarks/bench_dense.py``:

1. The time of ``TouchSession.add_contacts`` (one update of the bank) for 10 to 10,000
   contacts on the potato scaled to 0.15 m, and of the same contacts added one by one
   up to ``--sequential-max`` contacts (the cost there grows with the square).
2. On the benchmark's objects (0.15 m), 30 contacts from random rays: the rotation and
   position of the batch estimate against the one-by-one estimate, and each against
   the truth, over ``--runs`` seeded runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import activetouch as at
from activetouch.report.metrics import rotation_error_deg
from activetouch.sensors import SimulatedSensor

TRUTH = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
INITIAL = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
NOISE = 0.001


def contacts_of(model: at.ObjectModel, truth: at.Pose, count: int, seed: int) -> np.ndarray:
    """``count`` contacts (n, 9): point, ray origin, direction, from rays that hit at the truth."""
    sensor = SimulatedSensor(model, truth, NOISE, np.random.default_rng(seed))
    sampler = at.CandidateSampler(model, count)
    rays = sampler.draw(truth, np.random.default_rng(seed + 1))
    rows = []
    for o, d in zip(rays.origins, rays.directions, strict=True):
        point = sensor.touch(o, d)
        if point is not None:
            rows.append([*point, *o, *d])
    return np.array(rows)


def session(model: at.ObjectModel, initial: at.Pose) -> at.TouchSession:
    prior = at.PosePrior(initial, np.radians(10.0), 0.02)
    return at.TouchSession(model, initial, prior=prior, seed=1, default_noise=NOISE, check_units=False)


def timing(counts: list[int], sequential_max: int) -> None:
    model = at.ObjectModel.load("potato", scale_to=0.15)
    rows = contacts_of(model, TRUTH, max(counts), seed=0)
    print("| contacts | one batch update | one by one |")
    print("|---|---|---|")
    for n in counts:
        data = rows[:n]
        s = session(model, INITIAL)
        start = time.perf_counter()
        s.add_contacts(data[:, :3], NOISE, origins=data[:, 3:6], directions=data[:, 6:])
        batch = time.perf_counter() - start
        one = "–"
        if n <= sequential_max:
            s = session(model, INITIAL)
            start = time.perf_counter()
            for row in data:
                s.add_contact(row[:3], NOISE, origin=row[3:6], direction=row[6:])
            one = f"{time.perf_counter() - start:.2f} s"
        print(f"| {len(data)} | {batch:.2f} s | {one} |")


def agreement(objects: list[str], runs: int, contacts: int) -> None:
    print()
    print(
        "| object | runs | batch vs one by one: median rotation, position | batch error | one-by-one error |"
    )
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(7)
    for name in objects:
        model = at.ObjectModel.load(name, scale_to=0.15)
        diff_r, diff_t, err_b, err_s = [], [], [], []
        for run in range(runs):
            turn = at.Pose.from_rotvec(rng.normal(scale=0.15, size=3), rng.normal(scale=0.01, size=3))
            truth = at.Pose.from_matrix(turn.matrix @ INITIAL.matrix)
            data = contacts_of(model, truth, contacts * 3, seed=100 + run)[:contacts]
            batch = session(model, INITIAL)
            batch.add_contacts(data[:, :3], NOISE, origins=data[:, 3:6], directions=data[:, 6:])
            single = session(model, INITIAL)
            for row in data:
                single.add_contact(row[:3], NOISE, origin=row[3:6], direction=row[6:])
            b, s = batch.estimate.pose, single.estimate.pose
            diff_r.append(rotation_error_deg(b, s))
            diff_t.append(float(np.linalg.norm(b.translation - s.translation)))
            err_b.append(rotation_error_deg(b, truth))
            err_s.append(rotation_error_deg(s, truth))
        print(
            f"| {name} | {runs} | {np.median(diff_r):.3f} deg, {np.median(diff_t) * 1e3:.3f} mm "
            f"(max {np.max(diff_r):.2f} deg) | {np.median(err_b):.2f} deg | {np.median(err_s):.2f} deg |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="10,100,1000,10000")
    parser.add_argument("--sequential-max", type=int, default=300)
    parser.add_argument("--objects", default="bunny,spot,teapot,potato,crystal")
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--contacts", type=int, default=30)
    args = parser.parse_args()
    timing([int(c) for c in args.counts.split(",")], args.sequential_max)
    agreement(args.objects.split(","), args.runs, args.contacts)


if __name__ == "__main__":
    main()
