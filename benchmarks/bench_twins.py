"""Near-twins: global localization on near-symmetric parts. The sweeps and their tables.

``python benchmarks/bench_twins.py run OUT [--runs 15] [--only NAME]`` runs paired sweeps (one
folder each, the same seed): 0.15 m, σ 5 mm, the orientation unknown, the centroid
within ±50 mm, mi, dopt and random, 30 touches, the ``hypotheses`` estimator:

- ``twins``: the defaults (each mode's twins in the bank, ``mi``'s candidates drawn at
  every mode), on the three near-symmetric built-in shapes (tuning) and the teapot
  (held out);
- ``before``: the same runs with twins off and candidates at the estimate only
  (``max_twins=0``, ``mode_candidates=0``: 0.4.0);
- ``others``: the defaults on the bunny and the potato (tuning) and spot (held out);
- ``twins_estimate_only``: ``mi`` on the near-symmetric shapes with the twins but its
  candidates at the estimate only (``mode_candidates=0``);
- ``teapot_mi``: the teapot's ``mi`` at the defaults;
- ``local`` and ``local_before``: the paper's ±30° protocol on the bunny, ``mi``, with
  candidates at every mode and at the estimate only.

``python benchmarks/bench_twins.py table OUT`` prints the tables of ``docs/twins.md``.

``python benchmarks/bench_twins.py library [--runs 8]`` times a library's update against one
object's on the same evidence: the touches of ``reproduce --identify``'s ``mi`` runs
(8 objects, the truth ``run % 8``), replayed update by update into the library's trackers
and into a tracker of the true object alone, in the same run.
Needs the reference meshes (``ACTIVETOUCH_DATA_DIR``) for spot and the teapot.
"""

from __future__ import annotations

import argparse
import csv
import itertools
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
            "hypotheses_options": {"max_twins": 0},
            "planner_options": {"mode_candidates": 0},
        },
        "others": {**base, "objects": ("bunny", "potato", "spot")},
        # mi with the twins but candidates at the estimate only: which change does what.
        "twins_estimate_only": {
            **base,
            "objects": TWINS,
            "policies": ("mi",),
            "planner_options": {"mode_candidates": 0},
        },
        # The teapot's mi at the defaults (mode_candidates 0 since 0.5.0's measurement).
        "teapot_mi": {**base, "objects": ("teapot",), "policies": ("mi",)},
        # The paper's local protocol (±30°, ±50 mm) on the bunny: mi with candidates at every
        # mode, against 0.4.0's (twins never enter with a known orientation).
        "local": {**base, "objects": ("bunny",), "policies": ("mi",), "init_rotation_deg": 30.0},
        "local_before": {
            **base,
            "objects": ("bunny",),
            "policies": ("mi",),
            "init_rotation_deg": 30.0,
            "planner_options": {"mode_candidates": 0},
        },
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


