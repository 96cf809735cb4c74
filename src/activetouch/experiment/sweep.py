"""The paper's simulation protocol: episodes, paired seeds, sweeps, resumable results.

An episode (docs/method.md §4): a true pose, an initial estimate off by a random
rotation (XYZ Euler angles uniform in ±``init_rotation_deg``) and translation
(uniform in ±``init_translation_m`` per axis), three random touches, then the
policy's touches up to ``touches``. After every touch from the third on, all
contacts are registered from the initial estimate and the errors are recorded.
A ray that misses the object adds no contact, is counted in ``missed_rays`` and
the policy plans again.

Seeds are paired: run ``r`` of every policy shares the true pose, the initial
error and the first three touches (rays and noise); only what the policy chooses
differs. An episode's rows depend only on the configuration, the policy and the
run, so serial, multi-process and Dask sweeps write identical files.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ActiveTouchError, BackendError, InputError, ObservabilityError
from ..estimation.evidence import make_touches
from ..estimation.hypotheses import ESTIMATORS, HypothesesOptions, HypothesisFilter, as_registration
from ..estimation.prior import PosePrior
from ..estimation.tiqf import TIQFOptions, check_observable, register_to_model
from ..geometry.pose import Pose
from ..geometry.quaternion import quaternion_from_rotation, rotation_from_quaternion
from ..objects.model import ObjectModel
from ..planning.floor import cramer_rao, floor_rms
from ..planning.planner import RandomTouch, make_planner
from . import metrics
from .sensor import SimulatedSensor

__all__ = [
    "COLUMNS",
    "DEFAULT_ESTIMATORS",
    "DEFAULT_POLICIES",
    "ExperimentConfig",
    "run_episode",
    "run_experiment",
]

DEFAULT_POLICIES = ("kl", "renyi", "fisher", "bhattacharyya", "wasserstein", "random")
DEFAULT_ESTIMATORS = ESTIMATORS
COLUMNS = (
    "object",
    "estimator",
    "policy",
    "run",
    "seed",
    "touch",
    "position_error_m",
    "rotation_error_deg",
    "add_m",
    "adi_m",
    "decision_time_s",
    "missed_rays",
    "fallback",
    "residual_m",
    "iterations",
    "converged",
    "nees",
    "ambiguous",
    "belief",
    "crb_rotation_deg",
    "crb_position_m",
    "choices",
)
#: Criteria whose choices are recorded at every decision on the 6-D belief (``choices``).
COMPARED = ("dopt", "kl", "renyi", "bhattacharyya", "fisher", "wasserstein")
HARD_MISS_LIMIT = 1000
MAX_POOL_RESTARTS = 3
#: An episode's key: (object name, estimator, policy, run).
Episode = tuple[str, str, str, int]


def object_name(spec: str) -> str:
    """The name an object spec gets in results: ``"bunny"``, a built-in's name, or the file stem."""
    from ..objects import shapes
    from ..objects.model import BUNNY_NAMES

    if spec in BUNNY_NAMES:
        return "bunny"
    if spec in shapes.BUILTIN:
        return spec
    return Path(spec).stem


