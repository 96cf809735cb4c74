"""How often the criteria choose the same touch on the 6-D belief, on the same states.

With equal means and a rank-1 information update, KL, Rényi and Bhattacharyya are
monotone functions of ``γ = gᵀ Σ g`` and so is D-optimality: they rank the
candidates identically (``docs/planning.md``). The planner then weighs the best
candidates by their hit probability, which is not invariant to a monotone change
of the score, so the final choices may differ. This script measures both on states
from seeded episodes of random touches on the bunny (paper protocol):

    python benchmarks/bench_agreement.py --runs 10

Needs the bunny (``ACTIVETOUCH_DATA_DIR``).
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

import activetouch as at
from activetouch.estimation.log import EvidenceLog
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import episode_poses
from activetouch.planning.candidates import CandidateSampler
from activetouch.planning.options import PlannerOptions
from activetouch.planning.planner import NextBestTouch
from activetouch.sensors import SimulatedSensor, random_touch

CRITERIA = ("dopt", "kl", "renyi", "bhattacharyya", "fisher", "wasserstein")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--touches", type=int, default=20)
    parser.add_argument("--candidates", type=int, default=100)
    args = parser.parse_args()
    model = at.ObjectModel.load("bunny")
    config = ExperimentConfig()
    planners = {
        c: NextBestTouch(model, c, args.candidates, options=PlannerOptions(belief="6d")) for c in CRITERIA
    }
    raw: dict[str, list[int]] = {c: [] for c in CRITERIA}
    final: dict[str, list[int]] = {c: [] for c in CRITERIA}
    for run in range(args.runs):
        truth, initial = episode_poses(config, run)
        rng = np.random.default_rng(run)
        sensor = SimulatedSensor(model, truth, config.noise, rng)
        prior = at.PosePrior.uniform(
            initial, math.radians(config.init_rotation_deg), config.init_translation_m
        )
        bank = at.HypothesisFilter(model, prior, seed=run)
        sampler = CandidateSampler(model, 1)
        log = EvidenceLog()
        while len(log.contacts) < args.touches:
            pose = bank.result.pose if bank.result else initial
            if random_touch(sensor, sampler, pose, rng, log) is None or len(log.contacts) < 3:
                continue
            belief = bank.update(log.touches(config.noise))
            points = log.contacts
            if len(points) < 4:
                continue
            for name, planner in planners.items():
                proposal = planner.propose(
                    belief, points, np.random.default_rng([run, len(points)]), prior=prior
                )
                raw[name].append(int(np.argmax(proposal.scores)))
                final[name].append(proposal.index)
    decisions = len(raw["dopt"])
    print(
        f"{decisions} decisions ({args.runs} runs, touches 4..{args.touches}, {args.candidates} candidates)"
    )
    print("| criteria | same best score | same final choice |")
    print("|---|---|---|")
    groups = [("kl", "renyi", "bhattacharyya", "dopt")] + [
        pair for pair in itertools.combinations(CRITERIA, 2)
    ]
    for group in groups:
        same_raw = np.mean([len({raw[c][k] for c in group}) == 1 for k in range(decisions)])
        same_final = np.mean([len({final[c][k] for c in group}) == 1 for k in range(decisions)])
        print(f"| {', '.join(group)} | {same_raw:.0%} | {same_final:.0%} |")


if __name__ == "__main__":
    main()
