"""The stop rule: is a robot that stops at the first confident estimate as right as it is told?

``python benchmarks/bench_stop.py run OUT [--only NAME ...] [--hypotheses JSON] [--planner JSON]
[--runs N]`` runs paired sweeps (one folder each, the same seed: run ``r`` of every sweep has the same
true pose, initial error and first rays), hypotheses only, at 0.15 m:

- ``point-local``, ``point-global``: the project's point probe, σ 1 mm, 30 runs;
- ``ball-local``, ``ball-global``: Bullet's 5 mm ball (its centre given), σ 1 mm, 15 runs;
- ``s05``, ``s2``, ``s5``: the point probe locally at σ 0.5, 2 and 5 mm, 15 runs;
- ``s5-global``: σ 5 mm from no orientation, 15 runs;
- ``table``: resting on a table (its prior), 20 touches, 15 runs;
- ``false``: 10 % false contacts, 15 runs;
- ``held-out``: spot and the teapot, local and global, 15 runs (reported, never tuned on).

Local runs use dopt from ±30° / ±50 mm, global ones mi from no orientation. The objects
are the bunny and the built-in shapes (near-twins, flats, a thin plate). ``--hypotheses``
passes :class:`~activetouch.HypothesesOptions` fields to every sweep (``'{"recheck": 0}'``
gives the estimator without the renewed search at the crossing), ``--planner`` the
planner's (``'{"edge_margin": 2}'``).

``python benchmarks/bench_stop.py table OUT [OTHER]`` prints the stop-rule tables per
object from those folders, and with a second folder the paired counts;
``python benchmarks/bench_stop.py compare OUT BEFORE`` the one-row-per-sweep table of
``docs/stop.md``; ``python benchmarks/bench_stop.py time`` the median seconds per episode;
``python benchmarks/bench_stop.py replicate OBJECT RUN TOUCHES NOISE`` the NEES of one
episode's rays touched again with fresh noise (is a fixed set of rays calibrated?).
Needs the ``physics`` extra for the ball's sweeps.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

OBJECTS = ("bunny", "potato", "notched-box", "crystal", "flatted-cylinder", "holed-plate")
FEW = ("potato", "notched-box", "crystal", "flatted-cylinder")
HELD_OUT = ("spot", "teapot")
LOCAL = {"policies": ("dopt",)}
GLOBAL = {"policies": ("mi",), "init_rotation_deg": 180.0, "random_touches": 5}


def sweeps() -> dict[str, dict[str, Any]]:
    """Every sweep's configuration, by folder name."""
    ball = {"sensor": "bullet", "probe_radius": 0.005}
    out: dict[str, dict[str, Any]] = {
        "point-local": {**LOCAL, "objects": OBJECTS, "runs": 30, "noise": 0.001},
        "point-global": {**GLOBAL, "objects": OBJECTS, "runs": 30, "noise": 0.001},
        "ball-local": {**LOCAL, **ball, "objects": FEW, "runs": 15, "noise": 0.001},
        "ball-global": {**GLOBAL, **ball, "objects": FEW, "runs": 10, "noise": 0.001},
        "s05": {**LOCAL, "objects": FEW, "runs": 15, "noise": 0.0005},
        "s2": {**LOCAL, "objects": FEW, "runs": 15, "noise": 0.002},
        "s5": {**LOCAL, "objects": FEW, "runs": 15, "noise": 0.005},
        "s5-global": {**GLOBAL, "objects": FEW, "runs": 15, "noise": 0.005},
        "table": {**GLOBAL, "objects": FEW, "runs": 15, "noise": 0.001, "table": True, "touches": 20},
        "false": {**LOCAL, "objects": FEW, "runs": 15, "noise": 0.001, "false_contacts": 0.1},
        "held-out-local": {**LOCAL, "objects": HELD_OUT, "runs": 15, "noise": 0.001},
        "held-out-global": {**GLOBAL, "objects": HELD_OUT, "runs": 15, "noise": 0.001},
    }
    for settings in out.values():
        if settings.get("table"):
            settings.pop("init_rotation_deg")
    return out


def run(
    out: Path,
    only: list[str],
    workers: int,
    hypotheses: dict[str, Any],
    runs: int | None = None,
    planner: dict[str, Any] | None = None,
) -> None:
    from activetouch import PlannerOptions
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.sweep import run_experiment

    for name, settings in sweeps().items():
        if only and name not in only:
            continue
        folder = out / name
        if runs is not None:
            settings["runs"] = runs  # runs 0..r-1 of a sweep are the same whatever their number
        config = ExperimentConfig(
            scale_to=0.15,
            estimators=("hypotheses",),
            touches=settings.pop("touches", 30),
            hypotheses_options=hypotheses,
            planner_options=PlannerOptions.build(**(planner or {})),
            **settings,
        )
        start = time.perf_counter()
        report = run_experiment(config, folder, workers=workers, resume=(folder / "results.csv").exists())
        took = time.perf_counter() - start
        print(f"{name}: {report.episodes} episodes, {len(report.failures)} failed, {took:.0f} s")


# The tables -----------------------------------------------------------------------------


