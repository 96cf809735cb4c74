"""The service's sessions: held in memory, logged to disk before each reply, reopened from the log."""

from __future__ import annotations

import json
import math
import os
import re
import threading
import time
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import _notices as notices
from ..errors import ActiveTouchError, InputError
from ..objects.model import ObjectModel
from ..planning.proposal import Proposal
from ..session import LibrarySession, TouchSession, open_session
from ..spec import SessionSpec

__all__ = ["WORKERS", "Entry", "ServiceError", "ServiceLimits", "SessionStore"]

#: Largest request body, bytes: a contact with its ray is about 150, so a batch of about 7,000.
MAX_BODY = 1024 * 1024
#: Defaults of :class:`ServiceLimits` (and of ``activetouch serve``'s options).
MAX_SESSIONS = 256
IDLE_TIMEOUT_S = 3600.0
READ_TIMEOUT_S = 10.0
#: Requests computed at once, by default: one per core (docs/service.md, "Under load").
WORKERS = os.cpu_count() or 1
#: A session id: 32 hex digits (uuid4), which also keeps a request from naming a path.
_SESSION_ID = re.compile(r"[0-9a-f]{32}")
#: How often the live view asks for the scene again, milliseconds.
LIVE_INTERVAL_MS = 1000
#: The named meshes a session may use without a data folder.
_NAMED = ("bunny", "stanford-bunny", "spot", "teapot")


