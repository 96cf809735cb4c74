"""The ball fingertip against the ideal point probe, with Bullet's touches: the sweeps and their table.

``python benchmarks/bench_fingertip.py run OUT [--runs 30]`` runs paired sweeps (one
folder each, the same seed, so run ``r`` of every sweep has the same true pose, initial
error and first rays): 0.15 m, local ±30° / ±50 mm, dopt and random, 30 touches, on the
bunny and the potato (tuning) and spot and the teapot (held out):

- ``s1-ideal``: the project's own point probe, σ 1 mm;
- ``s1-r5-centre``, ``s1-r10-centre``: Bullet's ball of 5 / 10 mm, its centre given with
  ``probe_radius``; ``s1-r5-front``, ``s1-r10-front``: the ball's front as a point probe;
- ``s5-ideal``, ``s5-r5-centre``, ``s5-r5-front``: the same at σ 5 mm;
- ``s1-r5-normals``: the 5 mm ball with Bullet's normals plus 10° of noise;
- ``s1-r5-criteria``, ``s1-r5-normals-criteria``: dopt, KL, Rényi and Bhattacharyya
  on the bunny and the potato, without and with normals.

``python benchmarks/bench_fingertip.py table OUT`` prints the tables of
``docs/fingertip.md`` from those folders. Needs the ``physics`` extra and the
reference meshes (``ACTIVETOUCH_DATA_DIR``).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

OBJECTS = ("bunny", "potato", "spot", "teapot")
TUNING, HELD_OUT = ("bunny", "potato"), ("spot", "teapot")
CRITERIA_OBJECTS = ("bunny", "potato")


def sweeps(runs: int) -> dict[str, dict[str, Any]]:
    """Every sweep's configuration, by folder name."""
    base = {"objects": OBJECTS, "policies": ("dopt", "random"), "runs": runs}
    out: dict[str, dict[str, Any]] = {}
    for sigma, radii in ((1, (5, 10)), (5, (5,))):
        out[f"s{sigma}-ideal"] = {**base, "noise": sigma / 1000}
        for mm in radii:
            for point in ("centre", "front"):
                out[f"s{sigma}-r{mm}-{point}"] = {
                    **base,
                    "noise": sigma / 1000,
                    "sensor": "bullet",
                    "probe_radius": mm / 1000,
                    "contact_point": point,
                }
    ball = {"noise": 0.001, "sensor": "bullet", "probe_radius": 0.005}
    out["s1-r5-normals"] = {**base, **ball, "normal_noise": math.radians(10)}
    criteria = {"objects": CRITERIA_OBJECTS, "policies": ("dopt", "kl", "renyi", "bhattacharyya"), "runs": 20}
    out["s1-r5-criteria"] = {**criteria, **ball}
    out["s1-r5-normals-criteria"] = {**criteria, **ball, "normal_noise": math.radians(10)}
    return out


def run(out: Path, runs: int, workers: int) -> None:
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.sweep import run_experiment

    for name, settings in sweeps(runs).items():
        folder = out / name
        config = ExperimentConfig(scale_to=0.15, estimators=("hypotheses",), touches=30, **settings)
        start = time.perf_counter()
        report = run_experiment(config, folder, workers=workers, resume=(folder / "results.csv").exists())
        print(
            f"{name}: {report.episodes} episodes, {len(report.failures)} failed, "
            f"{time.perf_counter() - start:.0f} s"
        )


# The table ------------------------------------------------------------------------------


def _rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open(encoding="utf-8") as handle:
        return [r for r in csv.DictReader(handle) if not r["failure"]]


def _episodes(rows: list[dict[str, str]]) -> dict[tuple[str, str, int], dict[int, dict[str, str]]]:
    """Rows by (object, policy, run), then by touch count."""
    out: dict[tuple[str, str, int], dict[int, dict[str, str]]] = defaultdict(dict)
    for r in rows:
        out[(r["object"], r["policy"], int(r["run"]))][int(r["touch"])] = r
    return out


def _success(row: dict[str, str]) -> bool:
    return float(row["rotation_error_deg"]) < 5.0 and float(row["position_error_m"]) < 0.005


def _confident(row: dict[str, str]) -> bool:
    return row["confidence"] != "" and float(row["confidence"]) >= 0.9


