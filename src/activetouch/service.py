"""``activetouch serve``: touch sessions over HTTP/JSON that survive a crash.

A robot stack that runs elsewhere (a C++ controller, a ROS 2 node) creates a session,
posts every contact or missed ray, and asks for the estimate and the next touch.
The server holds the meshes (loaded once, shared by the sessions) and the banks of
hypotheses. Every accepted contact or miss, and every retraction of one (``DELETE
/v1/sessions/{id}/contacts/{index}``, ``.../misses/{index}``), is appended to the session's log under
``--state-dir`` and fsynced before the reply; a restarted server replays the logs
and has every session with the same estimate and the same next touch, bit for bit.

The JSON is the library's own: a session is created from a
:class:`~activetouch.spec.SessionSpec` (``SessionSpec.to_dict()``'s keys, every one
but ``mesh`` optional), the estimate routes answer
:meth:`TouchSession.summary <activetouch.session.TouchSession.summary>` and the next
touch is :meth:`Proposal.to_dict <activetouch.planning.planner.Proposal.to_dict>`.
Every answer that is not 2xx is ``{"error": "<one line>"}``.

A person watches a session at ``GET /v1/sessions/{id}/view``: a page (``report.pages``)
that draws the session in 3-D and asks ``GET /v1/sessions/{id}/scene`` again every
second, redrawing when the evidence, or the proposal made at it, changed. Behind the
token like every route; the page alone may take it as ``?token=``, since a browser
cannot send a header when it opens an address.

The server cannot be worn down: a body that arrives slower than ``read_timeout_s``
gets 408 and its connection is closed; at most ``max_sessions`` sessions are held in
memory (503 beyond); a session unused for ``idle_timeout_s`` leaves memory, its log
stays on disk, and the next request naming it reopens it from the log.

Needs the ``serve`` extra (FastAPI and uvicorn): ``pip install "activetouch[serve]"``.
"""

# No ``from __future__ import annotations`` here: FastAPI reads the routes' annotations at
# run time, and ``Request`` is imported inside ``create_app`` (the extra is optional).
import asyncio
import functools
import hmac
import json
import math
import os
import re
import sys
import threading
import time
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .errors import ActiveTouchError, BackendError, InputError
from .estimation.belief import pose_with_covariance
from .objects.model import ObjectModel
from .planning.proposal import Proposal
from .report.pages import live_page
from .report.replay import encode_mesh
from .session import LibrarySession, TouchSession, open_session
from .spec import SessionSpec
from .visualize import session_scene

__all__ = ["ServiceError", "ServiceLimits", "SessionStore", "create_app", "pose_with_covariance", "serve"]