def _median(values: list[int]) -> float:
    return float(sorted(values)[len(values) // 2]) if values else math.nan


def table(out: Path, other: Path | None) -> None:
    from activetouch.report.results import load_results
    from activetouch.report.stops import run_stops, stop_rows

    for name in sweeps():
        if not (out / name / "results.csv").exists():
            continue
        results = load_results(out / name)
        print(f"\n### {name}\n")
        print(
            "| object | c | stopped | touches (IQR) | success at stop (95 % Wilson) "
            "| stops > 10° | runs ever confident > 10° |"
        )
        print("|---|---|---|---|---|---|---|")
        for s in stop_rows(results):
            lo, hi = s.success_interval[1:]
            rate = f"{s.successes}/{s.stopped} ({100 * lo:.0f}-{100 * hi:.0f} %)" if s.stopped else "-"
            med, q1, q3 = s.touches
            touches = f"{med:.0f} ({q1:.0f}-{q3:.0f})" if s.stopped else "-"
            print(
                f"| {s.object} | {s.threshold} | {s.stopped}/{s.runs} | {touches} | {rate} "
                f"| {s.wrong} | {s.ever_wrong} |"
            )
        if other is not None and (other / name / "results.csv").exists():
            before = {(s.object, s.run, s.threshold): s for s in run_stops(load_results(other / name))}
            after = {(s.object, s.run, s.threshold): s for s in run_stops(results)}
            for c in (0.9, 0.99):
                pairs = [(before[k], after[k]) for k in after if k[2] == c and k in before]
                wrong_b = sum(b.stopped and not b.success for b, _ in pairs)
                wrong_a = sum(a.stopped and not a.success for _, a in pairs)
                stop_b = [b.touch for b, _ in pairs if b.touch is not None]
                stop_a = [a.touch for _, a in pairs if a.touch is not None]
                ever_b = sum(b.ever_wrong for b, _ in pairs)
                ever_a = sum(a.ever_wrong for _, a in pairs)
                print(
                    f"\npaired at c={c}: wrong stops {wrong_b}/{len(stop_b)} -> {wrong_a}/{len(stop_a)}; "
                    f"median touches to stop {_median(stop_b)} -> {_median(stop_a)}; "
                    f"ever confident > 10°: {ever_b} -> {ever_a}"
                )


def _final(results: object) -> tuple[int, int, int, int]:
    """At each run's last touch: runs, successes, and the successes that were confident (>= 0.9)."""
    from activetouch.report.metrics import success

    cols = results.columns  # type: ignore[attr-defined]
    last: dict[tuple[str, int], int] = {}
    for i, key in enumerate(zip(cols["object"].tolist(), cols["run"].astype(int).tolist(), strict=True)):
        if key not in last or cols["touch"][i] > cols["touch"][last[key]]:
            last[key] = i
    index = list(last.values())
    good = success(cols["rotation_error_deg"][index], cols["position_error_m"][index])
    sure = cols["confidence"][index] >= 0.9
    return len(index), int(good.sum()), int((good & sure).sum()), int(sure.sum())


def compare(out: Path, before: Path) -> None:
    """One row per sweep, before -> after, for the closing tables of docs/stop.md."""
    from activetouch.report.results import load_results
    from activetouch.report.statistics import wilson_interval
    from activetouch.report.stops import run_stops

    print(
        "| sweep | runs | c | success at the stop, before → after (95 % Wilson of after) "
        "| ever confident > 10° | median touches to the stop | success at the end | confident of those |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name in sweeps():
        if not ((out / name / "results.csv").exists() and (before / name / "results.csv").exists()):
            continue
        a_res, b_res = load_results(out / name), load_results(before / name)
        fa, fb = _final(a_res), _final(b_res)
        for c in (0.9, 0.99):
            a = [s for s in run_stops(a_res, (c,))]
            b = [s for s in run_stops(b_res, (c,))]
            sa, sb = [s for s in a if s.stopped], [s for s in b if s.stopped]
            wa, wb = sum(s.success for s in sa), sum(s.success for s in sb)
            _, lo, hi = wilson_interval(wa, len(sa))
            rate_a = f"{100 * wa / len(sa):.0f} %" if sa else "–"
            rate_b = f"{100 * wb / len(sb):.0f} %" if sb else "–"
            ever_b, ever_a = sum(s.ever_wrong for s in b), sum(s.ever_wrong for s in a)
            touches_b = _median([s.touch for s in sb if s.touch])
            touches_a = _median([s.touch for s in sa if s.touch])
            print(
                f"| {name} | {len(a)} | {c:g} | {wb}/{len(sb)} ({rate_b}) → {wa}/{len(sa)} ({rate_a}; "
                f"{100 * lo:.0f}-{100 * hi:.0f} %) | {ever_b} → {ever_a} | {touches_b:g} → {touches_a:g} "
                f"| {fb[1]}/{fb[0]} → {fa[1]}/{fa[0]} | {fb[2]}/{fb[1]} → {fa[2]}/{fa[1]} |"
            )


def episode_seconds(
    objects: tuple[str, ...], start: dict[str, Any], runs: int = 3, **settings: Any
) -> list[float]:
    """Seconds of each 30-touch episode, σ 1 mm, point probe, hypotheses: ``runs`` runs of each
    object, in this process after one warm-up episode (compiled code, caches). ``settings``
    are further :class:`ExperimentConfig` fields (``scale_to``, ``hypotheses_options``, ``probe_radius``)."""
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.episode import run_episode
    from activetouch.experiment.sweep import _model_for

    seconds: list[float] = []
    for obj in objects:
        config = ExperimentConfig(
            object=obj, runs=runs, noise=0.001, estimators=("hypotheses",), **start, **settings
        )
        model = _model_for(config, obj)
        if not seconds:
            run_episode(model, config, config.policies[0], 0, "hypotheses")
        for run in range(runs):
            begin = time.perf_counter()
            run_episode(model, config, config.policies[0], run, "hypotheses")
            seconds.append(time.perf_counter() - begin)
    return seconds


def timing() -> None:
    """Median seconds per episode (:func:`episode_seconds`) on the bunny, the potato, the
    notched box and the holed plate at 0.15 m, local (dopt) and from no orientation (mi).
    Run it with each version on a quiet machine."""
    import statistics

    for start in (LOCAL, GLOBAL):
        seconds = episode_seconds(("bunny", "potato", "notched-box", "holed-plate"), start, scale_to=0.15)
        where = "global" if start is GLOBAL else "local"
        print(f"{where}: median {statistics.median(seconds):.3f} s per episode over {len(seconds)}")


def replicate(obj: str, run: int, touches: int, noise: float, draws: int) -> None:
    """The NEES of a fixed set of rays: the first ``touches`` contacts' rays of a local dopt
    episode (``run``), touched again at the truth with fresh noise ``draws`` times, each
    refined from the truth; with a calibrated Gaussian, χ²₆ (above 12.59 in 5 %)."""
    import dataclasses

    import numpy as np

    import activetouch as at
    from activetouch.estimation.evidence import make_touches
    from activetouch.estimation.hypotheses import _refine
    from activetouch.estimation.likelihood import Likelihood
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.episode import episode_poses, episode_tracker
    from activetouch.geometry import so3

    config = ExperimentConfig(
        objects=(obj,), scale_to=0.15, estimators=("hypotheses",), policies=("dopt",),
        runs=run + 1, touches=touches, noise=noise,
    )  # fmt: skip
    model = at.ObjectModel.load(obj, scale_to=0.15)
    tracker = episode_tracker(model, config, "dopt", run, "hypotheses")
    truth, _ = episode_poses(config, run, model)
    seen = tracker.log.touches(noise)
    bank = tracker.estimator.bank
    hits = model.cast(seen.origins, seen.directions, truth)
    rng = np.random.default_rng(0)
    nees = []
    for _ in range(draws):
        contacts = hits.locations + rng.normal(scale=noise, size=hits.locations.shape)
        again = make_touches(contacts, seen.origins, seen.directions, noise=noise)
        misses = {"miss_origins": seen.miss_origins, "miss_directions": seen.miss_directions}
        again = dataclasses.replace(again, **misses)
        like = Likelihood(model, bank.prior, again, bank.options, 0.0)
        u_truth = truth.translation + truth.rotation @ like.centroid
        rot, u, lin, _ = _refine(like, truth.rotation[None], u_truth[None], 60, use_rays=True)
        error = np.concatenate([so3.log(truth.rotation @ rot[0].T), u_truth - u[0]])
        nees.append(float(error @ lin.a[0] @ error))
    values = np.array(nees)
    print(
        f"{obj} run {run}, {touches} touches, σ {noise * 1e3:g} mm, {draws} draws: NEES median "
        f"{np.median(values):.2f} (χ²₆ 5.35); above 12.59 {np.mean(values > 12.59):.3f} (0.05), "
        f"above 16.81 {np.mean(values > 16.81):.3f} (0.01)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--only", nargs="*", default=[])
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--hypotheses", type=json.loads, default={})
    r.add_argument("--planner", type=json.loads, default={})
    r.add_argument("--runs", type=int, default=None, help="runs per object instead of each sweep's own")
    t = sub.add_parser("table")
    t.add_argument("out", type=Path)
    t.add_argument("other", type=Path, nargs="?")
    sub.add_parser("time")
    c = sub.add_parser("compare")
    c.add_argument("out", type=Path)
    c.add_argument("before", type=Path)
    rep = sub.add_parser("replicate")
    rep.add_argument("object")
    rep.add_argument("run", type=int)
    rep.add_argument("touches", type=int)
    rep.add_argument("noise", type=float, help="metres")
    rep.add_argument("--draws", type=int, default=200)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.only, args.workers, args.hypotheses, args.runs, args.planner)
    elif args.command == "time":
        timing()
    elif args.command == "compare":
        compare(args.out, args.before)
    elif args.command == "replicate":
        replicate(args.object, args.run, args.touches, args.noise, args.draws)
    else:
        table(args.out, args.other)


if __name__ == "__main__":
    main()