def speed(repeats: int) -> None:
    """The update and the decision with one mode, four modes and eight objects, in one run.

    Medians of ``repeats`` timings, each on a copy of the same state: the bank after
    ``N`` contacts takes its ``N+1``-th; ``mi`` proposes from it. Known-orientation
    banks (a local prior, 12 contacts at σ 2 mm) for one mode; the notched box's
    four-way tie (global, touches that miss the slot) for four; the eight objects of
    ``reproduce --identify``, each its own bank, for the library.
    """
    import copy
    import math

    import activetouch as at
    from activetouch.estimation.evidence import make_touches
    from activetouch.estimation.hypotheses import HypothesisFilter, library_evidence
    from activetouch.estimation.library import library_belief
    from activetouch.experiment.identify import IdentifyConfig, library_models
    from activetouch.planning.library import LibraryPlanner
    from activetouch.planning.planner import make_planner
    from activetouch.tracking.library import RULED_OUT

    def median_time(work: Any) -> float:
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            work()
            times.append(time.perf_counter() - start)
        return float(np.median(times))

    rng = np.random.default_rng(0)
    truth = at.Pose.from_rotvec([0.3, -0.2, 0.5], [0.4, 0.1, 0.2])

    def rays(model: Any, count: int, avoid: Any = None) -> Any:
        centre = truth.apply(model.centroid[None])[0]
        rows: list[Any] = []
        while len(rows) < count:
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            o = centre - 0.3 * d + rng.normal(0.0, 0.02, 3)
            hit = model.cast(o[None], d[None], truth)
            if hit.hit[0] and (avoid is None or not avoid(truth.inverse_apply(hit.locations)[0])):
                rows.append((hit.locations[0] + d * rng.normal(0.0, 0.002), o, d))
        c, o, d = (np.array(x) for x in zip(*rows, strict=True))
        return c, o, d

    out = []
    potato = at.ObjectModel.load("potato", scale_to=0.15)
    c, o, d = rays(potato, 13)
    local = at.PosePrior(truth, math.radians(10.0), 0.01)
    one = HypothesisFilter(potato, local, seed=0)
    one.update(make_touches(c[:12], o[:12], d[:12], noise=0.002))
    all13 = make_touches(c, o, d, noise=0.002)
    out.append(("update, 1 mode (potato, local)", median_time(lambda: copy.copy(one).update(all13))))
    belief1 = copy.copy(one).update(all13)
    mi = make_planner(potato, "mi", 100, belief="6d", noise=0.002)
    out.append(
        (
            "decision mi, 1 mode",
            median_time(lambda: mi.propose(belief1, c, np.random.default_rng(1), prior=local)),
        )
    )

    box = at.ObjectModel.load("notched-box", scale_to=0.15)
    slot = lambda p: -0.05 < p[0] < -0.025 or 0.025 < p[0] < 0.05  # noqa: E731 - the slot and its images
    c, o, d = rays(box, 21, avoid=slot)
    prior = at.PosePrior.unknown_orientation(truth.apply(box.centroid[None])[0], 0.03)
    four = HypothesisFilter(box, prior, seed=1)
    for n in range(5, 21):
        belief4 = four.update(make_touches(c[:n], o[:n], d[:n], noise=0.002))
    all21 = make_touches(c, o, d, noise=0.002)
    out.append(
        (
            f"update, {len(belief4.modes)} modes (notched box, twins)",
            median_time(lambda: copy.copy(four).update(all21)),
        )
    )
    for extra in (0, 100):
        planner = make_planner(box, "mi", 100, belief="6d", noise=0.002, mode_candidates=extra)
        out.append(
            (
                f"decision mi, {len(belief4.modes)} modes, {extra} candidates at the other modes",
                median_time(
                    lambda p=planner: p.propose(belief4, c[:20], np.random.default_rng(1), prior=prior)
                ),
            )
        )

    models = library_models(IdentifyConfig())
    c, o, d = rays(models[3], 13)  # the potato of the library
    banks = [HypothesisFilter(m, local, seed=0) for m in models]
    first = make_touches(c[:12], o[:12], d[:12], noise=0.002)
    for bank in banks:
        bank.update(first)
    out.append(
        (
            "update, 8 objects (one bank each)",
            median_time(lambda: [copy.copy(b).update(all13) for b in banks]),
        )
    )
    beliefs = tuple(copy.copy(b).update(all13) for b in banks)
    out.append(
        (
            "the objects' evidence over every bank's modes (8 objects)",
            median_time(lambda: library_evidence(models, list(beliefs), local, all13)),
        )
    )
    library = library_belief(
        tuple(m.name for m in models),
        beliefs,
        log_evidence=library_evidence(models, list(beliefs), local, all13),
    )
    # As a library updates them: the banks of the objects it all but rules out renew their
    # search only as the contacts grow (HypothesisFilter.update's ruled_out).
    ruled_out = [bool(p < RULED_OUT) for p in library.probabilities]
    out.append(
        (
            f"update, 8 objects, {sum(ruled_out)} ruled out (as a library updates them)",
            median_time(
                lambda: [
                    copy.copy(b).update(all13, ruled_out=r) for b, r in zip(banks, ruled_out, strict=True)
                ]
            ),
        )
    )
    planners = [make_planner(m, "mi", 100, belief="6d", noise=0.002) for m in models]
    lp = LibraryPlanner(planners)
    out.append(
        (
            f"decision mi, 8 objects ({int(np.sum(library.probabilities >= 1e-3))} above 0.001)",
            median_time(lambda: lp.propose(library, c, np.random.default_rng(1), prior=local)),
        )
    )
    base_update, base_decision = out[0][1], out[1][1]
    print(f"| what | median s ({repeats} runs) | against one mode |")
    print("|---|---|---|")
    for name, seconds in out:
        ratio = seconds / (base_decision if name.startswith("decision") else base_update)
        print(f"| {name} | {seconds:.3f} | {ratio:.1f}x |")


