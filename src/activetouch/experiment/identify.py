"""Which object is it: simulated episodes over a library of objects, and their results.

Run ``r`` touches library object ``r mod K`` (every object is the truth in turn),
posed uniformly on SO(3) with its centroid in a box of ``±half_extent`` about a
point drawn as in the global sweeps. One bank per library model takes the same
touches (:class:`~activetouch.estimation.library.LibraryBelief`); the first
``random_touches`` are random rays aimed into the box, then the policy's
(:class:`~activetouch.planning.planner.LibraryPlanner`). A row per touch records the
most probable object with its probability, whether it is the truth, the pose error
when it is, and the success: the right object and the pose within the tolerance.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import replace_text
from ..errors import InputError
from ..estimation.bank_options import HypothesesOptions
from ..estimation.hypotheses import PoseBelief
from ..estimation.log import EvidenceLog
from ..estimation.prior import PosePrior
from ..estimation.tiqf import TIQFOptions
from ..geometry import so3
from ..objects.model import ObjectModel
from ..objects.shapes import clipped
from ..planning.candidates import CandidateSampler
from ..report.rows import format_value
from ..report.statistics import wilson_interval
from ..report.stops import STOP_THRESHOLDS
from ..sensors import SimulatedSensor, execute, random_touch
from ..tracking import LibraryTracker, Tracker
from .config import ExperimentConfig
from .episode import episode_poses

__all__ = [
    "DEFAULT_LIBRARY",
    "IDENTIFY_COLUMNS",
    "IdentifyConfig",
    "identify_summary",
    "library_models",
    "run_identify",
]

#: The benchmark's five objects and three near-twins of them, each with its top cut
#: 10 mm flat (``NAME-clipped``: the bunny's ear tips, the teapot's knob, the potato's crown).
DEFAULT_LIBRARY = (
    "bunny",
    "spot",
    "teapot",
    "potato",
    "crystal",
    "bunny-clipped",
    "teapot-clipped",
    "potato-clipped",
)
#: The axis each near-twin is clipped along (the object's "up" in its mesh file).
_CLIP_AXIS = {"bunny": 1, "teapot": 1, "potato": 2, "spot": 2, "crystal": 2}
#: How deep a near-twin's top is cut, metres.
CLIP_DEPTH = 0.01

IDENTIFY_COLUMNS = (
    "policy",
    "run",
    "truth",
    "touch",
    "object",
    "probability",
    "truth_probability",
    "right",
    "rotation_error_deg",
    "position_error_m",
    "success",
    "confidence",
)


@dataclass(frozen=True)
class IdentifyConfig:
    """An identification sweep (the module docstring says what an episode is)."""

    objects: tuple[str, ...] = DEFAULT_LIBRARY
    policies: tuple[str, ...] = ("mi", "random")
    runs: int = 16
    touches: int = 20
    noise: float = 0.005
    scale_to: float = 0.15
    half_extent: float = 0.05
    random_touches: int = 3
    candidates: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.objects) < 2 or len(set(self.objects)) != len(self.objects):
            raise InputError(f"a library needs two or more distinct objects; received {self.objects}")
        if self.touches <= self.random_touches or self.runs < 1:
            raise InputError("an identification sweep needs runs >= 1 and touches > random_touches")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return asdict(self)


def library_models(config: IdentifyConfig) -> list[ObjectModel]:
    """The library's models: named objects, and ``NAME-clipped`` near-twins (:func:`clipped`)."""
    out = []
    for name in config.objects:
        base = name.removesuffix("-clipped")
        model = ObjectModel.load(base, scale_to=config.scale_to)
        if base != name:
            vertices, faces = clipped(model.vertices, model.faces, CLIP_DEPTH, _CLIP_AXIS.get(base, 2))
            model = ObjectModel(vertices, faces, name=name)
        out.append(model)
    return out