RESULTS = "results.csv"
LEDGER = "episodes.jsonl"
CONFIG = "config.json"


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything that determines a sweep's results (not how it is executed).

    Attributes
    ----------
    object : str
        ``"bunny"``, a built-in object, or a mesh path (the one-object form).
    objects : tuple of str
        Several objects in one sweep (overrides ``object``); run ``r`` of an object
        is paired across its estimators and policies, and uses the same seeds on
        every object.
    scale_to : float or None
        Longest side of the mesh after rescaling, metres.
    policies : tuple of str
        Criteria and/or ``"random"``.
    estimators : tuple of str
        ``"tiqf"`` (the paper's registration, from the initial pose) and/or
        ``"hypotheses"`` (:mod:`activetouch.hypotheses`, with the moment-matched
        Gaussian of the initial error as its prior). With ``"hypotheses"`` the
        criteria score the TIQF belief at the bank's estimate.
    runs, touches, candidates : int
        Runs per policy, touches per episode, valid candidates per decision.
    noise : float
        Contact noise standard deviation, metres.
    init_rotation_deg, init_translation_m : float
        Bounds of the initial pose error.
    seed : int
        Base seed of every random stream.
    random_touches : int
        Random touches before the policy takes over (TIQF needs 3 points).
    alpha : float
        Rényi order.
    max_misses : int
        Planned rays that may miss in a row before that touch is taken by the
        random policy instead (recorded in the ``fallback`` column); the
        criteria favour rays grazing the estimated silhouette, which keep missing
        the real object while the estimate is far off.
    metric_points : int
        ADD and ADI average over this many vertices (a fixed seeded subset; the
        nearest-point search of ADI still uses every vertex); 0 for all.
    max_incidence_deg : float or None
        Passed to the planner (see :class:`~activetouch.planner.NextBestTouch`).
    options : dict
        TIQF options (:class:`~activetouch.tiqf.TIQFOptions` fields).
    hypotheses : dict
        Hypothesis estimator options (:class:`~activetouch.hypotheses.HypothesesOptions` fields).
    belief : {"auto", "tiqf", "6d"}
        What the criteria score (:class:`~activetouch.planner.NextBestTouch`):
        ``"auto"`` is the TIQF 4x4 belief with the ``tiqf`` estimator (the paper)
        and the 6-D belief with ``hypotheses``. Recorded per row in ``belief``.
    """

    object: str = "bunny"
    objects: tuple[str, ...] = ()
    scale_to: float | None = None
    policies: tuple[str, ...] = DEFAULT_POLICIES
    estimators: tuple[str, ...] = DEFAULT_ESTIMATORS
    runs: int = 6
    touches: int = 30
    candidates: int = 100
    noise: float = 0.005
    init_rotation_deg: float = 30.0
    init_translation_m: float = 0.05
    seed: int = 0
    random_touches: int = 3
    alpha: float = 0.3
    max_misses: int = 10
    metric_points: int = 5000
    max_incidence_deg: float | None = None
    options: dict[str, Any] = field(default_factory=dict)
    hypotheses: dict[str, Any] = field(default_factory=dict)
    belief: str = "auto"

    def __post_init__(self) -> None:
        if self.belief not in ("auto", "tiqf", "6d"):
            raise InputError(f"belief must be 'auto', 'tiqf' or '6d'; received {self.belief!r}")
        if not self.policies:
            raise InputError("policies must name at least one policy")
        names = [object_name(o) for o in self.object_specs]
        if len(set(names)) != len(names):
            raise InputError(f"objects must have distinct names; received {', '.join(self.object_specs)}")
        if len(set(self.policies)) != len(self.policies):
            raise InputError(f"policies must not repeat; received {', '.join(self.policies)}")
        if not self.estimators or len(set(self.estimators)) != len(self.estimators):
            raise InputError(
                f"estimators must name one or more distinct estimators; received {self.estimators}"
            )
        unknown = [e for e in self.estimators if e not in ESTIMATORS]
        if unknown:
            raise InputError(f"unknown estimator(s) {', '.join(unknown)}; known: {', '.join(ESTIMATORS)}")
        HypothesesOptions.build(**self.hypotheses)
        checks = (
            ("runs", 1),
            ("touches", 3),
            ("candidates", 1),
            ("random_touches", 3),
            ("max_misses", 1),
            ("metric_points", 0),
        )
        for name, minimum in checks:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise InputError(f"{name} must be an integer >= {minimum}; received {value!r}")
        if self.random_touches > self.touches:
            raise InputError(
                f"touches ({self.touches}) must be at least random_touches ({self.random_touches})"
            )
        for name in ("noise", "init_rotation_deg", "init_translation_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be a non-negative number; received {value!r}")
        TIQFOptions.build(**self.options)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (tuples as lists)."""
        data = asdict(self)
        data["policies"] = list(self.policies)
        data["estimators"] = list(self.estimators)
        data["objects"] = list(self.objects)
        return data

    @property
    def object_specs(self) -> tuple[str, ...]:
        """The objects of the sweep, as given (names or mesh paths)."""
        return self.objects if self.objects else (self.object,)


# --- one episode ---------------------------------------------------------------------------


def _stream(config: ExperimentConfig, run: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(run, *key)))


