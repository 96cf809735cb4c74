"""The service's HTTP face: the FastAPI routes over a :class:`~.store.SessionStore`, and ``serve``."""

# No ``from __future__ import annotations`` here: FastAPI reads the routes' annotations at
# run time, and ``Request`` is imported inside ``create_app`` (the extra is optional).
import asyncio
import functools
import hmac
import json
import math
import sys
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import ActiveTouchError, BackendError, InputError
from ..objects.model import ObjectModel
from ..report.pages import live_page
from ..report.replay import encode_mesh
from ..visualize import session_scene
from .store import LIVE_INTERVAL_MS, Entry, ServiceError, ServiceLimits, SessionStore

__all__ = ["check_bind", "create_app", "serve"]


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
    limiter: list[Any] = []  # made on the event loop, at the first request that computes

    async def off_loop(fn: Any, *args: Any) -> Any:
        """CPU-bound work in a worker thread, off the event loop (the kernels release the GIL),
        at most ``limits.workers`` at once and the rest in their order of arrival."""
        import anyio.to_thread

        if not limiter:
            limiter.append(anyio.CapacityLimiter(limits.workers))
        return await anyio.to_thread.run_sync(fn, *args, limiter=limiter[0])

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
            "workers": limits.workers,
            "meshes": store.meshes,
        }

    @app.post("/v1/sessions", status_code=201)
    async def create(request: Request) -> dict[str, Any]:
        spec = await body_of(request)
        sid = await off_loop(store.create, spec)
        entry = store.entry(sid)
        return {"id": sid, **entry.session.summary(), **({"warnings": entry.notes} if entry.notes else {})}

    @app.post("/v1/sessions/{sid}/contacts")
    async def contact(sid: str, request: Request) -> dict[str, Any]:
        return await off_loop(store.add, sid, "contact", await body_of(request))

    @app.post("/v1/sessions/{sid}/misses")
    async def miss(sid: str, request: Request) -> dict[str, Any]:
        return await off_loop(store.add, sid, "miss", await body_of(request))

    @app.delete("/v1/sessions/{sid}/contacts/{index}")
    async def retract_contact(sid: str, index: str) -> dict[str, Any]:
        return await off_loop(store.retract, sid, "contact", index)

    @app.delete("/v1/sessions/{sid}/misses/{index}")
    async def retract_miss(sid: str, index: str) -> dict[str, Any]:
        return await off_loop(store.retract, sid, "miss", index)

    @app.get("/v1/sessions/{sid}/estimate")
    def estimate(sid: str, stop_at: str | None = None) -> dict[str, Any]:
        """The estimate; ``done`` at the session's stop, or at ``?stop_at=C`` when given."""
        entry = store.entry(sid)
        with entry.lock:
            summary = entry.session.summary()
            if stop_at is not None and "done" in summary:
                try:
                    threshold = float(stop_at)
                except ValueError:
                    raise InputError(
                        f"stop_at must be a confidence in (0, 1]; received {stop_at!r}"
                    ) from None
                summary.update(stop_at=threshold, done=entry.session.done(threshold))
            return summary

    @app.get("/v1/sessions/{sid}/next-touch")
    def next_touch(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            proposal = entry.session.propose()
            entry.proposal = (entry.revision, proposal)
            return proposal.to_dict()

    def scene_of(entry: Entry, with_mesh: bool) -> dict[str, Any]:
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
