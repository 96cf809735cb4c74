"""``activetouch estimate`` and ``activetouch next-touch``: a robot's contacts in, a pose and a touch out.

Both build a :class:`~activetouch.spec.SessionSpec` from the arguments, a
:class:`~activetouch.session.TouchSession` from it, and add the file's contacts and
misses in one batch each (:meth:`TouchSession.add_contacts
<activetouch.session.TouchSession.add_contacts>`). ``--json`` prints :meth:`TouchSession.summary
<activetouch.session.TouchSession.summary>` (the same JSON as the service's
``/estimate``) and, for ``next-touch``, the proposal's
:meth:`~activetouch.planning.planner.Proposal.to_dict` under ``proposal``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from ..errors import InputError
from ..planning.planner import DEFAULT_CRITERION
from ..spec import DEFAULT_NOISE
from .common import EXIT_NO_FIT, EXIT_OK, add_option_flags, given_options

__all__ = ["add_parsers"]


def add_parsers(sub: Any) -> None:
    """Add ``estimate`` and ``next-touch`` to the subcommands."""
    est = sub.add_parser(
        "estimate",
        help="estimate the object's pose from contact points",
        epilog=_EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_arguments(est)
    est.set_defaults(run=_cmd_estimate)
    nxt = sub.add_parser(
        "next-touch",
        help="estimate the pose and propose the most informative next touch",
        epilog=_EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_arguments(nxt)
    nxt.add_argument(
        "--criterion",
        default=DEFAULT_CRITERION,
        help=(
            "dopt (default), mi (the mixture of modes), kl, renyi, fisher, bhattacharyya, wasserstein or "
            "random (6-D belief with hypotheses)"
        ),
    )
    nxt.set_defaults(run=_cmd_next_touch)


_EXIT_CODES = (
    "exit status: 0 the estimate (and touch) printed; 2 bad input (one line says what); "
    "3 printed, but the touches fail the test of fit (wrong mesh, units or frame?)"
)


def _box(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (4, 6):
        raise argparse.ArgumentTypeError(f"expected CX,CY,CZ,H or CX,CY,CZ,HX,HY,HZ in metres; got {text!r}")
    return values


def _rows(text: str) -> list[int]:
    """``3,7-9``: data rows of a file, numbered from 1, as a sorted list."""
    rows: set[int] = set()
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        try:
            low, high = int(first), int(last) if dash else int(first)
        except ValueError:
            low = high = 0
        if low < 1 or high < low:
            raise argparse.ArgumentTypeError(
                f"expected data rows numbered from 1, such as 3,7-9; got {text!r}"
            )
        rows.update(range(low, high + 1))
    return sorted(rows)


def _plane(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected NX,NY,NZ,OFFSET (a normal and metres); got {text!r}")
    return values


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mesh",
        required=True,
        help="mesh file (PLY, OBJ, STL, OFF, GLB) or an object name; several separated by commas "
        "(a.stl,b.stl): which of them is touched, and its pose",
    )
    parser.add_argument(
        "--scale-to", type=float, default=None, help="rescale the mesh: longest side in metres"
    )
    parser.add_argument(
        "--contacts",
        required=True,
        help="CSV (x,y,z header; optional units, noise, the ray ox..dz, a measured normal nx,ny,nz and "
        "normal_noise in radians) or JSON",
    )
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
    parser.add_argument(
        "--table",
        type=_plane,
        default=None,
        metavar="NX,NY,NZ,OFFSET",
        help=(
            "with --box: the object rests on this plane (n . x = OFFSET metres, n pointing up) in one "
            "of its stable poses, its centroid over the box centre ± H (or ± HX, HY along the plane)"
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
        "--noise",
        type=float,
        default=None,
        help=f"s.d. of a contact in metres, where the file gives none (default {DEFAULT_NOISE})",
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
        "--exclude-contacts",
        type=_rows,
        default=[],
        metavar="ROWS",
        help="leave out these contacts, data rows of --contacts numbered from 1 (e.g. 3,7-9): the "
        "answer is the one the file without them gives",
    )
    parser.add_argument(
        "--exclude-misses",
        type=_rows,
        default=[],
        metavar="ROWS",
        help="leave out these rows of --misses, numbered from 1",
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
    parser.add_argument(
        "--stop-at",
        type=float,
        default=0.9,
        metavar="C",
        help="the confidence at which the session says it is done: stop touching and act (default 0.9)",
    )
    parser.add_argument(
        "--probe-radius",
        type=float,
        default=0.0,
        metavar="METRES",
        help="the fingertip's radius (default 0, a point probe); above 0 each contact is the ball's "
        "centre at first contact along its ray, e.g. 0.005 for a ball of 10 mm diameter",
    )
    parser.add_argument("--candidates", type=int, default=100, help="candidate rays to weigh (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the candidate rays and the draws")
    parser.add_argument(
        "--symmetry",
        default="detect",
        metavar="SPEC",
        help="the part's symmetry group: detect (default: from the mesh), none, revolution:AXIS (any "
        "turn about AXIS: x, y, z or ax,ay,az), cylinder:AXIS (and a half turn across it), cyclic:N:AXIS, "
        "dihedral:N:AXIS, or a BOP models_info.json (FILE, or FILE:ID); the estimate is then up to it",
    )
    add_option_flags(parser)


def _spec(args: argparse.Namespace, criterion: str) -> Any:
    """The session contract the arguments describe (nothing is loaded yet)."""
    from .._validation import as_noise, as_positive, check_threshold
    from ..estimation.bank_options import HypothesesOptions
    from ..estimation.prior import PosePrior, Prior
    from ..estimation.tiqf import TIQFOptions
    from ..files import read_pose, read_symmetry
    from ..planning.options import PlannerOptions
    from ..spec import SessionSpec

    if args.table is not None and args.box is None:
        raise InputError("--table needs --box CX,CY,CZ,H: where on the table the object stands")
    if (args.box is None) == (args.initial_pose is None):
        raise InputError(
            "give --initial-pose (a rough pose), or --box CX,CY,CZ,H when the orientation is unknown"
        )
    from ..estimation.estimators import estimator_info

    if args.box is not None and not estimator_info(args.estimator).global_search:
        raise InputError("--box (orientation unknown) needs --estimator hypotheses")
    prior: Prior
    if args.table is not None:
        from ..geometry.plane import SupportPlane

        plane = SupportPlane(args.table[:3], args.table[3])
        initial, prior = None, PosePrior.resting_on(plane, args.box[:3], args.box[3:5])
    elif args.box is not None:
        initial, prior = None, PosePrior.unknown_orientation(args.box[:3], args.box[3:])
    else:
        initial = read_pose(args.initial_pose)
        prior = PosePrior(
            initial,
            math.radians(as_positive(args.prior_rotation_deg, "--prior-rotation-deg")),
            as_positive(args.prior_translation_m, "--prior-translation-m"),
        )
    hypotheses = given_options(args.hypotheses_option, "--hypotheses-option")
    hypotheses.setdefault(
        "tolerance_rotation", math.radians(as_positive(args.tolerance_deg, "--tolerance-deg"))
    )
    hypotheses.setdefault("tolerance_translation", as_positive(args.tolerance_m, "--tolerance-m"))
    hypotheses.setdefault("confidence_threshold", check_threshold(args.stop_at, "--stop-at"))
    return SessionSpec(
        mesh=args.mesh,
        scale_to=args.scale_to,
        initial_pose=initial,
        prior=prior,
        estimator=args.estimator,
        criterion=criterion,
        n_candidates=args.candidates,
        seed=args.seed,
        default_noise=DEFAULT_NOISE if args.noise is None else as_noise(args.noise, "--noise"),
        # The command checks the file's contacts all at once, with a message naming the file.
        check_units=False,
        hypotheses_options=HypothesesOptions.build(None, **hypotheses),
        tiqf_options=TIQFOptions.build(None, **given_options(args.tiqf_option, "--tiqf-option")),
        planner_options=PlannerOptions.build(None, **given_options(args.planner_option, "--planner-option")),
        probe_radius=args.probe_radius,
        symmetry=read_symmetry(args.symmetry),
    )


def _session(args: argparse.Namespace, criterion: str) -> tuple[Any, str, list[int]]:
    """The session with the file's evidence, where its noise came from, in words, and the file's
    data row (from 1) of each of its contacts."""
    import warnings

    from ..errors import RayFallbackWarning
    from ..files import read_contact_normals, read_misses, read_touches
    from ..frames import check_contact_units, check_contacts_in_box
    from ..session import open_session
    from .common import load_model

    spec = _spec(args, criterion)
    models = [load_model(name, args.scale_to) for name in spec.meshes]
    contacts, noise, rays = read_touches(args.contacts)
    misses = read_misses(args.misses) if args.misses else np.zeros((0, 6))
    normals = read_contact_normals(args.contacts)
    keep = _kept(args.exclude_contacts, len(contacts), f"--exclude-contacts: {args.contacts}")
    contacts, rays = contacts[keep], rays[keep]
    noise = None if noise is None else noise[keep]
    if normals is not None:
        normals = (normals[0][keep], None if normals[1] is None else normals[1][keep])
    if args.exclude_misses and not args.misses:
        raise InputError("--exclude-misses needs --misses")
    misses = misses[_kept(args.exclude_misses, len(misses), f"--exclude-misses: {args.misses}")]
    if not args.no_unit_check:
        what = f"the contacts of {args.contacts}"
        for model in models:
            if spec.prior is not None and not spec.prior.orientation_known:
                check_contacts_in_box(model, spec.prior, contacts, what=what)
            else:
                check_contact_units(model, spec.initial_pose, contacts, what=what)
    session = open_session(spec, models)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RayFallbackWarning)  # said once below
        # The file's evidence in two updates, the contacts then the misses: a file of
        # thousands of contacts costs one update of the bank, not one per contact.
        measured = {} if normals is None else {"normals": normals[0], "normal_noise": normals[1]}
        session.add_contacts(contacts, noise, origins=rays[:, :3], directions=rays[:, 3:], **measured)
        if len(misses):
            session.add_misses(misses[:, :3], misses[:, 3:])
    without_ray = int(np.count_nonzero(~np.all(np.isfinite(rays), axis=1)))
    if session.estimate is not None and without_ray and args.estimator != "tiqf":
        _note(
            args,
            f"{without_ray} of {len(contacts)} contacts in {args.contacts} have no ray "
            "(ox,oy,oz,dx,dy,dz columns): they are scored point-to-plane",
        )
    mm = f"{spec.default_noise * 1e3:g} mm"
    if noise is not None:
        source = f"the noise column of {args.contacts}"
    elif args.noise is not None:
        source = f"{mm} per contact, from --noise"
    else:
        source = f"{mm} per contact, the default: {args.contacts} gives no noise column and --noise is unset"
        if session.estimate is not None and args.json:
            # The table says it on its "noise" line; JSON has no such line.
            _note(args, f"{args.contacts} gives no noise: assumed {mm} per contact (pass --noise)")
    return session, source, [int(r) + 1 for r in np.flatnonzero(keep)]


def _kept(rows: list[int], count: int, what: str) -> Any:
    """A mask of the rows to keep, refusing rows the file does not have."""
    if rows and rows[-1] > count:
        raise InputError(f"{what} has {count} data rows; there is no row {rows[-1]}")
    keep = np.ones(count, dtype=bool)
    keep[[r - 1 for r in rows]] = False
    return keep


def _note(args: argparse.Namespace, text: str) -> None:
    print(f"activetouch {args.command}: note: {text}", file=sys.stderr)


def _print_estimate(session: Any, noise_source: str, session_rows: list[int] | None = None) -> None:
    from ..estimation.hypotheses import PoseBelief
    from ..estimation.library import LibraryBelief

    e = session.estimate
    library = e if isinstance(e, LibraryBelief) else None
    if library is not None:
        pairs = zip(library.names, library.probabilities, strict=True)
        others = ", ".join(f"{n} {p:.2f}" for n, p in pairs if n != library.name)
        print(f"object         {library.name}, probability {library.probability:.2f} (others: {others})")
        e = library.estimate
    q, t = e.quaternion, e.translation
    print(f"contacts       {len(session.contacts)}, misses {session.misses}")
    print(f"noise          {noise_source}")
    print(f"translation    [{t[0]: .6f} {t[1]: .6f} {t[2]: .6f}] m")
    print(f"quaternion     [{q[0]: .6f} {q[1]: .6f} {q[2]: .6f} {q[3]: .6f}] (w, x, y, z)")
    print(f"residual       {e.residual * 1e3:.3f} mm mean distance of the contacts to the surface")
    if not isinstance(e, PoseBelief):
        stop = "before its iteration cap" if e.converged else "at its iteration cap, still moving"
        print(f"iterations     {e.iterations}: the registration stopped {stop}")
        print(
            f"uncertainty    rotation s.d. {np.array2string(np.degrees(e.rotation_sd), precision=2)} deg "
            "(the filter's own covariance, set by its prior and rho: not a calibrated uncertainty, "
            "and none for the position; --estimator hypotheses gives one)"
        )
        return
    sd = np.sqrt(np.diag(e.covariance))
    free = " (none about the free axis)" if len(e.free_axes) else ""
    print(
        f"uncertainty    rotation s.d. {np.array2string(np.degrees(sd[:3]), precision=2)} deg{free}, "
        f"centroid s.d. {np.array2string(sd[3:] * 1e3, precision=2)} mm (of the estimate's mode)"
    )
    if e.symmetry:
        print(f"symmetry       {e.symmetry['description']}")
    for axis in e.free_axes:
        print(
            f"free axis      [{axis[0]: .4f} {axis[1]: .4f} {axis[2]: .4f}] (world): any turn about it "
            "is the same pose, and no touch can tell one from another"
        )
    tolerance = f"{math.degrees(e.tolerance_rotation):g} deg / {e.tolerance_translation * 1e3:g} mm"
    sure = library if library is not None else e
    stop_at = session.summary()["stop_at"]
    verdict = (
        f"done at {stop_at:g}: stop touching and act on it"
        if session.done()
        else f"not done at {stop_at:g}: touch more before trusting it"
    )
    what = "the object is right and its pose" if library is not None else "the pose"
    print(f"confidence     {sure.confidence:.2f} that {what} is within {tolerance} of the truth ({verdict})")
    if not e.fit.ok:
        print(f"fit            FAILED: {e.fit.reason}")
    else:
        print(
            f"fit            ok (chi2 {e.fit.statistic:.1f} on {e.fit.dof} contacts, p = {e.fit.p_value:.2g})"
        )
    likely = e.likely_outliers
    if likely:
        # The session's contacts are the file's rows less any excluded: name the file's rows.
        rows = [session_rows[i] for i in likely] if session_rows is not None else [i + 1 for i in likely]
        odds = ", ".join(f"{e.outlier_probabilities[i]:.2f}" for i in likely)
        print(
            f"outliers       {len(likely)} contact{'s' if len(likely) > 1 else ''} read as false (stopped "
            f"before the object): row{'s' if len(likely) > 1 else ''} {', '.join(map(str, rows))}, "
            f"probability {odds}"
        )
    if len(e.modes) == 1:
        upto = ", up to the part's symmetry" if e.symmetry.get("label", "none") != "none" else ""
        print(f"modes          1: no other pose fits the touches{upto}")
    else:
        words = "ambiguous: other poses fit too" if e.ambiguous else "the others are unlikely"
        weights = ", ".join(f"{m.weight:.2f}" for m in e.modes)
        print(f"modes          {len(e.modes)}, weights {weights} ({words})")
        for k, mode in enumerate(e.to_dict()["modes"][1:], start=2):
            angle = math.degrees(mode["rotation_from_estimate"])
            shift = mode["translation_from_estimate"] * 1e3
            where = f"{angle:.1f} deg and {shift:.1f} mm from the estimate"
            print(f"  mode {k}       {where}, weight {mode['weight']:.2f}")


def _status(session: Any) -> int:
    """Exit status: the test of fit (of the most probable object's estimate) failed, or not."""
    estimate = session.estimate
    fit = getattr(getattr(estimate, "estimate", estimate), "fit", None)
    return EXIT_NO_FIT if fit is not None and not fit.ok else EXIT_OK


def _cmd_estimate(args: argparse.Namespace) -> int:
    session, noise_source, rows = _session(args, "random")
    if session.estimate is None:
        raise InputError(
            f"too few usable contacts in {args.contacts}: {len(session.contacts)}; "
            "need at least 3 that are not collinear"
        )
    if args.plot:
        from ..visualize import plot_session

        plot_session(session.model, session.pose, session.contacts, None, args.plot)
    if args.json:
        print(json.dumps(session.summary(), indent=2))
    else:
        _print_estimate(session, noise_source, rows)
    return _status(session)


def _cmd_next_touch(args: argparse.Namespace) -> int:
    session, noise_source, rows = _session(args, args.criterion)
    proposal = session.propose()
    if args.plot:
        from ..visualize import plot_session

        plot_session(session.model, session.pose, session.contacts, proposal, args.plot)
    if args.json:
        print(json.dumps({**session.summary(), "proposal": proposal.to_dict()}, indent=2))
        return _status(session)
    if session.estimate is not None:
        _print_estimate(session, noise_source, rows)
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
    return _status(session)