class ServiceError(ActiveTouchError):
    """A request the service refuses: ``status`` is the HTTP status to answer."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class ServiceLimits:
    """What keeps a server from being worn down.

    Attributes
    ----------
    max_sessions : int
        Sessions held in memory at most; creating or reopening one more is refused
        with 503.
    idle_timeout_s : float
        Seconds after its last request at which a session leaves memory (its log
        stays on disk; the next request naming it reopens it).
    read_timeout_s : float
        Seconds a request body may take to arrive; a slower one gets 408 and its
        connection is closed.
    max_body : int
        Largest request body, bytes (413 beyond).
    workers : int
        Requests that compute at once (an update, a session's creation); the others wait
        their turn in order. Far more than the cores would share them among all the
        requests at once, so that a long one (a renewed search) takes as many times longer
        as there are requests.
    """

    max_sessions: int = MAX_SESSIONS
    idle_timeout_s: float = IDLE_TIMEOUT_S
    read_timeout_s: float = READ_TIMEOUT_S
    max_body: int = MAX_BODY
    workers: int = WORKERS

    def __post_init__(self) -> None:
        for name, flag in (("max_sessions", "--max-sessions"), ("workers", "--workers")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{flag} must be a positive integer; received {value!r}")
        for name, flag in (("idle_timeout_s", "--idle-timeout"), ("read_timeout_s", "--read-timeout")):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{flag} must be a positive number of seconds; received {value!r}")


@dataclass
class Entry:
    session: TouchSession | LibrarySession
    log: Path
    spec: dict[str, Any]
    lock: threading.Lock = field(default_factory=threading.Lock)
    used: float = field(default_factory=time.monotonic)
    #: Counts the changes of the evidence: the live view redraws when it moves.
    revision: int = 0
    #: The last touch proposed, and the revision it was proposed at.
    proposal: tuple[int, Proposal] | None = None
    #: What the library warned of while building the session (the mesh's size, its symmetry).
    notes: list[str] = field(default_factory=list)


class SessionStore:
    """The sessions of one server, their durable logs and the shared meshes.

    Parameters
    ----------
    state_dir : Path
        One append-only JSON-lines log per session: its creation, then each
        accepted contact and miss, in order.
    data_dir : Path, optional
        Mesh files a session may name (no path outside it is accepted).
    limits : ServiceLimits, optional
        The session cap and the idle timeout.
    """

    def __init__(
        self, state_dir: Path, data_dir: Path | None = None, limits: ServiceLimits | None = None
    ) -> None:
        self.state_dir = Path(state_dir)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self.data_dir = None if data_dir is None else Path(data_dir).resolve()
        self.limits = limits if limits is not None else ServiceLimits()
        self._sessions: dict[str, Entry] = {}
        self._models: dict[tuple[str, float | None], ObjectModel] = {}
        self._model_notes: dict[tuple[str, float | None], list[str]] = {}
        self._lock = threading.Lock()
        # A restarted server holds its sessions again: the most recently used first, up to the cap.
        logs = sorted(self.state_dir.glob("*.jsonl"), key=lambda p: p.stat().st_mtime, reverse=True)
        for log in logs[: self.limits.max_sessions]:
            if _SESSION_ID.fullmatch(log.stem):
                self._open(log.stem)

    def __len__(self) -> int:
        return len(self._sessions)

    @property
    def meshes(self) -> int:
        """Meshes loaded (each once, shared by its sessions)."""
        return len(self._models)

    @property
    def on_disk(self) -> int:
        """Session logs under the state folder (live or expired)."""
        return sum(1 for log in self.state_dir.glob("*.jsonl") if _SESSION_ID.fullmatch(log.stem))

    # meshes --------------------------------------------------------------------------

    def model(self, mesh: Any, scale_to: Any) -> ObjectModel:
        """The shared model of a mesh name (built-in) or a file under the data folder."""
        if not isinstance(mesh, str) or not mesh:
            raise ServiceError(400, "mesh must be a built-in name or a file name under the data folder")
        scale = None if scale_to is None else float(scale_to)
        key = (mesh, scale)
        with self._lock:
            if key not in self._models:
                with notices.collected() as notes:
                    self._models[key] = ObjectModel.load(self._mesh_source(mesh), scale_to=scale)
                self._model_notes[key] = list(notes)
            # What loading it said (a mesh of implausible size) concerns every session on it.
            notices.repeat(self._model_notes[key])
            return self._models[key]

    def _mesh_source(self, mesh: str) -> str:
        from ..objects import shapes

        if mesh in shapes.BUILTIN or mesh in _NAMED:
            return mesh
        known = ", ".join((*_NAMED, *shapes.BUILTIN))
        # The same input gets the same status with or without a data folder: 400, the body is wrong.
        if self.data_dir is None:
            raise ServiceError(
                400, f"unknown mesh {mesh!r}: not one of {known}, and no --data-dir to look in"
            )
        path = (self.data_dir / mesh).resolve()
        if not path.is_relative_to(self.data_dir):
            raise ServiceError(400, f"mesh {mesh!r} is outside the data folder")
        if not path.is_file():
            raise ServiceError(
                400, f"unknown mesh {mesh!r}: not one of {known}, nor a file in the data folder"
            )
        return str(path)

    # sessions ------------------------------------------------------------------------

    def create(self, spec: Any) -> str:
        """A new session from its specification; its log is written before the id is returned."""
        self._make_room()
        with notices.collected() as notes:
            session = self._build(spec)
        sid = uuid.uuid4().hex
        entry = Entry(session, self.state_dir / f"{sid}.jsonl", spec, notes=notes)
        _append(entry.log, {"create": spec})
        with self._lock:
            self._sessions[sid] = entry
        return sid

    def _build(self, spec: Any) -> TouchSession | LibrarySession:
        if not isinstance(spec, dict):
            raise ServiceError(400, "the body must be a JSON object")
        # The mesh first: an unknown one is the problem to fix before any other field.
        mesh = spec.get("mesh")
        for name in mesh.split(",") if isinstance(mesh, str) else mesh if isinstance(mesh, list) else []:
            if isinstance(name, str) and name.strip():
                self._mesh_source(name.strip())
        contract = SessionSpec.from_dict(spec)
        # A library session (mesh naming several, or a list of them) has one bank per mesh.
        models = [self.model(mesh, contract.scale_to) for mesh in contract.meshes]
        return open_session(contract, models)

    def _make_room(self) -> None:
        """Let idle sessions go; refuse with 503 when the cap is still reached."""
        self.expire()
        with self._lock:
            if len(self._sessions) >= self.limits.max_sessions:
                raise ServiceError(
                    503,
                    f"the server holds {len(self._sessions)} live sessions, its cap (--max-sessions); "
                    f"delete one, or retry once an idle one expires (--idle-timeout "
                    f"{self.limits.idle_timeout_s:g} s)",
                )

    def expire(self, now: float | None = None) -> list[str]:
        """Take the sessions idle for longer than the timeout out of memory (their logs stay)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            idle = [sid for sid, e in self._sessions.items() if now - e.used > self.limits.idle_timeout_s]
            for sid in idle:
                del self._sessions[sid]
        return idle

    def entry(self, sid: str) -> Entry:
        """The live session ``sid``, reopened from its log if it expired."""
        with self._lock:
            found = self._sessions.get(sid)
        if found is None:
            if not _SESSION_ID.fullmatch(sid) or not (self.state_dir / f"{sid}.jsonl").is_file():
                raise ServiceError(404, f"no session {sid!r}")
            self._make_room()
            found = self._open(sid)
        found.used = time.monotonic()
        return found

    def add(self, sid: str, kind: str, body: Any) -> dict[str, Any]:
        """Apply a contact, a miss, or a batch of them (a JSON list: one update); log it durably."""
        entry = self.entry(sid)
        if not isinstance(body, (dict, list)):
            raise ServiceError(400, "the body must be a JSON object, or a list of them (a batch)")
        with entry.lock, notices.collected() as notes:
            _apply(entry.session, kind, body)
            _append(entry.log, {kind: body})
            entry.revision += 1
            # What the library would warn of on stderr, in the reply: the client is far away.
            return {**entry.session.summary(), **({"warnings": notes} if notes else {})}

    def retract(self, sid: str, kind: str, index: str) -> dict[str, Any]:
        """Take back contact (or miss) ``index`` of a session; the retraction is logged as an event."""
        entry = self.entry(sid)
        if not re.fullmatch(r"[0-9]{1,9}", index):
            raise ServiceError(400, f"a {kind}'s index is a whole number from 0; received {index!r}")
        body = {"kind": kind, "index": int(index)}
        with entry.lock:
            _apply(entry.session, "retract", body)
            _append(entry.log, {"retract": body})
            entry.revision += 1
            return entry.session.summary()

    def delete(self, sid: str) -> None:
        """Forget a session and remove its log."""
        entry = self.entry(sid)
        with self._lock:
            self._sessions.pop(sid, None)
        entry.log.unlink(missing_ok=True)

    def _open(self, sid: str) -> Entry:
        """Rebuild a session from its log (a last line cut short by a crash is dropped)."""
        log = self.state_dir / f"{sid}.jsonl"
        text = log.read_text(encoding="utf-8")
        lines = text.splitlines()
        if text and not text.endswith("\n"):
            warnings.warn(f"{log.name}: its last line was cut short by a crash and is dropped", stacklevel=2)
            lines = lines[:-1]
            log.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
        if not lines:
            raise ServiceError(404, f"no session {sid!r}: its log is empty")
        events = [json.loads(line) for line in lines]
        spec = events[0]["create"]
        session = self._build(spec)
        for event in events[1:]:
            ((kind, body),) = event.items()
            _apply(session, kind, body)
        # The revision goes on from the events replayed: an open view of the session sees no step back.
        entry = Entry(session, log, spec, revision=len(events) - 1)
        with self._lock:
            self._sessions[sid] = entry
        return entry


def _apply(session: TouchSession | LibrarySession, kind: str, body: dict[str, Any] | list[Any]) -> None:
    """One contact or miss (an object), or a batch of them (a list), taken in one update; or a
    retraction (``kind="retract"``, body ``{kind, index}``)."""
    if kind == "retract":
        assert isinstance(body, dict)  # the store writes retractions itself
        session.retract(body["index"], body["kind"])
        return
    batch = body if isinstance(body, list) else [body]
    for item in batch:
        _check_fields(kind, item)
    if kind == "contact":
        if not isinstance(body, list):
            session.add_contact(
                body["point"],
                body.get("noise"),
                origin=body.get("origin"),
                direction=body.get("direction"),
                normal=body.get("normal"),
                normal_noise=body.get("normal_noise"),
            )
            return
        if not batch:
            raise ServiceError(400, "a batch of contacts is a non-empty list")
        with_rays = ["origin" in c for c in batch]
        if any(with_rays) and not all(with_rays):
            raise ServiceError(400, "in a batch, give every contact its ray (origin, direction), or none")
        noise = [c.get("noise") for c in batch]
        session.add_contacts(
            [c["point"] for c in batch],
            None if all(n is None for n in noise) else noise,
            origins=[c["origin"] for c in batch] if all(with_rays) else None,
            directions=[c["direction"] for c in batch] if all(with_rays) else None,
            **_batch_normals(batch),
        )
    elif isinstance(body, list):
        if not batch:
            raise ServiceError(400, "a batch of misses is a non-empty list")
        session.add_misses([m["origin"] for m in batch], [m["direction"] for m in batch])
    else:
        session.add_miss(body["origin"], body["direction"])


def _batch_normals(batch: list[Any]) -> dict[str, Any]:
    """A batch's ``normals`` and ``normal_noise`` keywords: NaN rows and s.d. where a contact has none."""
    if not any("normal" in c for c in batch):
        return {}
    nan = float("nan")
    normals = [c.get("normal") or [nan, nan, nan] for c in batch]
    noise = [nan if c.get("normal_noise") is None else c["normal_noise"] for c in batch]
    return {"normals": normals, "normal_noise": noise}


CONTACT_FIELDS = {"point", "noise", "origin", "direction", "normal", "normal_noise"}


def _check_fields(kind: str, item: Any) -> None:
    if kind == "contact":
        if not isinstance(item, dict) or "point" not in item or set(item) - CONTACT_FIELDS:
            raise ServiceError(
                400,
                "a contact is {point, noise, origin, direction, normal, normal_noise}; "
                f"received {_keys(item)}",
            )
    elif not isinstance(item, dict) or set(item) != {"origin", "direction"}:
        raise ServiceError(400, f"a miss is {{origin, direction}}; received {_keys(item)}")


def _keys(item: Any) -> Any:
    return sorted(item) if isinstance(item, dict) else type(item).__name__


def _append(path: Path, record: dict[str, Any]) -> None:
    """One JSON line, flushed and fsynced before returning."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(json.dumps(record, allow_nan=False) + "\n")
        handle.flush()
        os.fsync(handle.fileno())