def _episode(
    models: list[ObjectModel], config: IdentifyConfig, policy: str, run: int
) -> list[dict[str, Any]]:
    truth_index = run % len(models)
    truth_model = models[truth_index]
    # The global sweeps' poses of run ``run`` (they depend on the seed and the run only).
    sweep = ExperimentConfig(
        estimators=("hypotheses",),
        init_rotation_deg=180.0,
        init_translation_m=config.half_extent,
        seed=config.seed,
    )
    truth, initial = episode_poses(sweep, run)
    centre = initial.translation + truth.rotation @ truth_model.centroid
    prior = PosePrior.unknown_orientation(centre, config.half_extent)
    rng = np.random.default_rng([config.seed, run, 7001])
    sensor = SimulatedSensor(
        truth_model, truth, config.noise, np.random.default_rng([config.seed, run, 7002])
    )
    options = HypothesesOptions()
    log = EvidenceLog()  # one log: every object takes the same touches
    library = LibraryTracker(
        [
            Tracker(
                m,
                prior,
                estimator="hypotheses",
                policy=policy,
                n_candidates=config.candidates,
                tiqf_options=TIQFOptions(),
                hypotheses_options=options,
                default_noise=config.noise,
                seed=config.seed + run,
                log=log,
            )
            for m in models
        ],
        [m.name for m in models],
    )
    aim = CandidateSampler(models[0], 1)
    rows: list[dict[str, Any]] = []
    belief = None
    while len(log.contacts) < config.touches and len(log) < 4 * config.touches:
        if belief is None or len(log.contacts) < config.random_touches:
            random_touch(sensor, aim, prior, rng, log)
        else:
            proposal = library.propose(rng)
            origin, contact = execute(sensor, proposal.origin, proposal.direction)
            if contact is None:
                log.add_miss(origin, proposal.direction)
            else:
                log.add_contact(contact, None, origin, proposal.direction)
        if len(log.contacts) < 3 or (log.last_event == "m" and belief is not None):
            continue
        updated = library.update()
        if updated is None:
            continue
        belief = updated
        rows.append(_row(policy, run, truth_model.name, len(log.contacts), belief, truth, truth_index))
    return rows


def _row(
    policy: str, run: int, truth_name: str, touch: int, belief: Any, truth: Any, index: int
) -> dict[str, Any]:
    right = belief.best == index
    estimate: PoseBelief = belief.beliefs[index]
    rot = math.degrees(float(so3.angle(estimate.pose.rotation.T @ truth.rotation)))
    pos = float(np.linalg.norm(estimate.pose.translation - truth.translation))
    return {
        "policy": policy,
        "run": run,
        "truth": truth_name,
        "touch": touch,
        "object": belief.name,
        "probability": belief.probability,
        "truth_probability": float(belief.probabilities[index]),
        "right": right,
        "rotation_error_deg": rot,
        "position_error_m": pos,
        "success": bool(
            right and math.radians(rot) < estimate.tolerance_rotation and pos < estimate.tolerance_translation
        ),
        "confidence": belief.confidence,
    }


