"""Sweeps: every (object, estimator, policy, run) episode, serially, on local processes or on Dask.

Results are appended episode by episode and recorded in a ledger, so an
interrupted sweep resumes without duplicated rows; an episode that cannot go on is
recorded as failed and the sweep goes on.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import append_text, replace_text
from ..errors import ActiveTouchError, BackendError, InputError
from ..objects.model import ObjectModel
from ..report.replay import keep_replays, replay_key, sort_replays, write_meshes, write_replay
from ..report.rows import RESULTS, read_rows
from .config import ExperimentConfig, object_name
from .episode import simulate_episode
from .storage import CONFIG, LEDGER, csv_block, failure_row, sort_key, versions

#: Configuration fields that change the report, not the rows: a sweep resumes with other values.
REPORT_ONLY = ("stop_at",)

__all__ = ["SweepReport", "run_experiment"]

MAX_POOL_RESTARTS = 3
#: An episode's key: (object name, estimator, policy, run).
Episode = tuple[str, str, str, int]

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


#: What a worker sends back for one episode: its rows and its replay (``None`` for a failure).
Outcome = tuple[list[dict[str, Any]], dict[str, Any] | None]


def _worker_episode(config: ExperimentConfig, key: Episode) -> Outcome:
    return _run_key(_model_for(config, key[0]), config, key)


def _run_key(model: ObjectModel, config: ExperimentConfig, key: Episode) -> Outcome:
    """The rows and replay of one episode, or its one failure row when it cannot go on."""
    _, estimator, policy, run = key
    try:
        return simulate_episode(model, config, policy, run, estimator)
    except ActiveTouchError as exc:
        return [failure_row(key, config.seed, f"{type(exc).__name__}: {exc}")], None


@dataclass
class SweepReport:
    """What a sweep did."""

    out: Path
    episodes: int
    skipped: int
    seconds: float
    backend: str
    #: Episodes recorded as failed in the results (this run's and earlier ones'), with their reasons.
    failures: dict[Episode, str] = field(default_factory=dict)


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    progress: bool | None = None,
    model: ObjectModel | None = None,
    replay: bool = True,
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
    retry_failed : bool
        With ``resume``: run the episodes recorded as failed again (by default
        they stay failed; the same seed fails the same way).
    progress : bool, optional
        Show a progress bar; default: when standard error is a terminal.
    model : ObjectModel, optional
        The loaded object of a one-object sweep, if the caller has it already;
        otherwise each object is loaded where its episodes run, one at a time.
    replay : bool
        Also store each episode's replay in ``out/replay/`` (:mod:`.replay`): what
        ``report.html`` and ``activetouch view`` play back. results.csv is the same
        either way.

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
    specs = config.object_specs
    if model is not None and len(specs) > 1:
        raise InputError("pass model= only for a one-object sweep; several objects are loaded by name")
    # The meshes load before anything is written: a missing one leaves no folder to resume.
    obj = model if model is not None else ObjectModel.load(specs[0], scale_to=config.scale_to)
    # Which file ran, by its sha256: "bunny" (shipped) and "stanford-bunny" (the scan) differ.
    models = [obj] + [ObjectModel.load(spec, scale_to=config.scale_to) for spec in specs[1:]]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output folder {str(folder)!r}: {exc.strerror}") from None
    results, ledger, config_path = folder / RESULTS, folder / LEDGER, folder / CONFIG
    done, failures = _prepare(folder, config, resume, retry_failed)
    keep_replays(folder, done)
    meshes = {
        object_name(spec): {
            **m.source,
            "faces": len(m.faces),
            # The group the errors are taken up to (and the estimator uses, unless told not to).
            **({"symmetry": m.symmetry.label} if config.symmetry else {}),
        }
        for spec, m in zip(specs, models, strict=True)
    }
    replace_text(
        config_path,
        json.dumps(
            {
                "config": config.to_dict(),
                "versions": versions(),
                "ray_backend": obj.ray_backend,
                "meshes": meshes,
            },
            indent=2,
        )
        + "\n",
    )
    if replay:
        write_meshes(folder, models)
    del models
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
        f"{len(config.policies)} polic{'y' if len(config.policies) == 1 else 'ies'} x {config.runs} "
        f"run{'' if config.runs == 1 else 's'}"
    )
    bar = tqdm(total=len(todo), disable=not show, unit="episode", desc=desc, file=sys.stderr)
    stop = threading.Event()
    previous = _install_interrupt(stop)
    try:
        for (name, estimator, policy, run), (rows, episode) in _execute(
            first, config, todo, workers, scheduler, stop
        ):
            append_text(results, csv_block(rows))
            if replay and episode is not None:
                write_replay(folder, episode)
            entry: dict[str, Any] = {
                "object": name,
                "estimator": estimator,
                "policy": policy,
                "run": run,
                "rows": len(rows),
            }
            if rows[0]["failure"]:
                entry["failed"] = failures[(name, estimator, policy, run)] = rows[0]["failure"]
            append_text(ledger, json.dumps(entry) + "\n")
            bar.update(1)
    finally:
        bar.close()
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if stop.is_set():
        raise KeyboardInterrupt
    rows_all = read_rows(results)
    rows_all.sort(key=sort_key(config))
    replace_text(results, csv_block(rows_all, header=True))
    if replay:
        # The episodes in the order of their (sorted) rows.
        sort_replays(folder, list(dict.fromkeys(replay_key(row) for row in rows_all)))
    return SweepReport(folder, len(todo), len(done), time.perf_counter() - start, backend, failures)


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


def _prepare(
    folder: Path, config: ExperimentConfig, resume: bool, retry_failed: bool
) -> tuple[set[Episode], dict[Episode, str]]:
    """Check the folder against ``resume``; the finished episodes and the failed ones among them."""
    results, ledger, config_path = folder / RESULTS, folder / LEDGER, folder / CONFIG
    if not resume:
        if retry_failed:
            raise InputError("--retry-failed goes with --resume")
        if results.exists() or ledger.exists():
            raise InputError(
                f"{folder} already holds results: pass --resume to continue that sweep, "
                "or choose another --out"
            )
        replace_text(results, csv_block([], header=True))
        return set(), {}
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
    differing = sorted(k for k in current if k not in REPORT_ONLY and saved.get(k) != current[k])
    if differing:
        raise InputError(
            f"cannot resume {folder}: its sweep used different {', '.join(differing)} "
            f"({', '.join(f'{k}={saved.get(k)!r}' for k in differing)})"
        )
    ran_with = str(
        json.loads(config_path.read_text(encoding="utf-8")).get("versions", {}).get("activetouch", "")
    )
    if _release(ran_with) != _release(versions()["activetouch"]):
        # Defaults change between releases (the estimator's, the planner's): the rows of two
        # releases are two methods, and one results.csv must hold one.
        raise InputError(
            f"cannot resume {folder}: its sweep ran with activetouch {ran_with or 'of an unknown version'}, "
            f"this is {versions()['activetouch']}; rerun into a new --out"
        )
    entries: dict[Episode, dict[str, Any]] = {}
    if ledger.exists():
        for line in ledger.read_text(encoding="utf-8").splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue  # a ledger line cut short by a crash: that episode is redone
            name = entry.get("object", object_name(config.object_specs[0]))
            key = (name, entry.get("estimator", "tiqf"), entry["policy"], int(entry["run"]))
            if retry_failed and "failed" in entry:
                continue
            entries[key] = {"object": key[0], "estimator": key[1], "policy": key[2], "run": key[3]}
            if "failed" in entry:
                entries[key]["failed"] = entry["failed"]
    kept = [
        row
        for row in read_rows(results)
        if (row["object"], row["estimator"], row["policy"], int(row["run"])) in entries
    ]
    replace_text(results, csv_block(kept, header=True))
    replace_text(ledger, "".join(json.dumps(entries[key]) + "\n" for key in sorted(entries)))
    failures = {key: entry["failed"] for key, entry in entries.items() if "failed" in entry}
    return set(entries), failures


def _release(version: str) -> str:
    """A version's major and minor numbers (``0.7`` of ``0.7.1``), the release of its defaults."""
    return ".".join(version.split(".")[:2])


def _execute(
    model: ObjectModel | None,
    config: ExperimentConfig,
    todo: list[Episode],
    workers: int,
    scheduler: str | None,
    stop: threading.Event,
) -> Iterator[tuple[Episode, Outcome]]:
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
        futures: dict[Future[Outcome], Episode] = {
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


def _dask_episode(config: ExperimentConfig, key: Episode) -> Outcome:
    """A Dask task: the worker loads the object it needs (one at a time) from its own data."""
    return _worker_episode(config, key)


def _execute_dask(
    model: ObjectModel | None,
    config: ExperimentConfig,
    todo: list[Episode],
    scheduler: str,
    stop: threading.Event,
) -> Iterator[tuple[Episode, Outcome]]:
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
