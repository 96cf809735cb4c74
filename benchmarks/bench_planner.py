"""Next-best-touch decision latency for every criterion, batched against a Python loop.

``python benchmarks/bench_planner.py [--candidates 100,1000,10000] [--object bunny]``.
The same numbers for one criterion: ``activetouch bench --json``.
"""

from __future__ import annotations

import argparse
import json

from activetouch import ObjectModel
from activetouch.cli.latency import decision_latency
from activetouch.planning.criteria import CRITERIA


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--object", default="bunny")
    parser.add_argument("--candidates", default="1000")
    parser.add_argument("--repetitions", type=int, default=30)
    parser.add_argument("--json", help="also write the reports to this file")
    args = parser.parse_args()
    model = ObjectModel.load(args.object)
    counts = [int(c) for c in args.candidates.split(",")]
    reports = {}
    print("| criterion | candidates | total | lookahead | scoring | python loop | speedup |")
    print("|---|---|---|---|---|---|---|")
    for criterion in CRITERIA:
        report = decision_latency(
            model, counts, criterion=criterion, repetitions=args.repetitions, loop_budget_s=5
        )
        reports[criterion] = report
        for count, row in report["results"].items():
            print(
                f"| {criterion} | {count} | {row['median_s'] * 1e3:.2f} ms"
                f" | {row['lookahead_median_s'] * 1e3:.2f} ms"
                f" | {row['scoring_median_s'] * 1e3:.2f} ms | {row['loop_median_s'] * 1e3:.1f} ms"
                f" | {row['speedup']:.0f}x |"
            )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(reports, handle, indent=2)


if __name__ == "__main__":
    main()
