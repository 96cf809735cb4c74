"""``activetouch reproduce`` and ``activetouch benchmark``: simulated sweeps, their results and report.

Both are one sweep (:func:`~activetouch.experiment.sweep.run_experiment`) with
different defaults: ``reproduce`` the paper's experiment on the bunny, ``benchmark``
five objects, every criterion and 100 runs. Every default not named here is
:class:`~activetouch.experiment.config.ExperimentConfig`'s.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from ..errors import InputError
from .bench import BENCHMARK_OBJECTS
from .common import (
    EXIT_FAILED_EPISODES,
    EXIT_INTERRUPTED,
    EXIT_OK,
    add_option_flags,
    comma_names,
    given_options,
    load_model,
)

__all__ = ["GLOBAL_PRESET", "add_parsers"]


def add_parsers(sub: Any) -> None:
    """Add ``reproduce`` and ``benchmark`` to the subcommands."""
    from ..experiment.config import DEFAULT_POLICIES
    from ..planning.criteria import CRITERIA

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's simulated experiment and write results, figures and a summary",
        description="Simulated touches from a random initial pose error; errors against touches per policy.",
    )
    _add_sweep_arguments(
        rep, runs=None, out="results", policies=DEFAULT_POLICIES, objects=None, scale_to=None
    )
    rep.add_argument(
        "--identify",
        action="store_true",
        help=(
            "which object is it: each run touches one object of a library (--objects; default the five "
            "benchmark objects and three near-twins of them, NAME-clipped), orientation unknown, one bank "
            "per object; mi and random, 16 runs, 20 touches, 0.15 m, out identify (options given "
            "explicitly still win); writes identify.csv and identify.md"
        ),
    )
    rep.set_defaults(preset_parser=rep)
    ben = sub.add_parser(
        "benchmark",
        help="the standard benchmark: five objects at 0.15 m, both estimators, every criterion and random",
        description=(
            "One resumable sweep over bunny, spot, teapot, potato and crystal (scaled to 0.15 m), both "
            "estimators, random and every criterion, 30 touches; locally with --workers or on a Dask "
            "cluster with --scheduler. Same options as reproduce, other defaults."
        ),
    )
    _add_sweep_arguments(
        ben,
        runs=100,
        out="benchmark",
        policies=(*sorted(CRITERIA), "random"),
        objects=BENCHMARK_OBJECTS,
        scale_to=0.15,
    )
    ben.add_argument(
        "--global",
        dest="global_preset",
        action="store_true",
        help=(
            "global localization: orientation unknown (uniform on SO(3)), centroid in a ±init-translation-m "
            "box; hypotheses with mi, dopt and random, 5 random touches, 50 touches, out benchmark-global "
            "(options given explicitly still win)"
        ),
    )
    ben.set_defaults(preset_parser=ben)


def _config_default(name: str) -> Any:
    """The default of an :class:`ExperimentConfig` field: the one home of every sweep default."""
    from ..experiment.config import ExperimentConfig

    (found,) = (f for f in fields(ExperimentConfig) if f.name == name)
    return found.default


def _estimators(text: str) -> tuple[str, ...]:
    from ..estimation.estimators import ESTIMATORS

    names = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [n for n in names if n not in ESTIMATORS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"expected a comma list of {', '.join(ESTIMATORS)}; got {text!r}")
    return names


#: ``benchmark --global``: the settings of global localization that differ from the benchmark's.
GLOBAL_PRESET: dict[str, Any] = {
    "init_rotation_deg": 180.0,
    "estimators": ("hypotheses",),
    "policies": ("mi", "dopt", "random"),
    "touches": 50,
    "random_touches": 5,
    "out": "benchmark-global",
}


def _apply_preset(args: argparse.Namespace, preset: dict[str, Any]) -> None:
    """Set every option of ``preset`` that the user left at the parser's default."""
    parser = args.preset_parser
    for name, value in preset.items():
        if getattr(args, name) == parser.get_default(name):
            setattr(args, name, value)


