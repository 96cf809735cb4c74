"""``mi`` against ``dopt`` on beliefs with K modes, in the same run.

``python benchmarks/bench_mi_modes.py [--object bunny] [--candidates 1000]``

The belief is the ``hypotheses`` estimate after 10 random touches, with K - 1 more
modes added as copies turned by 90, 180 and 270 degrees about z (equal weights):
the cost of ``mi`` grows with the modes, ``dopt`` scores the best one only.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import activetouch as at
from activetouch.estimation.hypotheses import HypothesisFilter
from activetouch.estimation.log import EvidenceLog
from activetouch.estimation.modes import Mode
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.planning.candidates import CandidateSampler
from activetouch.planning.planner import make_planner
from activetouch.sensors import SimulatedSensor, random_touch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="bunny")
    parser.add_argument("--candidates", type=int, default=1000)
    parser.add_argument("--repetitions", type=int, default=15)
    args = parser.parse_args()
    model = at.ObjectModel.load(args.object)
    rng = np.random.default_rng(0)
    truth = at.Pose.from_euler("xyz", [40, -20, 60], [0.0, 0.0, 0.0], degrees=True)
    initial = at.Pose.from_euler("xyz", [55, -5, 45], [0.02, -0.01, 0.03], degrees=True)
    prior = at.PosePrior.uniform(initial, math.radians(30), 0.05)
    bank, log = HypothesisFilter(model, prior, seed=0), EvidenceLog()
    sensor, sampler = SimulatedSensor(model, truth, 0.005, rng), CandidateSampler(model, 1)
    while len(log.contacts) < 10:
        pose = bank.result.pose if bank.result else initial
        if random_touch(sensor, sampler, pose, rng, log) is not None and len(log.contacts) >= 3:
            bank.update(log.touches(0.005))
    belief = bank.result
    assert belief is not None
    print(f"| modes | mi | dopt | mi / dopt |  ({args.object}, {args.candidates} candidates)")
    print("|---|---|---|---|")
    for count in (1, 2, 4):
        turned = [so3.exp(np.array([0.0, 0.0, math.pi / 2 * k])) @ belief.rotation for k in range(count)]
        modes = tuple(
            Mode(quaternion_from_matrix(r), belief.translation, belief.covariance, 0.0, 0.0, 1.0 / count)
            for r in turned
        )
        state = type(belief)(**{**belief.__dict__, "modes": modes})
        planners = {
            n: make_planner(model, n, args.candidates, belief="6d", noise=0.005) for n in ("mi", "dopt")
        }
        times: dict[str, list[float]] = {n: [] for n in planners}
        for planner in planners.values():
            planner.propose(state, log.contacts, np.random.default_rng(0), prior=prior)  # warm caches
        for rep in range(args.repetitions):
            for name, planner in planners.items():
                start = time.perf_counter()
                planner.propose(state, log.contacts, np.random.default_rng(rep), prior=prior)
                times[name].append(time.perf_counter() - start)
        mi, dopt = float(np.median(times["mi"])), float(np.median(times["dopt"]))
        print(f"| {count} | {mi * 1e3:.2f} ms | {dopt * 1e3:.2f} ms | {mi / dopt:.2f} |")


if __name__ == "__main__":
    main()