def library_speed(runs: int) -> None:
    """Seconds of each update of the 8-object library and of the true object alone, on the
    evidence of ``reproduce --identify``'s ``mi`` runs 0..runs-1, at the same updates."""
    import statistics

    from activetouch.estimation.log import EvidenceLog
    from activetouch.experiment import identify
    from activetouch.tracking import LibraryTracker, Tracker

    config = identify.IdentifyConfig()
    models = identify.library_models(config)
    made: list[Any] = []
    real = identify.LibraryTracker

    def keep(*args: Any, **kwargs: Any) -> Any:
        made.append(real(*args, **kwargs))
        return made[-1]

    identify.LibraryTracker = keep  # type: ignore[misc]  # to read each episode's trackers and log
    library_s: list[float] = []
    alone_s: list[float] = []
    print("| run | truth | updates | library median s | alone median s | ratio |")
    print("|---|---|---|---|---|---|")
    try:
        for run in range(runs):
            made.clear()
            identify._episode(models, config, "mi", run)
            evidence = made[0].trackers[0].log
            spec = made[0].trackers
            truth = run % len(models)

            def tracker(k: int, log: EvidenceLog, spec: Any = spec) -> Tracker:
                t = spec[k]
                return Tracker(
                    t.model,
                    t.prior,
                    estimator="hypotheses",
                    policy="mi",
                    n_candidates=config.candidates,
                    tiqf_options=t.tiqf_options,
                    hypotheses_options=t.hypotheses_options,
                    default_noise=t.default_noise,
                    seed=t.seed,
                    log=log,
                )

            shared = EvidenceLog()
            library = LibraryTracker([tracker(k, shared) for k in range(len(models))], made[0].names)
            alone = tracker(truth, EvidenceLog())
            marks = set(evidence.updates)
            mine: list[float] = []
            its: list[float] = []
            for count, (kind, values) in enumerate(evidence.events(), start=1):
                for log in (shared, alone.log):
                    (log.add_contact if kind == "c" else log.add_miss)(*values)
                if count in marks:
                    begin = time.perf_counter()
                    library.update()
                    mine.append(time.perf_counter() - begin)
                    begin = time.perf_counter()
                    alone.update()
                    its.append(time.perf_counter() - begin)
            library_s += mine
            alone_s += its
            a, b = statistics.median(mine), statistics.median(its)
            name = models[truth].name
            print(f"| {run} | {name} | {len(mine)} | {a:.3f} | {b:.3f} | {a / b:.1f}× |", flush=True)
    finally:
        identify.LibraryTracker = real  # type: ignore[misc]
    a, b = statistics.median(library_s), statistics.median(alone_s)
    print(f"| all | | {len(library_s)} | {a:.3f} | {b:.3f} | {a / b:.1f}× |")
    total, alone_total = sum(library_s), sum(alone_s)
    print(f"totals: library {total:.1f} s, alone {alone_total:.1f} s, {total / alone_total:.1f}×")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("run")
    go.add_argument("out", type=Path)
    go.add_argument("--runs", type=int, default=15)
    go.add_argument("--workers", type=int, default=2)
    go.add_argument("--only")
    show = sub.add_parser("table")
    show.add_argument("out", type=Path)
    fast = sub.add_parser("speed")
    fast.add_argument("--repeats", type=int, default=5)
    lib = sub.add_parser("library")
    lib.add_argument("--runs", type=int, default=8)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.runs, args.workers, args.only)
    elif args.command == "speed":
        speed(args.repeats)
    elif args.command == "library":
        library_speed(args.runs)
    else:
        table(args.out)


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


def _confidence(row: dict[str, str]) -> float:
    return float(row["confidence"]) if row["confidence"] else 0.0


def _mcnemar(a: dict, b: dict, keys: list, touch: int) -> tuple[int, int, float]:
    from scipy.stats import binomtest

    only_a = sum(_success(a[k][touch]) and not _success(b[k][touch]) for k in keys)
    only_b = sum(_success(b[k][touch]) and not _success(a[k][touch]) for k in keys)
    n = only_a + only_b
    return only_a, only_b, float(binomtest(only_a, n).pvalue) if n else 1.0