def sweep_config(args: argparse.Namespace) -> Any:
    """The :class:`~activetouch.experiment.config.ExperimentConfig` that ``reproduce`` and
    ``benchmark`` arguments describe (checked; nothing is loaded or run)."""
    from ..estimation.bank_options import HypothesesOptions
    from ..estimation.tiqf import TIQFOptions
    from ..experiment.config import ExperimentConfig
    from ..planning.options import PlannerOptions

    objects = tuple(args.objects) if args.objects else ()
    return ExperimentConfig(
        object=args.object,
        objects=objects,
        scale_to=args.scale_to,
        policies=args.policies,
        estimators=args.estimators,
        runs=args.runs,
        touches=args.touches,
        candidates=args.candidates,
        noise=args.noise,
        init_rotation_deg=args.init_rotation_deg,
        init_translation_m=args.init_translation_m,
        random_touches=args.random_touches,
        seed=args.seed,
        sensor=args.sensor,
        probe_radius=args.probe_radius,
        contact_point=args.contact_point,
        normal_noise=None if args.normal_noise_deg is None else math.radians(args.normal_noise_deg),
        false_contacts=args.false_contacts,
        table=args.table,
        table_half_extent=args.table_half_extent,
        table_prior=not args.table_ignored,
        stop_at=tuple(args.stop_at),
        tiqf_options=TIQFOptions.build(None, **given_options(args.tiqf_option, "--tiqf-option")),
        hypotheses_options=HypothesesOptions.build(
            None,
            **given_options(args.hypotheses_option, "--hypotheses-option", outlier_rate=args.outlier_rate),
        ),
        planner_options=PlannerOptions.build(
            None,
            **given_options(
                args.planner_option,
                "--planner-option",
                alpha=args.alpha,
                max_incidence_deg=args.max_incidence_deg,
            ),
        ),
    )


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import os
    import time

    from ..experiment.sweep import run_experiment
    from ..planning.planner import policy_names
    from ..report.writer import write_report

    # Every argument error comes before any mesh is loaded or any work is done.
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be a positive integer; received {args.workers}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise InputError(f"--out names a file, {args.out!r}; the output is a folder")
    if args.retry_failed and not args.resume:
        raise InputError("--retry-failed goes with --resume")
    if getattr(args, "identify", False):
        return _identify(args)
    if getattr(args, "global_preset", False):
        _apply_preset(args, GLOBAL_PRESET)
    if args.unknown_orientation:
        args.init_rotation_deg = 180.0
    config = sweep_config(args)
    unknown = [p for p in config.policies if p not in policy_names()]
    if unknown:
        raise InputError(f"unknown policy {', '.join(unknown)}; known: {', '.join(policy_names())}")
    specs = config.object_specs
    model = load_model(specs[0], args.scale_to)
    for spec in specs[1:]:
        load_model(spec, args.scale_to)  # a missing object fails here, before any work
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    start = time.perf_counter()
    try:
        report = run_experiment(
            config,
            args.out,
            workers=workers,
            scheduler=args.scheduler,
            resume=args.resume,
            retry_failed=args.retry_failed,
            model=model if len(specs) == 1 else None,
            replay=not args.no_replay,
        )
    except KeyboardInterrupt:
        print(
            f"activetouch {args.command}: interrupted; finished episodes are saved in {args.out}: "
            "rerun with --resume to continue",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    ran = time.perf_counter() - start
    paths = write_report(args.out, workers=min(args.workers or os.cpu_count() or 1, os.cpu_count() or 1))
    page = next(p for p in paths if p.suffix == ".html")
    stored = "" if args.no_replay else ", replay/"
    print(
        f"{report.episodes} episodes run ({report.skipped} resumed) on {report.backend} in {ran:.1f} s; "
        f"wrote {args.out}/results.csv, config.json{stored}, summary.md, {page.name} "
        f"({page.stat().st_size / 1e6:.1f} MB) and {len(paths) - 2} figure files in "
        f"{time.perf_counter() - start - ran:.1f} s"
    )
    if report.failures:
        total = report.episodes + report.skipped
        print(
            f"activetouch {args.command}: {len(report.failures)} of {total} episodes failed and were "
            f"recorded with their reasons (results.csv 'failure', summary.md); the others are complete",
            file=sys.stderr,
        )
        return EXIT_FAILED_EPISODES
    return EXIT_OK


#: ``reproduce --identify``: the settings that differ from the reproduction's.
IDENTIFY_PRESET: dict[str, Any] = {
    "policies": ("mi", "random"),
    "runs": 16,
    "touches": 20,
    "scale_to": 0.15,
    "out": "identify",
}


def _identify(args: argparse.Namespace) -> int:
    """``reproduce --identify``: an identification sweep over a library (experiment/identify.py)."""
    import time

    from tqdm import tqdm

    from ..experiment.identify import DEFAULT_LIBRARY, IdentifyConfig, run_identify

    _apply_preset(args, IDENTIFY_PRESET)
    if args.resume:
        raise InputError("--identify sweeps do not resume: run them into a new --out")
    given = [
        flag
        for flag, value in (
            ("--hypotheses-option", args.hypotheses_option),
            ("--tiqf-option", args.tiqf_option),
            ("--planner-option", args.planner_option),
            ("--alpha", args.alpha),
            ("--max-incidence-deg", args.max_incidence_deg),
            ("--outlier-rate", args.outlier_rate),
        )
        if value not in (None, [])
    ]
    if given:
        raise InputError(
            f"--identify runs the estimator's and planner's defaults: leave out {', '.join(given)}"
        )
    config = IdentifyConfig(
        objects=tuple(args.objects) if args.objects else DEFAULT_LIBRARY,
        policies=tuple(args.policies),
        runs=args.runs,
        touches=args.touches,
        noise=args.noise,
        scale_to=args.scale_to,
        half_extent=args.init_translation_m,
        random_touches=args.random_touches,
        candidates=args.candidates,
        seed=args.seed,
    )
    start = time.perf_counter()
    with tqdm(total=len(config.policies) * config.runs, unit="episode", disable=None) as bar:
        rows = run_identify(config, Path(args.out), progress=lambda done, total: bar.update(1))
    print(
        f"{len(config.policies) * config.runs} episodes over {len(config.objects)} objects in "
        f"{time.perf_counter() - start:.1f} s; wrote {args.out}/identify.csv ({len(rows)} rows), "
        "config.json and identify.md"
    )
    return EXIT_OK


def _add_sweep_arguments(
    rep: argparse.ArgumentParser,
    *,
    runs: int | None,
    out: str,
    policies: tuple[str, ...],
    objects: tuple[str, ...] | None,
    scale_to: float | None,
) -> None:
    """The options of a sweep; ``reproduce`` and ``benchmark`` differ only in the defaults given here."""
    from ..experiment.config import DEFAULT_ESTIMATORS, SENSORS
    from ..planning.options import PlannerOptions

    d = _config_default
    runs = d("runs") if runs is None else runs
    rep.add_argument(
        "--object",
        default=d("object"),
        help=f"bunny (shipped, decimated), stanford-bunny (the full scan), spot, teapot, potato, crystal, "
        f"or a mesh path (default {d('object')})",
    )
    rep.add_argument(
        "--objects",
        type=comma_names,
        default=objects,
        help="several objects in one sweep, comma-separated (names or mesh paths); overrides --object"
        + (f" (default {','.join(objects)})" if objects else ""),
    )
    rep.add_argument(
        "--scale-to",
        type=float,
        default=scale_to,
        help=f"rescale every mesh: longest side in metres (default {scale_to})",
    )
    rep.add_argument(
        "--policies",
        type=comma_names,
        default=policies,
        help=f"comma-separated criteria and/or random (default {','.join(policies)})",
    )
    rep.add_argument(
        "--estimators",
        type=_estimators,
        default=DEFAULT_ESTIMATORS,
        help="comma-separated: tiqf (the paper), hypotheses (default: both)",
    )
    rep.add_argument("--runs", type=int, default=runs, help=f"runs per policy (default {runs})")
    rep.add_argument(
        "--touches", type=int, default=d("touches"), help=f"touches per episode (default {d('touches')})"
    )
    rep.add_argument(
        "--candidates",
        type=int,
        default=d("candidates"),
        help=f"valid candidate rays per decision (default {d('candidates')})",
    )
    rep.add_argument(
        "--noise", type=float, default=d("noise"), help=f"contact noise s.d. in metres (default {d('noise')})"
    )
    rep.add_argument(
        "--init-rotation-deg",
        type=float,
        default=d("init_rotation_deg"),
        help="bound of the initial rotation error, degrees: uniform within it "
        f"(default {d('init_rotation_deg'):g}); see --unknown-orientation",
    )
    rep.add_argument(
        "--unknown-orientation",
        action="store_true",
        help="no initial orientation at all: uniform on SO(3), the centroid in a ±init-translation-m box "
        "(the same as --init-rotation-deg 180); needs --estimators hypotheses",
    )
    rep.add_argument(
        "--random-touches",
        type=int,
        default=d("random_touches"),
        help="random touches, aimed where the prior lets the object be, before the policy "
        f"(default {d('random_touches')})",
    )
    rep.add_argument(
        "--init-translation-m",
        type=float,
        default=d("init_translation_m"),
        help=f"bound of the initial translation error per axis, metres (default {d('init_translation_m')})",
    )
    planner = PlannerOptions()
    rep.add_argument(
        "--alpha", type=float, default=None, help=f"Rényi order (default {planner.alpha}; a planner option)"
    )
    rep.add_argument(
        "--max-incidence-deg",
        type=float,
        default=None,
        help="drop candidates more oblique than this (a planner option)",
    )
    rep.add_argument(
        "--sensor",
        choices=SENSORS,
        default=d("sensor"),
        help="who executes the touches: simulated (the project's own geometry, default) or bullet "
        "(a sphere fingertip in the Bullet physics engine; needs pip install 'activetouch[physics]' "
        "and --probe-radius)",
    )
    rep.add_argument(
        "--probe-radius",
        type=float,
        default=d("probe_radius"),
        metavar="METRES",
        help="the fingertip's radius (default 0: the paper's ideal point probe), e.g. 0.005",
    )
    rep.add_argument(
        "--contact-point",
        choices=("centre", "front"),
        default=d("contact_point"),
        help="a ball's contact as given to the estimator: centre (with the ball model, default) or "
        "front (the ball's leading point as a point probe's contact)",
    )
    rep.add_argument(
        "--normal-noise-deg",
        type=float,
        default=None,
        metavar="DEGREES",
        help="the sensor also measures each contact's normal with this s.d. (e.g. 10); the estimator, "
        "the planner and the floor use it (default: no normals)",
    )
    rep.add_argument(
        "--false-contacts",
        type=float,
        default=d("false_contacts"),
        metavar="SHARE",
        help="this share of the policy's touches stop early, at a random depth before the object "
        "(default 0), e.g. 0.1",
    )
    rep.add_argument(
        "--stop-at",
        type=float,
        nargs="+",
        default=list(d("stop_at")),
        metavar="C",
        help="confidences at which the report reads where a robot would have stopped, the first "
        "touch of each run that reaches each (default 0.9 0.95 0.99); the runs touch on to --touches",
    )
    rep.add_argument(
        "--outlier-rate",
        type=float,
        default=None,
        metavar="RATE",
        help="the estimator's prior share of false contacts, its outlier model (default: the "
        "hypotheses estimator's default; 0 turns the model off; a hypotheses option)",
    )
    add_option_flags(rep)
    rep.add_argument(
        "--table",
        action="store_true",
        help="the object rests on a table (the plane z = 0) in one of its stable poses, its centroid "
        "anywhere over ± --table-half-extent: the prior is the table's, the rays stop on the table, "
        "and no ray is proposed through it",
    )
    rep.add_argument(
        "--table-ignored",
        action="store_true",
        help="with --table: the estimator and the planner do not know of it (the whole of SO(3), "
        "rays through the table allowed), for comparison",
    )
    rep.add_argument(
        "--table-half-extent",
        type=float,
        default=d("table_half_extent"),
        metavar="METRES",
        help=f"half side of the table's region (default {d('table_half_extent')})",
    )
    rep.add_argument("--seed", type=int, default=d("seed"), help=f"base seed (default {d('seed')})")
    rep.add_argument("--out", default=out, help=f"output folder (default ./{out})")
    rep.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: one per core)"
    )
    rep.add_argument(
        "--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786"
    )
    rep.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    rep.add_argument(
        "--no-replay",
        action="store_true",
        help="do not store each episode's replay in OUT/replay/ (report.html then lists the runs without "
        "replaying them; results.csv is the same)",
    )
    rep.add_argument(
        "--retry-failed",
        action="store_true",
        help="with --resume: run the episodes recorded as failed again",
    )
    rep.set_defaults(run=_cmd_reproduce)