def _policy_key(policy: str) -> int:
    return zlib.crc32(policy.encode())


def episode_poses(config: ExperimentConfig, run: int) -> tuple[Pose, Pose]:
    """The true pose and the initial estimate of run ``run`` (shared by all policies)."""
    rng = _stream(config, run, 0)
    truth_rot = Rotation.random(random_state=int(rng.integers(2**31)))
    truth = Pose(quaternion_from_rotation(truth_rot), rng.uniform(-0.2, 0.2, 3))
    error = Rotation.from_euler("xyz", rng.uniform(-1, 1, 3) * config.init_rotation_deg, degrees=True)
    initial = Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(truth.quaternion)),
        truth.translation + rng.uniform(-1, 1, 3) * config.init_translation_m,
    )
    return truth, initial


def metric_points(model: ObjectModel, count: int) -> np.ndarray:
    """The vertices ADD and ADI average over: a fixed seeded subset of ``count`` (0: all)."""
    if count == 0 or count >= len(model.vertices):
        return model.vertices
    index = np.sort(np.random.default_rng(0).choice(len(model.vertices), count, replace=False))
    return model.vertices[index]


class _Track:
    """The evidence of one episode and the estimator that turns it into an estimate."""

    def __init__(self, model: ObjectModel, config: ExperimentConfig, estimator: str, run: int, initial: Pose):
        self.model = model
        self.estimator = estimator
        self.options = TIQFOptions.build(**config.options)
        self.initial = initial
        self.noise = config.noise
        self.contacts: list[np.ndarray] = []
        self.origins: list[np.ndarray] = []
        self.directions: list[np.ndarray] = []
        self.misses: list[tuple[np.ndarray, np.ndarray]] = []
        self.bank: HypothesisFilter | None = None
        # The prior is the moment-matched Gaussian of the protocol's uniform initial
        # error; a zero bound still needs a proper (tiny) prior.
        self.prior = PosePrior.uniform(
            initial,
            max(np.radians(config.init_rotation_deg), 1e-6),
            max(config.init_translation_m, 1e-9),
        )
        if estimator == "hypotheses":
            opts = HypothesesOptions.build(**config.hypotheses)
            self.bank = HypothesisFilter(model, self.prior, opts, seed=_seed_int(config, run))
        self.belief: Any = None
        self.planning_belief = config.belief if config.belief != "auto" else ("6d" if self.bank else "tiqf")

    def add(self, contact: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> None:
        self.contacts.append(contact)
        self.origins.append(origin)
        self.directions.append(direction)

    def for_planner(self, estimate: Any) -> Any:
        """What the planner scores: the estimate itself, or the TIQF belief at the bank's estimate."""
        if self.bank is not None and self.planning_belief == "tiqf":
            return as_registration(self.model, estimate, np.array(self.contacts), self.options)
        return estimate

    def floor(self, truth: Pose) -> tuple[float, float]:
        """Cramér-Rao floors (rotation degrees, position metres) of the touches so far."""
        cov = cramer_rao(
            self.model,
            truth,
            np.array(self.origins),
            np.array(self.directions),
            max(self.noise, 1e-4),
            self.prior,
        )
        return floor_rms(cov, truth, self.model.centroid)

    def register(self) -> Any:
        """Estimate from every contact so far (raises ObservabilityError when too few)."""
        points = np.array(self.contacts)
        if self.bank is None:
            return register_to_model(self.model, points, self.initial, options=self.options)
        check_observable(points, "contacts")
        miss_o = np.array([m[0] for m in self.misses]).reshape(-1, 3)
        miss_d = np.array([m[1] for m in self.misses]).reshape(-1, 3)
        touches = make_touches(
            points,
            np.array(self.origins),
            np.array(self.directions),
            noise=max(self.noise, 1e-4),
            miss_origins=miss_o,
            miss_directions=miss_d,
        )
        self.belief = self.bank.update(touches)
        return self.belief


def _seed_int(config: ExperimentConfig, run: int) -> int:
    return int(_stream(config, run, 4).integers(2**31))


def run_episode(
    model: ObjectModel, config: ExperimentConfig, policy: str, run: int, estimator: str = "tiqf"
) -> list[dict[str, Any]]:
    """Simulate one episode and return its rows (one per touch from the third on).

    Run ``run`` shares its true pose, initial error and random first touches across
    policies and estimators; the policy's own streams are shared across estimators.
    """
    options = TIQFOptions.build(**config.options)
    truth, initial = episode_poses(config, run)
    track = _Track(model, config, estimator, run, initial)
    kwargs: dict[str, Any] = {"options": options, "max_incidence_deg": config.max_incidence_deg}
    first = RandomTouch(model, 1, **kwargs)
    kwargs.update(belief=track.planning_belief, noise=max(config.noise, 1e-4))
    planner = make_planner(model, policy, config.candidates, alpha=config.alpha, **kwargs)
    fallback_planner = RandomTouch(model, config.candidates, **kwargs)
    plan_prior = track.prior if track.planning_belief == "6d" else None
    points = metric_points(model, config.metric_points)
    shared_rng = _stream(config, run, 1)
    policy_rng = _stream(config, run, 2, _policy_key(policy))
    sensor = SimulatedSensor(model, truth, config.noise, shared_rng)
    contacts = track.contacts
    rows: list[dict[str, Any]] = []
    estimate: Any = None
    misses = 0
    fallback = False

    compare = COMPARED if track.planning_belief == "6d" else ()
    choices = ""

    def record(decision_time: float) -> None:
        assert estimate is not None
        pose = estimate.pose
        belief = track.belief
        crb_rotation, crb_position = track.floor(truth)
        rows.append(
            {
                "object": model.name,
                "estimator": estimator,
                "policy": policy,
                "run": run,
                "seed": config.seed,
                "touch": len(contacts),
                "position_error_m": metrics.position_error(pose, truth),
                "rotation_error_deg": metrics.rotation_error_deg(pose, truth),
                "add_m": metrics.add(points, pose, truth),
                "adi_m": metrics.adi(points, pose, truth, model.nearest_vertex_distance),
                "decision_time_s": decision_time,
                "missed_rays": misses,
                "fallback": fallback,
                "residual_m": estimate.residual,
                "iterations": estimate.iterations,
                "converged": estimate.converged,
                "nees": "" if belief is None else belief.nees(truth),
                "ambiguous": "" if belief is None else belief.ambiguous,
                "belief": track.planning_belief,
                "crb_rotation_deg": crb_rotation,
                "crb_position_m": crb_position,
                "choices": choices,
            }
        )

    # Random touches until the contacts fix a pose (three, unless they are collinear).
    while estimate is None:
        if misses > HARD_MISS_LIMIT:
            raise ActiveTouchError(f"episode {policy}/{run}: {misses} random rays missed the object")
        ray = first.candidates(initial, shared_rng)
        contact = sensor.touch(ray.origins[0], ray.directions[0])
        if contact is None:
            misses += 1
            track.misses.append((ray.origins[0], ray.directions[0]))
            continue
        track.add(contact, ray.origins[0], ray.directions[0])
        if len(contacts) >= config.random_touches:
            try:
                estimate = track.register()
            except ObservabilityError:
                continue
    record(0.0)
    # The policy's touches use their own streams from here on.
    sensor.rng = _stream(config, run, 3, _policy_key(policy))
    while len(contacts) < config.touches:
        misses = 0
        decision = 0.0
        fallback = False
        while True:
            fallback = misses >= config.max_misses
            start = time.perf_counter()
            proposal = (fallback_planner if fallback else planner).propose(
                track.for_planner(estimate), np.array(contacts), policy_rng, prior=plan_prior, compare=compare
            )
            decision += time.perf_counter() - start
            contact = sensor.touch(proposal.origin, proposal.direction)
            if contact is not None:
                break
            misses += 1
            track.misses.append((proposal.origin, proposal.direction))
            if misses > HARD_MISS_LIMIT:
                raise ActiveTouchError(
                    f"episode {policy}/{run}: {misses} rays in a row missed the object, random ones included"
                )
        track.add(contact, proposal.origin, proposal.direction)
        choices = ";".join(f"{name}={index}" for name, index in proposal.choices.items())
        estimate = track.register()
        record(decision)
    return rows


# --- storage -------------------------------------------------------------------------------


def _format(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _csv_block(rows: Iterable[dict[str, Any]], header: bool = False) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_format(row[c]) for c in COLUMNS])
    return buffer.getvalue()


