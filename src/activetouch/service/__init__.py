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

from ..estimation.belief import pose_with_covariance
from .app import check_bind, create_app, serve
from .store import (
    IDLE_TIMEOUT_S,
    MAX_SESSIONS,
    READ_TIMEOUT_S,
    WORKERS,
    ServiceError,
    ServiceLimits,
    SessionStore,
)

__all__ = [
    "IDLE_TIMEOUT_S",
    "MAX_SESSIONS",
    "READ_TIMEOUT_S",
    "WORKERS",
    "ServiceError",
    "ServiceLimits",
    "SessionStore",
    "check_bind",
    "create_app",
    "pose_with_covariance",
    "serve",
]