def _csv(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(IDENTIFY_COLUMNS)
    for row in rows:
        writer.writerow([format_value(row[c]) for c in IDENTIFY_COLUMNS])
    return buffer.getvalue()


def run_identify(
    config: IdentifyConfig,
    out: Path,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every (policy, run) episode in order; write ``out/identify.csv`` (after each episode),
    ``config.json`` and ``identify.md`` (:func:`identify_summary`)."""
    models = library_models(config)
    out.mkdir(parents=True, exist_ok=True)
    replace_text(out / "config.json", json.dumps({"identify": config.to_dict()}, indent=2) + "\n")
    rows: list[dict[str, Any]] = []
    jobs = [(p, r) for p in config.policies for r in range(config.runs)]
    for done, (policy, run) in enumerate(jobs, start=1):
        rows.extend(_episode(models, config, policy, run))
        replace_text(out / "identify.csv", _csv(rows))
        if progress is not None:
            progress(done, len(jobs))
    replace_text(out / "identify.md", "# Which object\n\n" + identify_summary(rows, _touch_counts(config)))
    return rows


def _touch_counts(config: IdentifyConfig) -> tuple[int, ...]:
    """Touch counts the summary shows: every fifth, and the last."""
    counts = [t for t in range(5, config.touches + 1, 5)]
    return tuple(counts if counts and counts[-1] == config.touches else [*counts, config.touches])


#: The bins of the object probability's reliability table.
RELIABILITY_BINS = (0.0, 0.5, 0.7, 0.9, 0.99, 1.0)


def identify_summary(rows: list[dict[str, Any]], touches: tuple[int, ...] = (5, 10, 15, 20)) -> str:
    """The sweep's tables as Markdown: per policy and touch count, how often the most probable
    object is the truth, with probability >= 0.9, wrongly so, and the success; then the
    reliability of the object probability (every row, per policy)."""
    policies = sorted({str(r["policy"]) for r in rows})
    lines = [
        "| policy | touches | runs | right object | right, p >= 0.9 | wrong, p >= 0.9 | success | "
        "confident and wrong |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for policy in policies:
        for touch in touches:
            at = [r for r in rows if r["policy"] == policy and int(r["touch"]) == touch]
            if not at:
                continue
            n = len(at)
            right = [_true(r["right"]) for r in at]
            sure = [float(r["probability"]) >= 0.9 for r in at]
            success = [_true(r["success"]) for r in at]
            wrong = [float(r["confidence"]) >= 0.9 and not s for r, s in zip(at, success, strict=True)]
            lines.append(
                f"| {policy} | {touch} | {n} | {_share(sum(right), n)} | "
                f"{_share(sum(a and b for a, b in zip(right, sure, strict=True)), n)} | "
                f"{_share(sum((not a) and b for a, b in zip(right, sure, strict=True)), n)} | "
                f"{_share(sum(success), n)} | {sum(wrong)} |"
            )
    lines += ["", *identify_stop_lines(rows)]
    lines += [
        "",
        "Reliability of the object probability (every touch of every run):",
        "",
        "| policy | probability | rows | mean probability | right |",
        "|---|---|---|---|---|",
    ]
    for policy in policies:
        mine = [r for r in rows if r["policy"] == policy]
        for lo, hi in itertools.pairwise(RELIABILITY_BINS):
            inside = [
                r
                for r in mine
                if lo <= float(r["probability"]) < hi or (hi == 1.0 and float(r["probability"]) == 1.0)
            ]
            if inside:
                mean = float(np.mean([float(r["probability"]) for r in inside]))
                hits = sum(_true(r["right"]) for r in inside)
                lines.append(
                    f"| {policy} | [{lo:g}, {hi:g}{']' if hi == 1.0 else ')'} | {len(inside)} | {mean:.3f} | "
                    f"{_share(hits, len(inside))} |"
                )
    return "\n".join(lines) + "\n"


#: A run of an identification sweep: its policy and its index.
RunKey = tuple[str, int]


def identify_stops(rows: list[dict[str, Any]], threshold: float) -> dict[RunKey, dict[str, Any] | None]:
    """Each (policy, run)'s first row whose confidence (object *and* pose) reaches ``threshold``."""
    out: dict[RunKey, dict[str, Any] | None] = {}
    for r in sorted(rows, key=lambda r: (str(r["policy"]), int(r["run"]), int(r["touch"]))):
        key = (str(r["policy"]), int(r["run"]))
        out.setdefault(key, None)
        if out[key] is None and float(r["confidence"]) >= threshold:
            out[key] = r
    return out


def identify_stop_lines(
    rows: list[dict[str, Any]], thresholds: tuple[float, ...] = STOP_THRESHOLDS
) -> list[str]:
    """The stop rule of an identification sweep: acting on "object k, pose x" at the first
    confidence ≥ c, is the object right and the pose a success?"""
    lines = [
        "Stop rule: the first touch whose confidence (object and pose) reaches c; success at the "
        "stop is the right object and a successful pose, with its 95 % Wilson interval.",
        "",
        "| policy | c | stopped | median touches | success at the stop | wrong object at the stop |",
        "|---|---|---|---|---|---|",
    ]
    for policy in sorted({str(r["policy"]) for r in rows}):
        for c in thresholds:
            stops = [v for k, v in identify_stops(rows, c).items() if k[0] == policy]
            stopped = [r for r in stops if r is not None]
            wins = sum(_true(r["success"]) for r in stopped)
            _, low, high = wilson_interval(wins, len(stopped))
            cell = f"{wins}/{len(stopped)} ({100 * low:.0f}-{100 * high:.0f} %)" if stopped else "–"
            med = f"{np.median([int(r['touch']) for r in stopped]):g}" if stopped else "–"
            wrong = sum(not _true(r["right"]) for r in stopped)
            lines.append(f"| {policy} | {c:g} | {len(stopped)}/{len(stops)} | {med} | {cell} | {wrong} |")
    return lines


def _true(value: Any) -> bool:
    return value is True or str(value).lower() == "true"


def _share(part: int, whole: int) -> str:
    return f"{100.0 * part / whole:.0f} % ({part}/{whole})" if whole else "–"
