"""Real scenes: false contacts, and an object on a table. The sweeps and their tables.

``python benchmarks/bench_scenes.py run OUT [--runs 15]`` runs paired sweeps (one folder
each, the same seed): 0.15 m, the bunny and the potato (tuning), spot and the teapot
(held out), the ``hypotheses`` estimator:

- ``fc{σ}_{share}_e{ε}``: local ±30° / ±50 mm, dopt and random, 30 touches, contact
  noise σ (2 and 5 mm), ``share`` of the policy's touches false (0, 10 %, 20 %; stopped
  at a uniform depth before the object), the outlier model at ``ε`` (0: off; 0.02, the
  default). σ 5 mm runs the clean and 10 % sweeps only.
- ``table`` and ``table_ignored``: the object resting on the plane z = 0 in a stable
  pose, its centroid anywhere over 0.3 m × 0.3 m, Bullet's touches with a 5 mm ball,
  σ 1 mm, mi, dopt and random, 20 touches; with the table known to the estimator and the
  planner, and ignored (the whole of SO(3), rays through the table allowed).

``python benchmarks/bench_scenes.py table OUT`` prints the tables of ``docs/scenes.md``
from those folders. Needs the ``physics`` extra and the reference meshes
(``ACTIVETOUCH_DATA_DIR``).
"""

from __future__ import annotations

import argparse
import csv
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

OBJECTS = ("bunny", "potato", "spot", "teapot")
GROUPS = {"tuning": ("bunny", "potato"), "held out": ("spot", "teapot")}
SHARES = ("0", "0.1", "0.2")
RATES = ("0", "0.02")


def sweeps(runs: int) -> dict[str, dict[str, Any]]:
    """Every sweep's configuration, by folder name."""
    out: dict[str, dict[str, Any]] = {}
    base = {"objects": OBJECTS, "policies": ("dopt", "random"), "runs": runs, "touches": 30}
    for sigma, shares in ((2, SHARES), (5, SHARES[:2])):
        for share in shares:
            for rate in RATES:
                out[f"fc{sigma}_{share}_e{rate}"] = {
                    **base,
                    "noise": sigma / 1000,
                    "false_contacts": float(share),
                    "hypotheses_options": {"outlier_rate": float(rate)},
                }
    table = {
        "objects": OBJECTS,
        "policies": ("mi", "dopt", "random"),
        "runs": runs,
        "touches": 20,
        "noise": 0.001,
        "table": True,
        "sensor": "bullet",
        "probe_radius": 0.005,
    }
    out["table"] = table
    out["table_ignored"] = {**table, "table_prior": False}
    return out


def run(out: Path, runs: int, workers: int) -> None:
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.sweep import run_experiment

    for name, settings in sweeps(runs).items():
        folder = out / name
        config = ExperimentConfig(scale_to=0.15, estimators=("hypotheses",), **settings)
        start = time.perf_counter()
        report = run_experiment(config, folder, workers=workers, resume=(folder / "results.csv").exists())
        print(
            f"{name}: {report.episodes} episodes, {len(report.failures)} failed, "
            f"{time.perf_counter() - start:.0f} s"
        )


# The tables -------------------------------------------------------------------------------


def _episodes(folder: Path) -> dict[tuple[str, str, int], dict[int, dict[str, str]]]:
    """Rows by (object, policy, run), then by touch count."""
    out: dict[tuple[str, str, int], dict[int, dict[str, str]]] = defaultdict(dict)
    with (folder / "results.csv").open(encoding="utf-8") as handle:
        for r in csv.DictReader(handle):
            if not r["failure"]:
                out[(r["object"], r["policy"], int(r["run"]))][int(r["touch"])] = r
    return out


def _success(row: dict[str, str]) -> bool:
    return float(row["rotation_error_deg"]) < 5.0 and float(row["position_error_m"]) < 0.005


def _confident(row: dict[str, str]) -> bool:
    return row["confidence"] != "" and float(row["confidence"]) >= 0.9


def _chosen(episodes: dict, objects: tuple[str, ...], policy: str) -> dict:
    return {k: v for k, v in episodes.items() if k[0] in objects and k[1] == policy}


def summary(
    episodes: dict, objects: tuple[str, ...], policy: str, touches: tuple[int, ...]
) -> dict[str, Any]:
    chosen = _chosen(episodes, objects, policy)
    last = max(touches)
    out: dict[str, Any] = {"runs": len(chosen)}
    for touch in touches:
        rows = [v[touch] for v in chosen.values() if touch in v]
        out[f"rot{touch}"] = (
            float(np.median([float(r["rotation_error_deg"]) for r in rows])) if rows else np.nan
        )
        out[f"success{touch}"] = 100.0 * float(np.mean([_success(r) for r in rows])) if rows else np.nan
    final = [v[last] for v in chosen.values() if last in v]
    out["confident"] = 100.0 * float(np.mean([_confident(r) for r in final])) if final else np.nan
    wrong = [
        (k, t)
        for k, v in chosen.items()
        for t, r in v.items()
        if _confident(r) and float(r["rotation_error_deg"]) > 10
    ]
    out["wrong_runs"] = len({k for k, _ in wrong})
    out["wrong_rows"] = len(wrong)
    out["rows"] = sum(len(v) for v in chosen.values())
    false = sum(int(r["false_contacts"] or 0) for r in final)
    flagged = sum(int(r["outliers"] or 0) for r in final)
    caught = sum(int(r["outliers_caught"] or 0) for r in final)
    out["false"], out["flagged"], out["caught"] = false, flagged, caught
    out["misses"] = float(np.mean([sum(int(r["missed_rays"]) for r in v.values()) for v in chosen.values()]))
    return out