def _append(path: Path, text: str) -> None:
    """Append ``text`` with one write and fsync, so a completed call is on disk whole."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def _replace(path: Path, text: str) -> None:
    """Write ``path`` atomically (temporary file, fsync, rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, str]]:
    """Rows of a results file; a final line cut short by a crash is dropped."""
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None or tuple(reader.fieldnames) != COLUMNS:
        raise InputError(
            f"{path} does not have the columns of an activetouch results file: {', '.join(COLUMNS)}"
        )
    return list(reader)


def _sort_key(config: ExperimentConfig) -> Callable[[dict[str, str]], tuple[int, int, int, int, int]]:
    objects = {object_name(o): i for i, o in enumerate(config.object_specs)}
    estimators = {e: i for i, e in enumerate(config.estimators)}
    order = {p: i for i, p in enumerate(config.policies)}
    return lambda row: (
        objects.get(row["object"], len(objects)),
        estimators.get(row["estimator"], len(estimators)),
        order.get(row["policy"], len(order)),
        int(row["run"]),
        int(row["touch"]),
    )


def _versions() -> dict[str, str]:
    found = {"python": sys.version.split()[0]}
    for name in (
        "activetouch",
        "numpy",
        "scipy",
        "trimesh",
        "embreex",
        "numba",
        "dask",
        "distributed",
        "matplotlib",
    ):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