def summary(
    episodes: dict[tuple[str, str, int], dict[int, dict[str, str]]], objects: tuple[str, ...], policy: str
) -> dict[str, Any]:
    chosen = {k: v for k, v in episodes.items() if k[0] in objects and k[1] == policy and 30 in v and 15 in v}
    out: dict[str, Any] = {"runs": len(chosen)}
    for touch in (15, 30):
        rows = [v[touch] for v in chosen.values()]
        out[f"rot{touch}"] = (
            float(np.median([float(r["rotation_error_deg"]) for r in rows])) if rows else math.nan
        )
        out[f"success{touch}"] = 100.0 * np.mean([_success(r) for r in rows]) if rows else math.nan
    at30 = [v[30] for v in chosen.values()]
    wins = [r for r in at30 if _success(r)]
    out["confident_of_successes"] = 100.0 * np.mean([_confident(r) for r in wins]) if wins else math.nan
    out["confident_wrong_runs"] = sum(
        any(_confident(r) and float(r["rotation_error_deg"]) > 10.0 for r in v.values())
        for v in chosen.values()
    )
    out["floor30"] = float(np.median([float(r["crb_rotation_deg"]) for r in at30])) if at30 else math.nan
    return out


def paired_success(
    a: dict, b: dict, objects: tuple[str, ...], policy: str, touch: int
) -> tuple[int, int, float]:
    """Runs where only ``a`` / only ``b`` succeeded at ``touch``, and McNemar's exact p."""
    from scipy.stats import binomtest

    only_a = only_b = 0
    for key, ep in a.items():
        if key[0] in objects and key[1] == policy and key in b and touch in ep and touch in b[key]:
            sa, sb = _success(ep[touch]), _success(b[key][touch])
            only_a += sa and not sb
            only_b += sb and not sa
    n = only_a + only_b
    return only_a, only_b, float(binomtest(only_a, n).pvalue) if n else 1.0


def table(out: Path) -> None:
    data = {
        name: _episodes(_rows(out / name)) for name in sweeps(30) if (out / name / "results.csv").exists()
    }
    head = (
        "| contacts | objects | policy | runs | 15: median rot, success | 30: median rot (floor), success | "
        "confident of the successes at 30 | runs confident and > 10° off |"
    )
    for sigma in (1, 5):
        print(f"\n### σ {sigma} mm\n")
        print(head)
        print("|---|---|---|---|---|---|---|---|")
        for name in [
            n for n in data if n.startswith(f"s{sigma}-") and "normals" not in n and "criteria" not in n
        ]:
            for group, objects in (("tuning", TUNING), ("held out", HELD_OUT)):
                for policy in ("dopt", "random"):
                    s = summary(data[name], objects, policy)
                    print(
                        f"| {name} | {group} | {policy} | {s['runs']} | "
                        f"{s['rot15']:.2f}°, {s['success15']:.0f} % | "
                        f"{s['rot30']:.2f}° ({s['floor30']:.2f}°), {s['success30']:.0f} % | "
                        f"{s['confident_of_successes']:.0f} % | {s['confident_wrong_runs']} |"
                    )
    if "s1-r5-normals" in data and "s1-r5-centre" in data:
        print("\n### Normals (10°), the 5 mm ball, σ 1 mm: paired success with and without\n")
        print(
            "| objects | policy | touches | success without → with | only with / only without | McNemar p |"
        )
        print("|---|---|---|---|---|---|")
        for group, objects in (("tuning", TUNING), ("held out", HELD_OUT)):
            for policy in ("dopt", "random"):
                for touch in (15, 30):
                    w = summary(data["s1-r5-normals"], objects, policy)
                    wo = summary(data["s1-r5-centre"], objects, policy)
                    a, b, p = paired_success(
                        data["s1-r5-normals"], data["s1-r5-centre"], objects, policy, touch
                    )
                    print(
                        f"| {group} | {policy} | {touch} | {wo[f'success{touch}']:.0f} % → "
                        f"{w[f'success{touch}']:.0f} % "
                        f"(median {wo[f'rot{touch}']:.2f}° → {w[f'rot{touch}']:.2f}°) | "
                        f"{a} / {b} | {p:.3g} |"
                    )
    for name in ("s1-r5-criteria", "s1-r5-normals-criteria"):
        if name in data:
            criteria_table(out / name, name)


def criteria_table(folder: Path, name: str) -> None:
    from activetouch.report.results import load_results
    from activetouch.report.statistics import agreement, paired_tests

    results = load_results(folder / "results.csv")
    print(f"\n### {name}: how often the criteria choose dopt's ray, and paired tests against dopt\n")
    for criterion, (same, total) in agreement(results).items():
        print(f"- {criterion}: {same} of {total} decisions ({100 * same / max(total, 1):.0f} %)")
    for touch in (15, 30):
        tests = [t for t in paired_tests(results, touch) if "dopt" in (t.a, t.b)]
        for t in tests:
            print(
                f"- {touch} touches, {t.a} vs {t.b}: {t.runs} pairs, "
                f"median difference {t.median_difference:+.3f}°, "
                f"p = {t.p_value:.3g}, Holm p = {t.p_holm:.3g}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("run", "table"))
    parser.add_argument("out", type=Path)
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.what == "run":
        run(args.out, args.runs, args.workers)
    else:
        table(args.out)


if __name__ == "__main__":
    main()
