"""An episode's replay: what a viewer needs to play it back touch by touch, stored beside results.csv.

A sweep writes ``replay/episodes.jsonl.gz`` (one JSON line per episode, gzip) and
``replay/meshes.json`` (each object's mesh decimated for display, once). results.csv
is not touched: a replay is keyed by its episode, ``(object, estimator, policy, run)``.

Compact by design: positions are integers in units of :data:`UNIT` (0.1 mm, world
frame), quaternions (``w, x, y, z``) times 10⁴, and of each decision's candidates
only :data:`REPLAY_CANDIDATES`, evenly spaced in rank from the best score to the
worst, so that the colours span the scores. The evidence (contacts, misses) is
stored once per episode; each frame says how many of each it had seen.
"""

from __future__ import annotations

import gzip
import json
import re
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import append_bytes, replace_bytes, replace_text
from ..errors import InputError
from ..estimation.log import EvidenceLog
from ..geometry.pose import Pose
from ..objects.display import display_mesh
from ..objects.model import ObjectModel
from ..planning.proposal import Proposal

__all__ = [
    "EPISODES",
    "MESHES",
    "REPLAY",
    "REPLAY_CANDIDATES",
    "UNIT",
    "EpisodeReplay",
    "encode_evidence",
    "encode_frame",
    "encode_mesh",
    "keep_replays",
    "pose_code",
    "read_meshes",
    "read_replays",
    "replay_key",
    "sort_replays",
    "stored_episodes",
    "write_meshes",
    "write_replay",
]

#: The folder beside results.csv, and its two files.
REPLAY = "replay"
EPISODES = "episodes.jsonl.gz"
MESHES = "meshes.json"
#: Metres per stored integer of a position: 0.1 mm, well below any contact noise.
UNIT = 1e-4
#: Quaternion components are stored times this.
QUATERNION_SCALE = 10_000
#: Candidates kept per decision, evenly spaced in rank over the scores.
REPLAY_CANDIDATES = 24
#: Modes kept per frame at most, by weight; lighter than MIN_WEIGHT are left out.
MAX_MODES = 8
MIN_WEIGHT = 1e-3

Key = tuple[str, str, str, int]


def _points(values: NDArray[np.float64]) -> list[Any]:
    """Positions (…, 3) or rows of them as integers of :data:`UNIT`."""
    return np.rint(np.asarray(values, dtype=np.float64) / UNIT).astype(np.int64).tolist()


def _pose(quaternion: NDArray[np.float64], translation: NDArray[np.float64]) -> list[int]:
    q = np.rint(np.asarray(quaternion) * QUATERNION_SCALE).astype(np.int64).tolist()
    return [*q, *_points(translation)]


def pose_code(pose: Pose) -> list[int]:
    """A pose as 7 integers: the quaternion ×10⁴, the translation in :data:`UNIT`."""
    return _pose(pose.quaternion, pose.translation)


def _significant(value: float, digits: int = 4) -> float | None:
    value = float(value)
    return float(f"{value:.{digits}g}") if np.isfinite(value) else None


def encode_mesh(model: ObjectModel) -> dict[str, Any]:
    """The model decimated for display (object frame), flat integer lists."""
    vertices, faces = display_mesh(model)
    return {
        "vertices": np.ravel(_points(vertices)).tolist(),
        "faces": faces.reshape(-1).tolist(),
        "faces_full": len(model.faces),
    }


def encode_frame(
    estimate: Any, proposal: Proposal | None, contacts: int, misses: int, **values: Any
) -> dict[str, Any]:
    """One moment of a session or an episode: the estimate, its modes and the ray chosen next.

    Parameters
    ----------
    estimate : PoseBelief, RegistrationResult or None
        The estimate after ``contacts`` contacts and ``misses`` missed rays.
    proposal : Proposal, optional
        The touch chosen from the previous estimate that brought the last contact (an
        episode), or the next one proposed (a live session).
    values
        Numbers shown beside the scene (``rotation_deg``, ``position_mm``, ...): kept
        with four significant digits; ``None`` and NaN are left out.
    """
    frame: dict[str, Any] = {"contacts": contacts, "misses": misses}
    if estimate is not None:
        frame["pose"] = pose_code(estimate.pose)
        modes = getattr(estimate, "modes", ())
        if modes:
            heavy = sorted(modes, key=lambda m: -m.weight)[:MAX_MODES]
            frame["modes"] = [
                [round(float(m.weight), 4), *_pose(m.quaternion, m.translation)]
                for m in heavy
                if m.weight >= MIN_WEIGHT
            ]
        confidence = getattr(estimate, "confidence", None)
        if confidence is not None:
            frame["confidence"] = round(float(confidence), 4)
        outliers = getattr(estimate, "likely_outliers", None)
        if outliers:
            frame["outliers"] = [int(i) for i in outliers]
    for name, value in values.items():
        if value is not None and value != "":
            kept = _significant(value) if isinstance(value, float) else value
            if kept is not None:
                frame[name] = kept
    if proposal is not None:
        frame["ray"] = _points(np.concatenate([proposal.origin, proposal.predicted_contact]))
        frame["criterion"] = proposal.criterion
        frame["score"] = _significant(proposal.score)
        if proposal.hit_probability is not None:
            frame["hit_probability"] = round(float(proposal.hit_probability), 3)
        scores = np.asarray(proposal.scores, dtype=np.float64)
        cands = proposal.candidates
        if len(scores) > 1 and np.ptp(scores) > 0:
            ranked = np.argsort(-scores, kind="stable")
            pick = ranked[np.unique(np.linspace(0, len(ranked) - 1, REPLAY_CANDIDATES).round().astype(int))]
            rays = np.concatenate([cands.origins[pick], cands.contacts[pick]], axis=1)
            frame["candidates"] = [
                [*ray, _significant(s)] for ray, s in zip(_points(rays), scores[pick], strict=True)
            ]
    return frame