# --- the sweep -----------------------------------------------------------------------------

# One model per process at a time: a sweep over many objects holds only the model of
# the object being run (episodes are ordered by object, so reloads are rare).
_MODEL_SLOT: dict[str, ObjectModel] = {}


def _model_for(config: ExperimentConfig, name: str) -> ObjectModel:
    if name not in _MODEL_SLOT:
        spec = {object_name(o): o for o in config.object_specs}[name]
        _MODEL_SLOT.clear()
        _MODEL_SLOT[name] = ObjectModel.load(spec, scale_to=config.scale_to)
    return _MODEL_SLOT[name]


def _init_worker(model: ObjectModel | None) -> None:
    _MODEL_SLOT.clear()
    if model is not None:
        _MODEL_SLOT[model.name] = model
    # Ctrl-C is the parent's to handle: a worker interrupted inside compiled code
    # would only report a garbled error.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_episode(config: ExperimentConfig, key: Episode) -> list[dict[str, Any]]:
    return _run_key(_model_for(config, key[0]), config, key)


def _run_key(model: ObjectModel, config: ExperimentConfig, key: Episode) -> list[dict[str, Any]]:
    _, estimator, policy, run = key
    return run_episode(model, config, policy, run, estimator)


@dataclass
class SweepReport:
    """What a sweep did."""

    out: Path
    episodes: int
    skipped: int
    seconds: float
    backend: str


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
    model: ObjectModel | None = None,
) -> SweepReport:
    """Run every (estimator, policy, run) episode and write ``results.csv``, ``config.json`` and the ledger.

    Parameters
    ----------
    config : ExperimentConfig
    out : path
        Output folder (created).
    workers : int
        Local worker processes (1: in this process).
    scheduler : str, optional
        Address of a running Dask distributed scheduler; overrides ``workers``.
    resume : bool
        Keep the finished episodes found in ``out`` and run only the rest.
    progress : bool, optional
        Show a progress bar; default: when standard error is a terminal.
    model : ObjectModel, optional
        The loaded object of a one-object sweep, if the caller has it already;
        otherwise each object is loaded where its episodes run, one at a time.

    Returns
    -------
    SweepReport

    Notes
    -----
    Each finished episode's rows are appended to ``results.csv`` in one write,
    then the episode is recorded in ``episodes.jsonl``; an interruption loses at
    most the episodes in flight, and ``resume=True`` drops any rows of episodes
    the ledger does not list before continuing. A worker process that dies is
    replaced and its episodes are run again (three times at most). At the end the
    rows are sorted by object, estimator, policy, run and touch.
    """
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out names a file, {str(folder)!r}; the output is a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output folder {str(folder)!r}: {exc.strerror}") from None
    results, ledger, config_path = folder / RESULTS, folder / LEDGER, folder / CONFIG
    done = _prepare(folder, config, resume)
    specs = config.object_specs
    if model is not None and len(specs) > 1:
        raise InputError("pass model= only for a one-object sweep; several objects are loaded by name")
    obj = model if model is not None else ObjectModel.load(specs[0], scale_to=config.scale_to)
    _replace(
        config_path,
        json.dumps(
            {"config": config.to_dict(), "versions": _versions(), "ray_backend": obj.ray_backend}, indent=2
        )
        + "\n",
    )
    first = obj if len(specs) == 1 else None
    _MODEL_SLOT.clear()
    _MODEL_SLOT[object_name(specs[0])] = obj
    todo = [
        (object_name(o), e, p, r)
        for o in specs
        for r in range(config.runs)
        for e in config.estimators
        for p in config.policies
        if (object_name(o), e, p, r) not in done
    ]
    show = sys.stderr.isatty() if progress is None else progress
    start = time.perf_counter()
    backend = f"dask {scheduler}" if scheduler else (f"{workers} processes" if workers > 1 else "serial")
    from tqdm import tqdm

    desc = (
        f"{len(specs)} object(s) x {len(config.estimators)} estimator(s) x "
        f"{len(config.policies)} policies x {config.runs} runs"
    )
    bar = tqdm(total=len(todo), disable=not show, unit="episode", desc=desc, file=sys.stderr)
    stop = threading.Event()
    previous = _install_interrupt(stop)
    try:
        for (name, estimator, policy, run), rows in _execute(first, config, todo, workers, scheduler, stop):
            _append(results, _csv_block(rows))
            entry = {"object": name, "estimator": estimator, "policy": policy, "run": run, "rows": len(rows)}
            _append(ledger, json.dumps(entry) + "\n")
            bar.update(1)
    finally:
        bar.close()
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if stop.is_set():
        raise KeyboardInterrupt
    rows_all = read_rows(results)
    rows_all.sort(key=_sort_key(config))
    _replace(results, _csv_block(rows_all, header=True))
    return SweepReport(folder, len(todo), len(done), time.perf_counter() - start, backend)


