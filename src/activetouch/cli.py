"""The ``activetouch`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from .errors import ActiveTouchError, InputError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """argparse with the package's exit code 2 and a one-line message."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _counts(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _load_model(name_or_path: str, scale_to: float | None) -> Any:
    from .objects.model import ObjectModel

    return ObjectModel.load(name_or_path, scale_to=scale_to)


def _bench_global(args: argparse.Namespace, model: Any) -> int:
    from .experiment.bench import global_update_latency

    result = global_update_latency(model, repetitions=args.repetitions, seed=args.seed)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"per-touch hypotheses update on {result['object']}, "
        f"orientation unknown (±{result['half_extent_m']} m "
        f"box) beside the ±30 deg prior, ray backend {result['ray_backend']}, {result['acceleration']}; "
        f"{result['repetitions']} runs each"
    )
    print("| prior | contacts | median | worst |")
    print("|---|---|---|---|")
    for kind, label in (("global", "unknown orientation"), ("local", "±30 deg")):
        rows = result["results"][kind]
        for n, row in rows.items():
            if n != "worst_s":
                print(f"| {label} | {n} | {row['median_s'] * 1e3:.1f} ms | {row['worst_s'] * 1e3:.1f} ms |")
        print(f"| {label} | any | | {rows['worst_s'] * 1e3:.1f} ms |")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .experiment.bench import decision_latency, update_latency

    if args.repetitions < 1:
        raise InputError(f"--repetitions must be at least 1; received {args.repetitions}")
    model = _load_model(args.object, args.scale_to)
    if args.global_search:
        if args.estimator is None:
            raise InputError("--global times the estimator's update: add --estimator hypotheses")
        return _bench_global(args, model)
    if args.estimator is not None:
        result = update_latency(model, args.contacts, repetitions=args.repetitions, seed=args.seed)
        if args.json:
            print(json.dumps(result, indent=2))
            return 0
        print(
            f"per-touch estimator update on {result['object']} at {result['contacts']} contacts, "
            f"ray backend {result['ray_backend']}, {result['acceleration']}; "
            f"medians of {result['repetitions']}"
        )
        print(f"hypotheses  {result['hypotheses_median_s'] * 1e3:.2f} ms")
        print(
            f"tiqf        {result['tiqf_median_s'] * 1e3:.2f} ms  (hypotheses / tiqf = {result['ratio']:.1f})"
        )
        if "rays_per_update" in result:
            print(
                f"rays        {result['rays_per_update']:.0f} per update "
                f"in {result['ray_calls_per_update']:.0f} calls; "
                f"a bare Embree cast of them {result['bare_embree_median_s'] * 1e3:.2f} ms "
                f"(update / bare = {result['bare_ratio']:.1f})"
            )
        return 0
    from tqdm import tqdm

    if args.criterion == "mi":
        return _bench_mixture(args, model)
    # Progress only where a person watches: the table below is the result.
    bar = tqdm(total=len(args.candidates), disable=args.json or not sys.stderr.isatty(), file=sys.stderr)
    log = lambda text: (bar.set_postfix_str(text), bar.update(1))  # noqa: E731
    report = decision_latency(
        model,
        args.candidates,
        criterion=args.criterion,
        belief=args.belief or ("6d" if args.criterion == "dopt" else "tiqf"),
        repetitions=args.repetitions,
        seed=args.seed,
        progress=log,
    )
    bar.close()
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(
        f"decision latency on {report['object']} ({report['faces']} faces), criterion {report['criterion']} "
        f"on the {report['belief']} belief, "
        f"ray backend {report['ray_backend']}, {report['acceleration']}; medians of {report['repetitions']}"
    )
    header = [
        "candidates",
        "total",
        "sampling",
        "raycast",
        "lookahead",
        "scoring",
        "hits",
        "python loop",
        "speedup",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for count, row in report["results"].items():
        cells = [count] + [
            f"{row[key] * 1e3:.2f} ms"
            for key in (
                "median_s",
                "sampling_median_s",
                "raycast_median_s",
                "lookahead_median_s",
                "scoring_median_s",
                "hits_median_s",
            )
        ]
        cells += [
            f"{row['loop_median_s'] * 1e3:.1f} ms (n={row['loop_repetitions']})",
            f"{row['speedup']:.0f}x",
        ]
        print("| " + " | ".join(cells) + " |")
    rays = [(count, row) for count, row in report["results"].items() if "raycast_rays" in row]
    if rays:
        print()
        print("rays each phase casts, and a bare Embree cast of the same batches (the limit):")
        print("| candidates | raycast: rays | phase / bare | hits: rays | phase / bare |")
        print("|---|---|---|---|---|")
        for count, row in rays:
            cells = [count]
            for phase in ("raycast", "hits"):
                bare = row[f"{phase}_bare_s"]
                ratio = f"{row[f'{phase}_median_s'] / bare:.1f} ({bare * 1e3:.2f} ms bare)" if bare else "–"
                cells += [str(row[f"{phase}_rays"]), ratio]
            print("| " + " | ".join(cells) + " |")
    return 0


def _bench_mixture(args: argparse.Namespace, model: Any) -> int:
    """``bench --criterion mi``: mi against dopt on the same belief, in the same run."""
    from .experiment.bench import mixture_latency

    report = mixture_latency(model, args.candidates, repetitions=args.repetitions, seed=args.seed)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    state = f"{report['modes']} mode(s), {report['contacts']} contacts"
    print(
        f"decision latency of mi against dopt on {report['object']}, the same belief ({state}), "
        f"{report['acceleration']}; medians of {report['repetitions']}"
    )
    print("| candidates | mi | dopt | mi / dopt |")
    print("|---|---|---|---|")
    for count, row in report["results"].items():
        mi, dopt = row["mi_median_s"] * 1e3, row["dopt_median_s"] * 1e3
        print(f"| {count} | {mi:.2f} ms | {dopt:.2f} ms | {row['ratio']:.2f} |")
    return 0


def _policies(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected comma-separated policy names")
    return names


def _names(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return names


def _box(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (4, 6):
        raise argparse.ArgumentTypeError(f"expected CX,CY,CZ,H or CX,CY,CZ,HX,HY,HZ in metres; got {text!r}")
    return values


def _estimators(text: str) -> tuple[str, ...]:
    from .estimation.hypotheses import ESTIMATORS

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


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import os
    import time

    from .experiment.config import ExperimentConfig
    from .experiment.report import write_report
    from .experiment.sweep import run_experiment
    from .planning.planner import policy_names

    # Every argument error comes before any mesh is loaded or any work is done.
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be a positive integer; received {args.workers}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise InputError(f"--out names a file, {args.out!r}; the output is a folder")
    if args.retry_failed and not args.resume:
        raise InputError("--retry-failed goes with --resume")
    if getattr(args, "global_preset", False):
        _apply_preset(args, GLOBAL_PRESET)
    objects = tuple(args.objects) if args.objects else ()
    config = ExperimentConfig(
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
        alpha=args.alpha,
        max_incidence_deg=args.max_incidence_deg,
    )
    unknown = [p for p in config.policies if p not in policy_names()]
    if unknown:
        raise InputError(f"unknown policy {', '.join(unknown)}; known: {', '.join(policy_names())}")
    specs = config.object_specs
    model = _load_model(specs[0], args.scale_to)
    for spec in specs[1:]:
        _load_model(spec, args.scale_to)  # a missing object fails here, before any work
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
        )
    except KeyboardInterrupt:
        print(
            f"activetouch {args.command}: interrupted; finished episodes are saved in {args.out}: "
            "rerun with --resume to continue",
            file=sys.stderr,
        )
        return 130
    paths = write_report(args.out, workers=min(args.workers or os.cpu_count() or 1, os.cpu_count() or 1))
    print(
        f"{report.episodes} episodes run ({report.skipped} resumed) on {report.backend} in "
        f"{time.perf_counter() - start:.1f} s; wrote {args.out}/results.csv, config.json, summary.md "
        f"and {len(paths) - 1} figure files"
    )
    if report.failures:
        total = report.episodes + report.skipped
        print(
            f"activetouch {args.command}: {len(report.failures)} of {total} episodes failed and were "
            f"recorded with their reasons (results.csv 'failure', summary.md); the others are complete",
            file=sys.stderr,
        )
        return 1
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .service import serve

    serve(
        args.host,
        args.port,
        Path(args.state_dir),
        None if args.data_dir is None else Path(args.data_dir),
        None if args.token_file is None else Path(args.token_file),
    )
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    import os

    from .experiment.report import write_report

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1; received {args.workers}")
    paths = write_report(args.folder, workers=args.workers or os.cpu_count() or 1)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _session_from_args(args: argparse.Namespace, criterion: str) -> Any:
    import math
    import warnings

    import numpy as np

    from ._validation import as_positive
    from .errors import RayFallbackWarning
    from .estimation.prior import PosePrior
    from .files import read_misses, read_pose, read_touches
    from .session import TouchSession, check_contact_units, check_contacts_in_box

    if (args.box is None) == (args.initial_pose is None):
        raise InputError(
            "give --initial-pose (a rough pose), or --box CX,CY,CZ,H when the orientation is unknown"
        )
    if args.box is not None and args.estimator != "hypotheses":
        raise InputError("--box (orientation unknown) needs --estimator hypotheses")
    model = _load_model(args.mesh, args.scale_to)
    contacts, noise, rays = read_touches(args.contacts)
    misses = read_misses(args.misses) if args.misses else np.zeros((0, 6))
    if args.box is not None:
        initial = None
        prior = PosePrior.unknown_orientation(args.box[:3], args.box[3:])
        if not args.no_unit_check:
            check_contacts_in_box(model, prior, contacts, what=f"the contacts of {args.contacts}")
    else:
        initial = read_pose(args.initial_pose)
        if not args.no_unit_check:
            check_contact_units(model, initial, contacts, what=f"the contacts of {args.contacts}")
        prior = PosePrior(
            initial,
            math.radians(as_positive(args.prior_rotation_deg, "--prior-rotation-deg")),
            as_positive(args.prior_translation_m, "--prior-translation-m"),
        )
    tolerance = (
        math.radians(as_positive(args.tolerance_deg, "--tolerance-deg")),
        as_positive(args.tolerance_m, "--tolerance-m"),
    )
    session = TouchSession(
        model,
        initial,
        estimator=args.estimator,
        prior=prior,
        criterion=criterion,
        n_candidates=getattr(args, "candidates", 100),
        seed=getattr(args, "seed", 0),
        check_units=False,
        tolerance=tolerance,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RayFallbackWarning)  # said once above
        for k, point in enumerate(contacts):
            ray = rays[k]
            known = bool(np.all(np.isfinite(ray)))
            session.add_contact(
                point,
                None if noise is None else float(noise[k]),
                origin=ray[:3] if known else None,
                direction=ray[3:] if known else None,
            )
        for miss in misses:
            session.add_miss(miss[:3], miss[3:])
    without_ray = int(np.count_nonzero(~np.all(np.isfinite(rays), axis=1)))
    if args.estimator == "hypotheses" and without_ray and session.estimate is not None:
        print(
            f"activetouch: note: {without_ray} of {len(contacts)} contacts in {args.contacts} have no ray "
            "(ox,oy,oz,dx,dy,dz columns): they are scored point-to-plane",
            file=sys.stderr,
        )
    return session


def _estimate_json(session: Any) -> dict[str, Any]:
    import math

    import numpy as np

    from .files import pose_to_dict
    from .geometry import so3

    estimate = session.estimate
    if estimate is None:
        return {"estimate": None, "contacts": len(session.contacts)}
    out = {
        "estimator": session.estimator,
        "pose": pose_to_dict(estimate.pose),
        "quaternion": estimate.quaternion.tolist(),
        "translation_m": estimate.translation.tolist(),
        "residual_m": estimate.residual,
        "converged": estimate.converged,
        "iterations": estimate.iterations,
        "contacts": len(session.contacts),
        "misses": session.misses,
    }
    if session.estimator == "hypotheses":
        out["covariance"] = estimate.covariance.tolist()
        out["covariance_coordinates"] = (
            "6x6: left rotation vector (rad), then world position of the model's area centroid (m)"
        )
        out["centroid_m"] = estimate.centroid.tolist()
        out["confidence"] = estimate.confidence
        out["tolerance"] = {
            "rotation_deg": math.degrees(session.hypotheses_options.tolerance_rotation),
            "position_m": session.hypotheses_options.tolerance_translation,
        }
        out["ambiguous"] = estimate.ambiguous
        out["ambiguity"] = estimate.ambiguity
        out["fit"] = estimate.fit.to_dict()
        out["modes"] = [
            {
                "weight": mode.weight,
                "pose": pose_to_dict(mode.pose),
                "rotation_from_estimate_deg": math.degrees(
                    float(so3.angle(mode.pose.rotation @ estimate.rotation.T))
                ),
                "translation_from_estimate_m": float(np.linalg.norm(mode.translation - estimate.translation)),
            }
            for mode in estimate.modes
        ]
        out["hypotheses"] = estimate.hypotheses
    else:
        out["quaternion_covariance"] = estimate.quaternion_covariance.tolist()
    return out


def _print_estimate(session: Any) -> None:
    import numpy as np

    from .geometry import so3

    e = session.estimate
    q, t = e.quaternion, e.translation
    print(f"contacts       {len(session.contacts)}")
    print(f"translation    [{t[0]: .6f} {t[1]: .6f} {t[2]: .6f}] m")
    print(f"quaternion     [{q[0]: .6f} {q[1]: .6f} {q[2]: .6f} {q[3]: .6f}] (w, x, y, z)")
    print(f"residual       {e.residual * 1e3:.3f} mm mean distance of the contacts to the surface")
    steps = "its steps fell below the tolerance" if e.converged else "still moving at the iteration cap"
    print(f"converged      {'yes' if e.converged else 'no'} after {e.iterations} iterations ({steps})")
    if session.estimator == "hypotheses":
        sd = np.sqrt(np.diag(e.covariance))
        print(
            f"uncertainty    rotation s.d. {np.array2string(np.degrees(sd[:3]), precision=2)} deg, "
            f"centroid s.d. {np.array2string(sd[3:] * 1e3, precision=2)} mm"
        )
        opts = session.hypotheses_options
        tolerance = f"{np.degrees(opts.tolerance_rotation):g} deg / {opts.tolerance_translation * 1e3:g} mm"
        verdict = "trust it" if not e.ambiguous else "it may be wrong: touch more before trusting it"
        print(f"confidence     {e.confidence:.2f} that the pose is within {tolerance} of the truth")
        print(f"               ({verdict})")
        if not e.fit.ok:
            print(f"fit            FAILED: {e.fit.reason}")
        else:
            chi2 = f"chi2 {e.fit.statistic:.1f} on {e.fit.dof} contacts, p = {e.fit.p_value:.2g}"
            print(f"fit            ok ({chi2})")
        print(f"modes          {len(e.modes)}: weights {', '.join(f'{m.weight:.2f}' for m in e.modes)}")
        for k, mode in enumerate(e.modes[1:], start=2):
            angle = np.degrees(float(so3.angle(mode.pose.rotation @ e.rotation.T)))
            shift = float(np.linalg.norm(mode.translation - e.translation)) * 1e3
            where = f"{angle:.1f} deg and {shift:.1f} mm from the estimate"
            print(f"  mode {k}       {where}, weight {mode.weight:.2f}")
        return
    spread = np.sqrt(np.sort(np.linalg.eigvalsh(e.quaternion_covariance))[:3])
    print(
        f"uncertainty    quaternion covariance: sqrt of its 3 smallest eigenvalues "
        f"{np.array2string(spread, precision=4)} (unitless; about half the rotation s.d. in radians)"
    )


def _cmd_estimate(args: argparse.Namespace) -> int:
    session = _session_from_args(args, "random")
    if session.estimate is None:
        raise InputError(
            f"too few usable contacts in {args.contacts}: {len(session.contacts)}; "
            "need at least 3 that are not collinear"
        )
    if args.plot:
        from .visualize import plot_session

        plot_session(session.model, session.pose, session.contacts, None, args.plot)
    if args.json:
        print(json.dumps(_estimate_json(session), indent=2))
    else:
        _print_estimate(session)
    return 0


def _cmd_next_touch(args: argparse.Namespace) -> int:
    from .planning.planner import policy_names

    if args.criterion not in policy_names():
        raise InputError(f"unknown criterion {args.criterion!r}; known: {', '.join(policy_names())}")
    session = _session_from_args(args, args.criterion)
    proposal = session.propose()
    if args.plot:
        from .visualize import plot_session

        plot_session(session.model, session.pose, session.contacts, proposal, args.plot)
    if args.json:
        out = _estimate_json(session)
        out.update(
            {
                "ray": {"origin": proposal.origin.tolist(), "direction": proposal.direction.tolist()},
                "predicted_contact": proposal.predicted_contact.tolist(),
                "score": proposal.score,
                "hit_probability": proposal.hit_probability,
                "criterion": proposal.criterion,
                "candidates": len(proposal.candidates),
            }
        )
        print(json.dumps(out, indent=2))
        return 0
    if session.estimate is not None:
        _print_estimate(session)
    else:
        print(
            f"contacts       {len(session.contacts)} "
            "(fewer than 3: a random touch aimed where the prior lets the object be)"
        )
    o, d, c = proposal.origin, proposal.direction, proposal.predicted_contact
    print(f"next touch     from [{o[0]: .6f} {o[1]: .6f} {o[2]: .6f}] m")
    print(f"  direction    [{d[0]: .6f} {d[1]: .6f} {d[2]: .6f}]")
    print(f"  expect       contact at [{c[0]: .6f} {c[1]: .6f} {c[2]: .6f}] m")
    print(
        f"  score        {proposal.score:.6g} ({proposal.criterion}, "
        f"best of {len(proposal.candidates)} candidates)"
    )
    if proposal.hit_probability is not None:
        print(f"  hits         with probability {proposal.hit_probability:.0%} under the pose uncertainty")
    return 0


def _add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mesh", required=True, help="mesh file (PLY, OBJ, STL, OFF, GLB) or an object name")
    parser.add_argument(
        "--scale-to", type=float, default=None, help="rescale the mesh: longest side in metres"
    )
    parser.add_argument("--contacts", required=True, help="CSV (x,y,z header; optional units, noise) or JSON")
    parser.add_argument(
        "--initial-pose", default=None, help="JSON: translation + quaternion (w,x,y,z), or matrix"
    )
    parser.add_argument(
        "--box",
        type=_box,
        default=None,
        metavar="CX,CY,CZ,H",
        help=(
            "instead of --initial-pose: the orientation is unknown and the object's centroid lies in the "
            "box centre ± H metres per axis (or CX,CY,CZ,HX,HY,HZ)"
        ),
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument(
        "--plot", default=None, metavar="FILE", help="draw the scene to FILE.png or FILE.html"
    )
    parser.add_argument(
        "--no-unit-check", action="store_true", help="accept contacts far from the mesh at the initial pose"
    )
    parser.add_argument(
        "--estimator",
        choices=("hypotheses", "tiqf"),
        default="hypotheses",
        help="hypotheses (default: bank of poses, ray likelihood, prior) or tiqf (the paper's registration)",
    )
    parser.add_argument(
        "--prior-rotation-deg",
        type=float,
        default=30.0 / 3**0.5,
        help="s.d. of the initial pose's rotation error per axis, degrees (default 17.3: uniform ±30)",
    )
    parser.add_argument(
        "--prior-translation-m",
        type=float,
        default=0.05 / 3**0.5,
        help="s.d. of the initial pose's translation error per axis, metres (default 0.0289: uniform ±0.05)",
    )
    parser.add_argument(
        "--misses",
        default=None,
        metavar="FILE",
        help="rays that touched nothing: CSV ox,oy,oz,dx,dy,dz or JSON",
    )
    parser.add_argument(
        "--tolerance-deg",
        type=float,
        default=5.0,
        help="confidence: the probability that the rotation is within this many degrees (default 5)",
    )
    parser.add_argument(
        "--tolerance-m",
        type=float,
        default=0.005,
        help="... and the frame origin within this many metres of the truth (default 0.005)",
    )


BENCHMARK_OBJECTS = ("bunny", "spot", "teapot", "potato", "crystal")


def _add_sweep_arguments(
    rep: argparse.ArgumentParser,
    *,
    runs: int,
    out: str,
    policies: tuple[str, ...],
    objects: tuple[str, ...] | None,
    scale_to: float | None,
) -> None:
    """The options of a sweep (``reproduce`` and ``benchmark`` differ only in defaults)."""
    from .experiment.config import DEFAULT_ESTIMATORS

    rep.add_argument(
        "--object",
        default="bunny",
        help="bunny, spot, teapot, potato, crystal, or a mesh path (default bunny)",
    )
    rep.add_argument(
        "--objects",
        type=_names,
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
        type=_policies,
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
    rep.add_argument("--touches", type=int, default=30, help="touches per episode (default 30)")
    rep.add_argument(
        "--candidates", type=int, default=100, help="valid candidate rays per decision (default 100)"
    )
    rep.add_argument(
        "--noise", type=float, default=0.005, help="contact noise s.d. in metres (default 0.005)"
    )
    rep.add_argument(
        "--init-rotation-deg",
        type=float,
        default=30.0,
        help="initial rotation error bound, degrees; 180: orientation unknown, uniform on SO(3) (default 30)",
    )
    rep.add_argument(
        "--random-touches",
        type=int,
        default=3,
        help="random touches, aimed where the prior lets the object be, before the policy (default 3)",
    )
    rep.add_argument(
        "--init-translation-m", type=float, default=0.05, help="initial translation error bound (0.05)"
    )
    rep.add_argument("--alpha", type=float, default=0.3, help="Rényi order (default 0.3)")
    rep.add_argument(
        "--max-incidence-deg", type=float, default=None, help="drop candidates more oblique than this"
    )
    rep.add_argument("--seed", type=int, default=0)
    rep.add_argument("--out", default=out, help=f"output folder (default ./{out})")
    rep.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: one per core)"
    )
    rep.add_argument(
        "--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786"
    )
    rep.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    rep.add_argument(
        "--retry-failed",
        action="store_true",
        help="with --resume: run the episodes recorded as failed again",
    )
    rep.set_defaults(run=_cmd_reproduce)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(
        prog="activetouch",
        description=(
            "Active tactile pose estimation: estimate a known object's 6-D pose from a few touches (the "
            "'hypotheses' bank by default, or the paper's TIQF filter), propose the next most informative "
            "touch, and run the simulated experiments."
        ),
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"activetouch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    bench = sub.add_parser(
        "bench", help="measure next-best-touch decision latency, or the estimator's per-touch update"
    )
    bench.add_argument(
        "--object",
        default="bunny",
        help=f"object name ({', '.join(BENCHMARK_OBJECTS)}) or mesh path (default bunny)",
    )
    bench.add_argument(
        "--scale-to", type=float, default=None, help="rescale the mesh: longest side in metres"
    )
    bench.add_argument(
        "--candidates", type=_counts, default=[100, 1000, 10000], help="comma-separated counts"
    )
    bench.add_argument("--criterion", default="kl", help="dopt, kl, ... (default kl)")
    bench.add_argument(
        "--belief",
        choices=("tiqf", "6d"),
        default=None,
        help="belief the criterion scores (default: 6d for dopt, tiqf otherwise)",
    )
    bench.add_argument(
        "--estimator",
        choices=("hypotheses",),
        default=None,
        help="time the per-touch estimator update instead (hypotheses against tiqf, same run)",
    )
    bench.add_argument("--contacts", type=int, default=15, help="contacts at the timed update (default 15)")
    bench.add_argument(
        "--global",
        dest="global_search",
        action="store_true",
        help="with --estimator: the update with an unknown orientation (±50 mm box) at 5, 15 and 30 "
        "contacts, beside the ±30 deg prior in the same run",
    )
    bench.add_argument("--repetitions", type=int, default=30)
    bench.add_argument("--seed", type=int, default=0)
    bench.add_argument("--json", action="store_true", help="print a JSON report instead of a table")
    bench.set_defaults(run=_cmd_bench)

    from .experiment.config import DEFAULT_POLICIES
    from .planning.criteria import CRITERIA

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's simulated experiment and write results, figures and a summary",
        description="Simulated touches from a random initial pose error; errors against touches per policy.",
    )
    _add_sweep_arguments(rep, runs=6, out="results", policies=DEFAULT_POLICIES, objects=None, scale_to=None)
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
    srv = sub.add_parser(
        "serve",
        help="serve touch sessions over HTTP/JSON (needs the serve extra)",
        description=(
            "Touch sessions over HTTP/JSON for robot stacks: create a session, post contacts and missed "
            "rays, get the estimate and the next touch. Sessions survive a crash (--state-dir)."
        ),
    )
    srv.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    srv.add_argument("--port", type=int, default=8750, help="port (default 8750)")
    srv.add_argument(
        "--state-dir", default="activetouch-state", help="session logs (default ./activetouch-state)"
    )
    srv.add_argument("--data-dir", default=None, help="folder of the mesh files sessions may name")
    srv.add_argument("--token-file", default=None, help="require Authorization: Bearer <the file's token>")
    srv.set_defaults(run=_cmd_serve)
    plot = sub.add_parser("plot", help="redraw the figures and summary.md from DIR/results.csv")
    plot.add_argument("folder", metavar="DIR")
    plot.add_argument(
        "--workers", type=int, default=None, help="processes drawing the figures (default: one per core)"
    )
    plot.set_defaults(run=_cmd_plot)

    est = sub.add_parser("estimate", help="estimate the object's pose from contact points")
    _add_robot_arguments(est)
    est.set_defaults(run=_cmd_estimate)

    nxt = sub.add_parser("next-touch", help="estimate the pose and propose the most informative next touch")
    _add_robot_arguments(nxt)
    nxt.add_argument(
        "--criterion",
        default="kl",
        help=(
            "mi (the mixture of modes), dopt, kl, renyi, fisher, bhattacharyya, wasserstein or random "
            "(6-D belief with hypotheses)"
        ),
    )
    nxt.add_argument("--candidates", type=int, default=100, help="candidate rays to weigh (default 100)")
    nxt.add_argument("--seed", type=int, default=0, help="seed of the candidate rays")
    nxt.set_defaults(run=_cmd_next_touch)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit 0 on success, 2 on bad input, 130 on Ctrl-C."""
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args.run

    def one_line(message: Warning | str, category: type[Warning], *_: object, **__: object) -> None:
        print(f"activetouch {args.command}: warning: {message}", file=sys.stderr)

    previous = warnings.showwarning
    warnings.showwarning = one_line
    try:
        return run(args)
    except InputError as exc:
        print(f"activetouch {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ActiveTouchError as exc:
        print(f"activetouch {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"activetouch {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":
    sys.exit(main())
