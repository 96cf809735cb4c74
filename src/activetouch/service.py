"""``activetouch serve``: touch sessions over HTTP/JSON that survive a crash.

A robot stack that runs elsewhere (a C++ controller, a ROS 2 node) creates a session,
posts every contact or missed ray, and asks for the estimate and the next touch.
The server holds the meshes (loaded once, shared by the sessions) and the banks of
hypotheses. Every accepted contact or miss is appended to the session's log under
``--state-dir`` and fsynced before the reply; a restarted server replays the logs
and has every session with the same estimate and the same next touch, bit for bit.

Needs the ``serve`` extra (FastAPI and uvicorn): ``pip install "activetouch[serve]"``.
"""

# No ``from __future__ import annotations`` here: FastAPI reads the routes' annotations at
# run time, and ``Request`` is imported inside ``create_app`` (the extra is optional).
import hmac
import json
import math
import os
import threading
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import __version__
from .errors import ActiveTouchError, BackendError, InputError
from .estimation.hypotheses import PoseBelief
from .estimation.prior import PosePrior
from .files import pose_from_dict, pose_to_dict
from .geometry.quaternion import matrix_from_quaternion
from .geometry.so3 import skew
from .objects.model import ObjectModel
from .session import TouchSession

__all__ = ["ServiceError", "SessionStore", "create_app", "pose_with_covariance"]

FloatArray = NDArray[np.float64]
#: Largest request body, bytes: a contact is a few hundred.
MAX_BODY = 64 * 1024