def paired(a: dict, b: dict, objects: tuple[str, ...], policy: str, touch: int) -> tuple[int, int, float]:
    """Runs where only ``a`` / only ``b`` succeeded at ``touch``, and McNemar's exact p."""
    from scipy.stats import binomtest

    only_a = only_b = 0
    for key, ep in _chosen(a, objects, policy).items():
        if key in b and touch in ep and touch in b[key]:
            sa, sb = _success(ep[touch]), _success(b[key][touch])
            only_a += sa and not sb
            only_b += sb and not sa
    n = only_a + only_b
    return only_a, only_b, float(binomtest(only_a, n).pvalue) if n else 1.0


def _ratio(part: int, whole: int) -> str:
    return f"{part}/{whole} = {100 * part / whole:.0f} %" if whole else "–"


def table(out: Path) -> None:
    data = {name: _episodes(out / name) for name in sweeps(30) if (out / name / "results.csv").exists()}
    for sigma in (2, 5):
        print(f"\n### False contacts, σ {sigma} mm\n")
        print(
            "| objects | policy | false | model | 15: success (median) | 30: success (median) | "
            "confident at 30 | runs (rows) confident and > 10° off | recall | precision |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for group, objects in GROUPS.items():
            for policy in ("dopt", "random"):
                for share in SHARES:
                    for rate in RATES:
                        name = f"fc{sigma}_{share}_e{rate}"
                        if name not in data:
                            continue
                        s = summary(data[name], objects, policy, (15, 30))
                        model = "off" if rate == "0" else f"ε {rate}"
                        at = " | ".join(f"{s[f'success{t}']:.0f} % ({s[f'rot{t}']:.2f}°)" for t in (15, 30))
                        wrong = f"{s['wrong_runs']} ({s['wrong_rows']} of {s['rows']})"
                        found = f"{_ratio(s['caught'], s['false'])} | {_ratio(s['caught'], s['flagged'])}"
                        print(
                            f"| {group} | {policy} | {float(share):.0%} | {model} | {at} | "
                            f"{s['confident']:.0f} % | {wrong} | {found} |"
                        )
        print(f"\nσ {sigma} mm, paired against the clean runs with the same model (McNemar on success):\n")
        print("| objects | policy | model | false | touches | clean → false | only clean / only false | p |")
        print("|---|---|---|---|---|---|---|---|")
        for group, objects in GROUPS.items():
            for policy in ("dopt", "random"):
                for rate in RATES:
                    clean = data.get(f"fc{sigma}_0_e{rate}")
                    for share in SHARES[1:]:
                        dirty = data.get(f"fc{sigma}_{share}_e{rate}")
                        if clean is None or dirty is None:
                            continue
                        for touch in (15, 30):
                            a = summary(clean, objects, policy, (touch,))[f"success{touch}"]
                            b = summary(dirty, objects, policy, (touch,))[f"success{touch}"]
                            x, y, p = paired(clean, dirty, objects, policy, touch)
                            model = "off" if rate == "0" else f"ε {rate}"
                            print(
                                f"| {group} | {policy} | {model} | {float(share):.0%} | {touch} | "
                                f"{a:.0f} → {b:.0f} % ({b - a:+.0f}) | {x} / {y} | {p:.2g} |"
                            )
    if "table" in data:
        print("\n### On a table, orientation unknown, Bullet's 5 mm ball, σ 1 mm\n")
        print(
            "| prior | objects | policy | runs | 10: success (median) | 15 | 20 | confident at 20 | "
            "runs (rows) confident and > 10° off | missed rays per run |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for name in ("table", "table_ignored"):
            if name not in data:
                continue
            for group, objects in GROUPS.items():
                for policy in ("mi", "dopt", "random"):
                    s = summary(data[name], objects, policy, (10, 15, 20))
                    cells = " | ".join(
                        f"{s[f'success{t}']:.0f} % ({s[f'rot{t}']:.2f}°)" for t in (10, 15, 20)
                    )
                    prior = "the table" if name == "table" else "ignored (SO(3))"
                    print(
                        f"| {prior} | {group} | {policy} | {s['runs']} | {cells} | {s['confident']:.0f} % | "
                        f"{s['wrong_runs']} ({s['wrong_rows']} of {s['rows']}) | {s['misses']:.1f} |"
                    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("run", help="run the sweeps")
    go.add_argument("out", type=Path)
    go.add_argument("--runs", type=int, default=15)
    go.add_argument("--workers", type=int, default=2)
    show = sub.add_parser("table", help="print the tables")
    show.add_argument("out", type=Path)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.runs, args.workers)
    else:
        table(args.out)


if __name__ == "__main__":
    main()