#: Largest request body, bytes: a contact with its ray is about 150, so a batch of about 7,000.
MAX_BODY = 1024 * 1024
#: Defaults of :class:`ServiceLimits` (and of ``activetouch serve``'s options).
MAX_SESSIONS = 256
IDLE_TIMEOUT_S = 3600.0
READ_TIMEOUT_S = 10.0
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
    """

    max_sessions: int = MAX_SESSIONS
    idle_timeout_s: float = IDLE_TIMEOUT_S
    read_timeout_s: float = READ_TIMEOUT_S
    max_body: int = MAX_BODY

    def __post_init__(self) -> None:
        if (
            isinstance(self.max_sessions, bool)
            or not isinstance(self.max_sessions, int)
            or self.max_sessions < 1
        ):
            raise InputError(f"--max-sessions must be a positive integer; received {self.max_sessions!r}")
        for name, flag in (("idle_timeout_s", "--idle-timeout"), ("read_timeout_s", "--read-timeout")):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"{flag} must be a positive number of seconds; received {value!r}")


@dataclass
class _Entry:
    session: TouchSession | LibrarySession
    log: Path
    spec: dict[str, Any]
    lock: threading.Lock = field(default_factory=threading.Lock)
    used: float = field(default_factory=time.monotonic)
    #: Counts the changes of the evidence: the live view redraws when it moves.
    revision: int = 0
    #: The last touch proposed, and the revision it was proposed at.
    proposal: tuple[int, Proposal] | None = None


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
        self._sessions: dict[str, _Entry] = {}
        self._models: dict[tuple[str, float | None], ObjectModel] = {}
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
                self._models[key] = ObjectModel.load(self._mesh_source(mesh), scale_to=scale)
            return self._models[key]

    def _mesh_source(self, mesh: str) -> str:
        from .objects import shapes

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
        session = self._build(spec)
        sid = uuid.uuid4().hex
        entry = _Entry(session, self.state_dir / f"{sid}.jsonl", spec)
        _append(entry.log, {"create": spec})
        with self._lock:
            self._sessions[sid] = entry
        return sid

    def _build(self, spec: Any) -> TouchSession | LibrarySession:
        if not isinstance(spec, dict):
            raise ServiceError(400, "the body must be a JSON object")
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

    def entry(self, sid: str) -> _Entry:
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
        with entry.lock:
            _apply(entry.session, kind, body)
            _append(entry.log, {kind: body})
            entry.revision += 1
            return entry.session.summary()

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

    def _open(self, sid: str) -> _Entry:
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
        entry = _Entry(session, log, spec, revision=len(events) - 1)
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


def create_app(store: SessionStore, token: str | None = None) -> Any:
    """The FastAPI application of a store (every route JSON; metres, radians, ``w, x, y, z``)."""
    try:
        from fastapi import FastAPI, Request
        from fastapi.exceptions import RequestValidationError
        from fastapi.responses import HTMLResponse, JSONResponse
        from starlette.exceptions import HTTPException
    except ImportError:
        raise BackendError('the service needs the serve extra: pip install "activetouch[serve]"') from None

    app = FastAPI(title="activetouch", version=__version__)
    limits = store.limits

    def fail(status: int, message: str) -> Any:
        # A refused request whose body may still be arriving (408, 413) ends its connection.
        headers = {"connection": "close"} if status in (408, 413) else None
        return JSONResponse({"error": message.splitlines()[0]}, status_code=status, headers=headers)

    @app.middleware("http")
    async def guard(request: Request, call_next: Any) -> Any:
        length = request.headers.get("content-length")
        if length is not None and length.isdigit() and int(length) > limits.max_body:
            return fail(413, f"the body is larger than {limits.max_body} bytes")
        if token is not None and request.url.path not in ("/v1/health",):
            given = request.headers.get("authorization", "")
            if not given and request.method == "GET" and request.url.path.endswith("/view"):
                # A browser opening the live view cannot send a header: ?token= in its address.
                given = f"Bearer {request.query_params.get('token', '')}"
            if not hmac.compare_digest(given.encode(), f"Bearer {token}".encode()):
                return fail(401, "missing or wrong token: send Authorization: Bearer <token>")
        try:
            return await call_next(request)
        except Exception as exc:  # never a traceback to a client
            return fail(500, f"internal error: {type(exc).__name__}")

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> Any:
        return fail(exc.status, str(exc))

    @app.exception_handler(ActiveTouchError)
    async def input_error(request: Request, exc: ActiveTouchError) -> Any:
        return fail(400 if isinstance(exc, InputError) else 422, str(exc))

    @app.exception_handler(RequestValidationError)
    async def bad_json(request: Request, exc: RequestValidationError) -> Any:
        return fail(400, "the body is not valid JSON")

    @app.exception_handler(HTTPException)
    async def routing_error(request: Request, exc: HTTPException) -> Any:
        words = {
            404: f"no route {request.url.path}",
            405: f"{request.method} is not allowed on {request.url.path}",
        }
        return fail(exc.status_code, words.get(exc.status_code, str(exc.detail)))

    async def body_of(request: Request) -> Any:
        try:
            raw = await asyncio.wait_for(request.body(), limits.read_timeout_s)
        except TimeoutError:
            raise ServiceError(
                408, f"the body did not arrive within {limits.read_timeout_s:g} s (--read-timeout)"
            ) from None
        if len(raw) > limits.max_body:
            raise ServiceError(413, f"the body is larger than {limits.max_body} bytes")
        try:
            return json.loads(raw, parse_constant=_refuse_constant)
        except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
            raise ServiceError(400, f"the body is not valid JSON ({exc})") from None

    @app.get("/v1/health")
    def health() -> dict[str, Any]:
        store.expire()
        return {
            "status": "ok",
            "version": __version__,
            "sessions": len(store),
            "sessions_on_disk": store.on_disk,
            "max_sessions": limits.max_sessions,
            "meshes": store.meshes,
        }

    @app.post("/v1/sessions", status_code=201)
    async def create(request: Request) -> dict[str, Any]:
        spec = await body_of(request)
        sid = await _off_loop(store.create, spec)
        return {"id": sid, **store.entry(sid).session.summary()}

    @app.post("/v1/sessions/{sid}/contacts")
    async def contact(sid: str, request: Request) -> dict[str, Any]:
        return await _off_loop(store.add, sid, "contact", await body_of(request))

    @app.post("/v1/sessions/{sid}/misses")
    async def miss(sid: str, request: Request) -> dict[str, Any]:
        return await _off_loop(store.add, sid, "miss", await body_of(request))

    @app.delete("/v1/sessions/{sid}/contacts/{index}")
    async def retract_contact(sid: str, index: str) -> dict[str, Any]:
        return await _off_loop(store.retract, sid, "contact", index)

    @app.delete("/v1/sessions/{sid}/misses/{index}")
    async def retract_miss(sid: str, index: str) -> dict[str, Any]:
        return await _off_loop(store.retract, sid, "miss", index)

    @app.get("/v1/sessions/{sid}/estimate")
    def estimate(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            return entry.session.summary()

    @app.get("/v1/sessions/{sid}/next-touch")
    def next_touch(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            proposal = entry.session.propose()
            entry.proposal = (entry.revision, proposal)
            return proposal.to_dict()

    def scene_of(entry: _Entry, with_mesh: bool) -> dict[str, Any]:
        with entry.lock:
            session = entry.session
            shown = entry.proposal[1] if entry.proposal and entry.proposal[0] == entry.revision else None
            # The revision the page compares: the evidence's, and whether a proposal is shown.
            scene = session_scene(session, shown, f"{entry.revision}{'' if shown is None else '+'}")
            if with_mesh:
                scene["mesh"] = _display(session.model)
        return scene

    @app.get("/v1/sessions/{sid}/view")
    def view(sid: str) -> Any:
        scene = scene_of(store.entry(sid), with_mesh=True)
        mesh = scene.pop("mesh")
        title = f"session {sid[:8]} · {scene['object']}"
        page = live_page(title, scene, mesh, f"/v1/sessions/{sid}/scene", LIVE_INTERVAL_MS)
        return HTMLResponse(page, headers={"cache-control": "no-store"})

    @app.get("/v1/sessions/{sid}/scene")
    def scene(sid: str, shown: str | None = None) -> dict[str, Any]:
        """The live view's data; the mesh only when the object differs from ``shown``."""
        entry = store.entry(sid)
        return scene_of(entry, with_mesh=shown != entry.session.model.name)

    @app.get("/v1/sessions/{sid}")
    def evidence(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            data = entry.session.to_dict()
        return {
            "spec": data["spec"],
            "contacts": data["contacts"],
            "misses": data["misses"],
            "events": data["events"],
        }

    @app.delete("/v1/sessions/{sid}")
    def delete(sid: str) -> dict[str, Any]:
        store.delete(sid)
        return {"deleted": sid}

    return app


@functools.lru_cache(maxsize=32)
def _display(model: ObjectModel) -> dict[str, Any]:
    """A model's display mesh, made once per mesh: every view of its sessions shares it."""
    return encode_mesh(model)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number the service accepts")


async def _off_loop(fn: Any, *args: Any) -> Any:
    """CPU-bound work in the thread pool, off the event loop (the kernels release the GIL)."""
    from starlette.concurrency import run_in_threadpool

    return await run_in_threadpool(fn, *args)


def check_bind(host: str, token: str | None) -> None:
    """Refuse a non-loopback address without a token."""
    loopback = host in ("localhost", "::1") or host.startswith("127.")
    if not loopback and token is None:
        raise InputError(f"refusing to serve on {host} without a token: pass --token-file, or bind 127.0.0.1")


def serve(
    host: str,
    port: int,
    state_dir: Path,
    data_dir: Path | None,
    token_file: Path | None,
    limits: ServiceLimits | None = None,
) -> None:
    """Run the server until interrupted; print one line with its URL once it listens."""
    try:
        import uvicorn
    except ImportError:
        raise BackendError('the service needs the serve extra: pip install "activetouch[serve]"') from None
    token = None
    if token_file is not None:
        try:
            token = Path(token_file).read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise InputError(f"cannot read the token file {str(token_file)!r}: {exc.strerror}") from None
        if not token:
            raise InputError(f"the token file {str(token_file)!r} is empty")
    check_bind(host, token)
    if not math.isfinite(port) or not 0 <= port < 65536:
        raise InputError(f"--port must be in 0..65535; received {port}")
    store = SessionStore(state_dir, data_dir, limits)
    config = uvicorn.Config(create_app(store, token), host=host, port=port, log_level="warning")

    class _Announcing(uvicorn.Server):
        async def startup(self, sockets: Any = None) -> None:
            await super().startup(sockets)
            if self.started:
                bound = self.servers[0].sockets[0].getsockname()
                where = f"[{bound[0]}]" if ":" in bound[0] else bound[0]
                print(
                    f"activetouch serve: listening on http://{where}:{bound[1]} "
                    f"({len(store)} sessions from {state_dir}; Ctrl-C stops)",
                    flush=True,
                )

    _Announcing(config).run()
    print("activetouch serve: stopped", file=sys.stderr)