def encode_evidence(log: EvidenceLog) -> dict[str, Any]:
    """The contacts (in :data:`UNIT`) and the missed rays: origin, and unit direction ×10⁴."""
    return {
        "contacts": _points(log.contacts.reshape(-1, 3)),
        "misses": [
            [*_points(ray[:3]), *np.rint(ray[3:] * QUATERNION_SCALE).astype(np.int64).tolist()]
            for ray in log.missed_rays
        ],
    }


class EpisodeReplay:
    """The frames of one episode as it runs; :meth:`to_dict` adds the evidence once, at the end."""

    def __init__(self, key: Key, truth: Pose):
        self.key = key
        self.truth = truth
        self.frames: list[dict[str, Any]] = []

    def add(self, log: EvidenceLog, estimate: Any, proposal: Proposal | None, row: dict[str, Any]) -> None:
        """The frame after a touch: ``row`` is the results row written for it."""
        self.frames.append(
            encode_frame(
                estimate,
                proposal,
                len(log.contacts),
                log.misses,
                rotation_deg=row["rotation_error_deg"],
                position_mm=row["position_error_m"] * 1e3,
                floor_deg=row["crb_rotation_deg"],
                fallback=bool(row["fallback"]) or None,
            )
        )

    def to_dict(self, log: EvidenceLog, false: list[int]) -> dict[str, Any]:
        obj, estimator, policy, run = self.key
        return {
            "object": obj,
            "estimator": estimator,
            "policy": policy,
            "run": run,
            "unit": UNIT,
            "truth": pose_code(self.truth),
            **encode_evidence(log),
            "false": [int(i) for i in false],
            "frames": self.frames,
        }


def replay_key(replay: dict[str, Any]) -> Key:
    return (str(replay["object"]), str(replay["estimator"]), str(replay["policy"]), int(replay["run"]))


def _folder(out: Path) -> Path:
    return Path(out) / REPLAY


def write_meshes(out: Path, models: list[ObjectModel]) -> Path:
    """``replay/meshes.json``: every object's display mesh, once."""
    folder = _folder(out)
    folder.mkdir(exist_ok=True)
    path = folder / MESHES
    replace_text(path, json.dumps({m.name: encode_mesh(m) for m in models}, separators=(",", ":")) + "\n")
    return path


def _line(replay: dict[str, Any]) -> str:
    return json.dumps(replay, separators=(",", ":"), allow_nan=False) + "\n"


def write_replay(out: Path, replay: dict[str, Any]) -> None:
    """Append one episode's replay: one line, one gzip member, one write."""
    folder = _folder(out)
    folder.mkdir(exist_ok=True)
    append_bytes(folder / EPISODES, gzip.compress(_line(replay).encode("utf-8"), mtime=0))


#: The key fields open every line (they are the dict's first keys): read without parsing the rest.
_KEY = re.compile(r'^\{"object":("(?:[^"\\]|\\.)*"),"estimator":("[^"]*"),"policy":("[^"]*"),"run":(\d+),')


def _lines(out: Path) -> Iterator[tuple[Key, str]]:
    """Each stored line with its episode. A last member cut short by a crash ends the reading
    (that episode is not in the ledger, and ``--resume`` runs it again)."""
    path = _folder(out) / EPISODES
    if not path.is_file():
        return
    with gzip.open(path, "rt", encoding="utf-8") as handle:
        try:
            for line in handle:
                found = _KEY.match(line)
                if found is None or not line.endswith("\n"):
                    continue
                obj, estimator, policy = (json.loads(found.group(k)) for k in (1, 2, 3))
                yield (obj, estimator, policy, int(found.group(4))), line
        except (EOFError, gzip.BadGzipFile, zlib.error):
            return


def stored_episodes(out: Path) -> list[Key]:
    """The episodes with a stored replay, in the file's order."""
    return [key for key, _ in _lines(out)]


def read_replays(out: Path, keys: set[Key] | None = None) -> dict[Key, dict[str, Any]]:
    """The stored replays by episode (only those in ``keys`` if given); ``{}`` when none were stored."""
    return {key: json.loads(line) for key, line in _lines(out) if keys is None or key in keys}


def read_meshes(out: Path) -> dict[str, Any]:
    """The display meshes of a sweep's objects (``{}`` when none were stored)."""
    path = _folder(out) / MESHES
    if not path.is_file():
        return {}
    try:
        meshes: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        raise InputError(f"{path} is damaged; rerun the sweep to write it again") from None
    return meshes


def keep_replays(out: Path, keys: set[Key]) -> None:
    """Drop the replays of episodes not in ``keys`` (a resumed sweep's unfinished ones)."""
    if (_folder(out) / EPISODES).is_file():
        _write_all(out, [line for key, line in _lines(out) if key in keys])


def sort_replays(out: Path, order: list[Key]) -> None:
    """Rewrite the replays in ``order``, one gzip stream: the same bytes from a serial or a
    parallel sweep."""
    if not (_folder(out) / EPISODES).is_file():
        return
    rank = {key: i for i, key in enumerate(order)}
    lines = dict(_lines(out))  # an episode stored twice (a rerun) keeps its last replay
    _write_all(out, [lines[k] for k in sorted(lines, key=lambda k: rank.get(k, len(rank)))])


def _write_all(out: Path, lines: list[str]) -> None:
    replace_bytes(_folder(out) / EPISODES, gzip.compress("".join(lines).encode("utf-8"), mtime=0))