def _install_interrupt(stop: threading.Event) -> Any:
    """First Ctrl-C: stop after saving what is finished; second: abort at once."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        print("\nstopping: finished episodes are saved (Ctrl-C again to abort now)", file=sys.stderr)

    return signal.signal(signal.SIGINT, handler)


def _prepare(folder: Path, config: ExperimentConfig, resume: bool) -> set[Episode]:
    """Check the folder against ``resume`` and return the finished episodes."""
    results, ledger, config_path = folder / RESULTS, folder / LEDGER, folder / CONFIG
    if not resume:
        if results.exists() or ledger.exists():
            raise InputError(
                f"{folder} already holds results: pass --resume to continue that sweep, "
                "or choose another --out"
            )
        _replace(results, _csv_block([], header=True))
        return set()
    if not config_path.exists() or not results.exists():
        raise InputError(f"nothing to resume in {folder}: no {CONFIG} and {RESULTS} from an earlier sweep")
    try:
        saved = json.loads(config_path.read_text(encoding="utf-8"))["config"]
        if not isinstance(saved, dict):
            raise TypeError("'config' is not an object")
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise InputError(
            f"cannot resume {folder}: {CONFIG} is damaged ({type(exc).__name__}: {exc}); "
            "rerun without --resume into a new --out"
        ) from None
    current = config.to_dict()
    differing = sorted(k for k in current if saved.get(k) != current[k])
    if differing:
        raise InputError(
            f"cannot resume {folder}: its sweep used different {', '.join(differing)} "
            f"({', '.join(f'{k}={saved.get(k)!r}' for k in differing)})"
        )
    done: set[Episode] = set()
    if ledger.exists():
        for line in ledger.read_text(encoding="utf-8").splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue  # a ledger line cut short by a crash: that episode is redone
            name = entry.get("object", object_name(config.object_specs[0]))
            done.add((name, entry.get("estimator", "tiqf"), entry["policy"], int(entry["run"])))
    kept = [
        row
        for row in read_rows(results)
        if (row["object"], row["estimator"], row["policy"], int(row["run"])) in done
    ]
    _replace(results, _csv_block(kept, header=True))
    _replace(
        ledger,
        "".join(
            json.dumps({"object": o, "estimator": e, "policy": p, "run": r}) + "\n"
            for o, e, p, r in sorted(done)
        ),
    )
    return done


def _execute(
    model: ObjectModel | None,
    config: ExperimentConfig,
    todo: list[Episode],
    workers: int,
    scheduler: str | None,
    stop: threading.Event,
) -> Iterator[tuple[Episode, list[dict[str, Any]]]]:
    """Yield finished episodes as they complete, on the chosen backend, until ``stop`` is set."""
    if not todo:
        return
    if scheduler:
        yield from _execute_dask(model, config, todo, scheduler, stop)
        return
    if workers <= 1:
        for key in todo:
            rows = _worker_episode(config, key)
            if stop.is_set():
                return  # interrupted while this episode ran: it is in flight, not saved
            yield key, rows
        return
    remaining = list(todo)
    for attempt in range(MAX_POOL_RESTARTS + 1):
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(model,))
        futures: dict[Future[list[dict[str, Any]]], Episode] = {
            pool.submit(_worker_episode, config, key): key for key in remaining
        }
        pending = set(futures)
        broken = False
        try:
            while pending and not stop.is_set() and not broken:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for future in finished:
                    key = futures[future]
                    try:
                        rows = future.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    remaining.remove(key)
                    yield key, rows
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
        if not broken or stop.is_set():
            return
        # A worker died (killed, out of memory): the episodes not yet saved run again
        # on a fresh pool; they are deterministic, so the rows are the same.
        print(
            f"\na worker process died; rerunning {len(remaining)} unfinished episode(s) on a new pool "
            f"(restart {attempt + 1} of {MAX_POOL_RESTARTS})",
            file=sys.stderr,
        )
    raise ActiveTouchError(
        f"worker processes kept dying ({MAX_POOL_RESTARTS} restarts); finished episodes are saved: "
        "rerun with --resume"
    )


def _dask_episode(config: ExperimentConfig, key: Episode) -> list[dict[str, Any]]:
    """A Dask task: the worker loads the object it needs (one at a time) from its own data."""
    return _worker_episode(config, key)


def _execute_dask(
    model: ObjectModel | None,
    config: ExperimentConfig,
    todo: list[Episode],
    scheduler: str,
    stop: threading.Event,
) -> Iterator[tuple[Episode, list[dict[str, Any]]]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise BackendError("--scheduler needs Dask: run 'pip install \"activetouch[dask]\"'") from None
    try:
        client = Client(scheduler, timeout=20)
    except OSError as exc:
        raise ActiveTouchError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        # One object: send the loaded model once per worker. Several: each worker loads
        # them by name (ACTIVETOUCH_DATA_DIR on the workers), one at a time.
        shared = client.scatter(model, broadcast=True) if model is not None else None
        futures = {
            client.submit(
                _run_key if shared is not None else _dask_episode,
                *((shared, config, key) if shared is not None else (config, key)),
                pure=False,
                key=f"episode-{'-'.join(map(str, key))}-{time.time_ns()}",
            ): key
            for key in todo
        }
        try:
            for future in as_completed(futures):
                if stop.is_set():
                    return
                yield futures[future], future.result()
        finally:
            for future in futures:
                future.cancel()
    finally:
        client.close()