class ServiceError(ActiveTouchError):
    """A request the service refuses: ``status`` is the HTTP status to answer."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def pose_with_covariance(belief: PoseBelief) -> dict[str, Any]:
    """The estimate as ROS ``geometry_msgs/PoseWithCovariance``: pose and a row-major 6x6.

    ROS orders the covariance as the position of the frame origin (x, y, z), then
    rotations about the fixed x, y and z axes. The estimator's covariance is on
    ``δ = (φ, δu)``: a left (world-frame) rotation vector and the world position of
    the area centroid ``u = t + R c``. The frame origin moves by
    ``δt = δu + [R c]× φ`` and the fixed-axis rotation by ``φ`` (to first order), so
    the covariance is ``J Σ Jᵀ`` with ``J = [[[R c]×, I], [I, 0]]``.
    """
    rc = matrix_from_quaternion(belief.quaternion) @ belief.centroid
    jac = np.zeros((6, 6))
    jac[:3, :3] = skew(rc)
    jac[:3, 3:] = np.eye(3)
    jac[3:, :3] = np.eye(3)
    cov = jac @ belief.covariance @ jac.T
    w, x, y, z = belief.quaternion.tolist()
    return {
        "pose": {
            "position": dict(zip("xyz", belief.translation.tolist(), strict=True)),
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        },
        "covariance": (0.5 * (cov + cov.T)).ravel().tolist(),
    }


def _estimate(session: TouchSession) -> dict[str, Any]:
    estimate = session.estimate
    out: dict[str, Any] = {"contacts": len(session.contacts), "misses": session.misses, "estimate": None}
    if estimate is None:
        return out
    body: dict[str, Any] = {
        **pose_to_dict(estimate.pose),
        "residual_m": estimate.residual,
        "converged": estimate.converged,
    }
    if isinstance(estimate, PoseBelief):
        body.update(
            covariance=estimate.covariance.tolist(),
            covariance_coordinates="left rotation vector (rad), then the area centroid's position (m)",
            confidence=estimate.confidence,
            ambiguous=estimate.ambiguous,
            fit=estimate.fit.to_dict(),
            modes=[{"weight": m.weight, **pose_to_dict(m.pose)} for m in estimate.modes],
            pose_with_covariance=pose_with_covariance(estimate),
        )
    else:
        body["quaternion_covariance"] = estimate.quaternion_covariance.tolist()
    out["estimate"] = body
    return out


@dataclass
class _Entry:
    session: TouchSession
    log: Path
    spec: dict[str, Any]
    lock: threading.Lock = field(default_factory=threading.Lock)


class SessionStore:
    """The sessions of one server, their durable logs and the shared meshes.

    Parameters
    ----------
    state_dir : Path
        One append-only JSON-lines log per session: its creation, then each
        accepted contact and miss, in order.
    data_dir : Path, optional
        Mesh files a session may name (no path outside it is accepted).
    """

    def __init__(self, state_dir: Path, data_dir: Path | None = None) -> None:
        self.state_dir = Path(state_dir)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self.data_dir = None if data_dir is None else Path(data_dir).resolve()
        self._sessions: dict[str, _Entry] = {}
        self._models: dict[tuple[str, float | None], ObjectModel] = {}
        self._lock = threading.Lock()
        self._replay()

    def __len__(self) -> int:
        return len(self._sessions)

    @property
    def meshes(self) -> int:
        """Meshes loaded (each once, shared by its sessions)."""
        return len(self._models)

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

        if mesh in shapes.BUILTIN or mesh in ("bunny", "spot", "teapot"):
            return mesh
        if self.data_dir is None:
            raise ServiceError(400, f"unknown mesh {mesh!r}: no --data-dir to look in")
        path = (self.data_dir / mesh).resolve()
        if not path.is_relative_to(self.data_dir):
            raise ServiceError(400, f"mesh {mesh!r} is outside the data folder")
        if not path.is_file():
            raise ServiceError(404, f"unknown mesh {mesh!r}: no such file in the data folder")
        return str(path)

    # sessions ------------------------------------------------------------------------

    def create(self, spec: dict[str, Any]) -> str:
        """A new session from its specification; its log is written before the id is returned."""
        session = self._build(spec)
        sid = uuid.uuid4().hex
        entry = _Entry(session, self.state_dir / f"{sid}.jsonl", spec)
        _append(entry.log, {"create": spec})
        with self._lock:
            self._sessions[sid] = entry
        return sid

    def _build(self, spec: dict[str, Any]) -> TouchSession:
        if not isinstance(spec, dict):
            raise ServiceError(400, "the body must be a JSON object")
        unknown = sorted(
            set(spec) - {"mesh", "scale_to", "initial_pose", "prior", "estimator", "criterion", "seed"}
        )
        if unknown:
            raise ServiceError(400, f"unknown field(s) {', '.join(unknown)}")
        global_prior = isinstance(spec.get("prior"), dict) and spec["prior"].get("orientation") == "unknown"
        if "initial_pose" not in spec and not global_prior:
            raise ServiceError(
                400,
                "initial_pose is required: {translation: [x, y, z], quaternion: [w, x, y, z]}, unless "
                "prior is {orientation: 'unknown', centre: [x, y, z], half_extent: h}",
            )
        model = self.model(spec.get("mesh"), spec.get("scale_to"))
        initial = None if "initial_pose" not in spec else pose_from_dict(spec["initial_pose"], "initial_pose")
        prior = _prior(spec.get("prior"), initial)
        return TouchSession(
            model,
            initial,
            prior=prior,
            estimator=spec.get("estimator", "hypotheses"),
            criterion=spec.get("criterion", "dopt"),
            seed=spec.get("seed", 0),
        )

    def entry(self, sid: str) -> _Entry:
        with self._lock:
            found = self._sessions.get(sid)
        if found is None:
            raise ServiceError(404, f"no session {sid!r}")
        return found

    def add(self, sid: str, kind: str, body: Any) -> dict[str, Any]:
        """Apply a contact or a miss; log it durably; the new estimate."""
        entry = self.entry(sid)
        if not isinstance(body, dict):
            raise ServiceError(400, "the body must be a JSON object")
        with entry.lock:
            _apply(entry.session, kind, body)
            _append(entry.log, {kind: body})
            return _estimate(entry.session)

    def delete(self, sid: str) -> None:
        entry = self.entry(sid)
        with self._lock:
            self._sessions.pop(sid, None)
        entry.log.unlink(missing_ok=True)

    def _replay(self) -> None:
        """Rebuild every session from its log (a last line cut short by a crash is dropped)."""
        for log in sorted(self.state_dir.glob("*.jsonl")):
            text = log.read_text(encoding="utf-8")
            lines = text.splitlines()
            if text and not text.endswith("\n"):
                warnings.warn(
                    f"{log.name}: its last line was cut short by a crash and is dropped", stacklevel=2
                )
                lines = lines[:-1]
                log.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
            if not lines:
                continue
            events = [json.loads(line) for line in lines]
            spec = events[0]["create"]
            session = self._build(spec)
            for event in events[1:]:
                ((kind, body),) = event.items()
                _apply(session, kind, body)
            self._sessions[log.stem] = _Entry(session, log, spec)


def _prior(value: Any, initial: Any) -> PosePrior | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ServiceError(
            400,
            "prior must be {rotation_sd, translation_sd}, {covariance}, or "
            "{orientation: 'unknown', centre, half_extent | translation_sd}",
        )
    if value.get("orientation") == "unknown":
        return PosePrior.from_dict(value)
    if initial is None:
        raise ServiceError(400, "a Gaussian prior needs initial_pose")
    if "covariance" in value:
        return PosePrior(initial, covariance=value["covariance"])
    return PosePrior(initial, value.get("rotation_sd"), value.get("translation_sd"))


def _apply(session: TouchSession, kind: str, body: dict[str, Any]) -> None:
    if kind == "contact":
        unknown = sorted(set(body) - {"point", "noise", "origin", "direction"})
        if unknown or "point" not in body:
            raise ServiceError(
                400, f"a contact is {{point, noise, origin, direction}}; received {sorted(body)}"
            )
        session.add_contact(
            body["point"], body.get("noise"), origin=body.get("origin"), direction=body.get("direction")
        )
    else:
        if set(body) != {"origin", "direction"}:
            raise ServiceError(400, f"a miss is {{origin, direction}}; received {sorted(body)}")
        session.add_miss(body["origin"], body["direction"])


def _append(path: Path, record: dict[str, Any]) -> None:
    """One JSON line, flushed and fsynced before returning."""
    with path.open("a", encoding="utf-8") as handle:
        handle.write(json.dumps(record, allow_nan=False) + "\n")
        handle.flush()
        os.fsync(handle.fileno())


def create_app(store: SessionStore, token: str | None = None, max_body: int = MAX_BODY) -> Any:
    """The FastAPI application of a store (every route JSON; metres, radians, ``w, x, y, z``)."""
    try:
        from fastapi import FastAPI, Request
        from fastapi.exceptions import RequestValidationError
        from fastapi.responses import JSONResponse
    except ImportError:
        raise BackendError('the service needs the serve extra: pip install "activetouch[serve]"') from None

    app = FastAPI(title="activetouch", version=__version__)

    def fail(status: int, message: str) -> Any:
        return JSONResponse({"error": message.splitlines()[0]}, status_code=status)

    @app.middleware("http")
    async def guard(request: Request, call_next: Any) -> Any:
        length = request.headers.get("content-length")
        if length is not None and length.isdigit() and int(length) > max_body:
            return fail(413, f"the body is larger than {max_body} bytes")
        if token is not None and request.url.path not in ("/v1/health",):
            given = request.headers.get("authorization", "")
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

    async def body_of(request: Request) -> Any:
        raw = await request.body()
        if len(raw) > max_body:
            raise ServiceError(413, f"the body is larger than {max_body} bytes")
        try:
            return json.loads(raw, parse_constant=_refuse_constant)
        except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
            raise ServiceError(400, f"the body is not valid JSON ({exc})") from None

    @app.get("/v1/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", "version": __version__, "sessions": len(store), "meshes": store.meshes}

    @app.post("/v1/sessions", status_code=201)
    async def create(request: Request) -> dict[str, Any]:
        spec = await body_of(request)
        sid = await _off_loop(store.create, spec)
        return {"id": sid, **_estimate(store.entry(sid).session)}

    @app.post("/v1/sessions/{sid}/contacts")
    async def contact(sid: str, request: Request) -> dict[str, Any]:
        return await _off_loop(store.add, sid, "contact", await body_of(request))

    @app.post("/v1/sessions/{sid}/misses")
    async def miss(sid: str, request: Request) -> dict[str, Any]:
        return await _off_loop(store.add, sid, "miss", await body_of(request))

    @app.get("/v1/sessions/{sid}/estimate")
    def estimate(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            return _estimate(entry.session)

    @app.get("/v1/sessions/{sid}/next-touch")
    def next_touch(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            proposal = entry.session.propose()
        return {
            "origin": proposal.origin.tolist(),
            "direction": proposal.direction.tolist(),
            "predicted_contact": proposal.predicted_contact.tolist(),
            "score": proposal.score,
            "criterion": proposal.criterion,
            "hit_probability": proposal.hit_probability,
        }

    @app.get("/v1/sessions/{sid}")
    def evidence(sid: str) -> dict[str, Any]:
        entry = store.entry(sid)
        with entry.lock:
            data = entry.session.to_dict()
        return {
            "spec": entry.spec,
            "contacts": data["contacts"],
            "misses": data["misses"],
            "events": data["events"],
        }

    @app.delete("/v1/sessions/{sid}")
    def delete(sid: str) -> dict[str, Any]:
        store.delete(sid)
        return {"deleted": sid}

    return app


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


def serve(host: str, port: int, state_dir: Path, data_dir: Path | None, token_file: Path | None) -> None:
    """Run the server until interrupted."""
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
    if not math.isfinite(port) or not 0 < port < 65536:
        raise InputError(f"--port must be in 1..65535; received {port}")
    store = SessionStore(state_dir, data_dir)
    uvicorn.run(create_app(store, token), host=host, port=port, log_level="warning")