def table(out: Path) -> None:
    data = {name: _episodes(out / name) for name in sweeps(30) if (out / name / "results.csv").exists()}
    if "twins" in data:
        # 0.5.0's defaults: dopt and random ignore mode_candidates, so the twins sweep's; mi
        # without candidates at other modes (mode_candidates 0 since that measurement).
        defaults = {k: v for k, v in data["twins"].items() if k[1] != "mi"}
        for name in ("twins_estimate_only", "teapot_mi"):
            defaults.update({k: v for k, v in data.get(name, {}).items() if k[1] == "mi"})
        data = {"defaults": defaults, **data}
    print(
        "| sweep | object | policy | runs | success 10 / 20 / 30 | median rotation at 30 | confident at 30 | "
        "confident and > 10° off: runs (rows) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, episodes in data.items():
        objects = sorted({k[0] for k in episodes}, key=lambda o: (o not in TWINS, o))
        for obj in objects:
            for policy in POLICIES:
                eps = [v for k, v in episodes.items() if k[0] == obj and k[1] == policy and 30 in v]
                if not eps:
                    continue
                rates = " / ".join(
                    f"{100 * np.mean([_success(v[t]) for v in eps if t in v]):.0f}" for t in (10, 20, 30)
                )
                rot = np.median([float(v[30]["rotation_error_deg"]) for v in eps])
                conf = 100 * np.mean([_confidence(v[30]) >= 0.9 for v in eps])
                wrong = [
                    (i, t)
                    for i, v in enumerate(eps)
                    for t, r in v.items()
                    if _confidence(r) >= 0.9 and float(r["rotation_error_deg"]) > 10
                ]
                rows = sum(len(v) for v in eps)
                print(
                    f"| {name} | {obj} | {policy} | {len(eps)} | {rates} % | {rot:.1f}° | {conf:.0f} % | "
                    f"{len({i for i, _ in wrong})} ({len(wrong)} of {rows}) |"
                )
    if "defaults" in data and "before" in data:
        print("\nPaired, McNemar on success at 30 touches (only the first / only the second succeeded, p):\n")
        print("| objects | comparison | runs | only first / only second | p |")
        print("|---|---|---|---|---|")
        for group, objects in (("near-symmetric", TWINS), ("teapot", ("teapot",))):
            for policy in POLICIES:
                keys = [k for k in data["defaults"] if k[0] in objects and k[1] == policy]
                keys = [k for k in keys if k in data["before"]]
                keys = [k for k in keys if 30 in data["defaults"][k] and 30 in data["before"][k]]
                a, b, p = _mcnemar(data["defaults"], data["before"], keys, 30)
                print(f"| {group} | {policy}: 0.5.0 vs 0.4.0 | {len(keys)} | {a} / {b} | {p:.2g} |")
            if "twins" in data:
                keys = [
                    k for k in data["twins"] if k[0] in objects and k[1] == "mi" and k in data["defaults"]
                ]
                a, b, p = _mcnemar(data["twins"], data["defaults"], keys, 30)
                what = "mi: candidates at every mode vs at the estimate"
                print(f"| {group} | {what} | {len(keys)} | {a} / {b} | {p:.2g} |")
            for name in ("defaults", "before"):
                eps = data[name]
                keys = [k for k in eps if k[0] in objects and k[1] == "mi" and (k[0], "dopt", k[2]) in eps]
                keys = [k for k in keys if 30 in eps[k] and 30 in eps[(k[0], "dopt", k[2])]]
                dopt = {k: eps[(k[0], "dopt", k[2])] for k in keys}
                a, b, p = _mcnemar(eps, dopt, keys, 30)
                print(f"| {group} | {name}: mi vs dopt | {len(keys)} | {a} / {b} | {p:.2g} |")
    if "defaults" in data:
        eps = data["defaults"]
        print("\nTouches until right for good (right then and at every later touch), near-symmetric parts:\n")
        print("| policy | runs right at 30 | median touches (quartiles) |")
        print("|---|---|---|")
        for policy in POLICIES:
            firsts = []
            for k, v in eps.items():
                if k[0] in TWINS and k[1] == policy and 30 in v and _success(v[30]):
                    t = 30
                    while t - 1 in v and _success(v[t - 1]):
                        t -= 1
                    firsts.append(t)
            if firsts:
                q = np.percentile(firsts, [25, 50, 75])
                print(f"| {policy} | {len(firsts)} | {q[1]:.0f} ({q[0]:.0f}-{q[2]:.0f}) |")
        print("\nReliability of the confidence on the near-symmetric parts (every touch, every policy):\n")
        print("| object | confidence | 0.5.0: rows, mean, right | 0.4.0: rows, mean, right |")
        print("|---|---|---|---|")
        edges = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0001)
        for obj in TWINS:
            for lo, hi in itertools.pairwise(edges):
                cells = []
                for name in ("defaults", "before"):
                    rows = [r for k, v in data.get(name, {}).items() if k[0] == obj for r in v.values()]
                    inside = [r for r in rows if lo <= _confidence(r) < hi]
                    if inside:
                        right = 100 * np.mean([_success(r) for r in inside])
                        mean = np.mean([_confidence(r) for r in inside])
                        cells.append(f"{len(inside)}, {mean:.2f}, {right:.0f} %")
                    else:
                        cells.append("–")
                print(f"| {obj} | [{lo:g}, {min(hi, 1):g}) | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
