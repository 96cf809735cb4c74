"""Touch sessions: the loop a robot integrator closes, one contact at a time.

:class:`TouchSession` for one object (:mod:`.touch`), :class:`LibrarySession` for a
library of them (:mod:`.library`), :func:`open_session` for whichever a contract
describes; the input checks at the boundary (:mod:`.checks`) and the session file
(:mod:`.file`) live beside them.
"""

from __future__ import annotations

from typing import Any

from ..frames import check_contact_units
from ..spec import SessionSpec
from .library import LibrarySession
from .touch import TouchSession

__all__ = ["LibrarySession", "TouchSession", "check_contact_units", "open_session"]


def open_session(spec: SessionSpec, models: Any = None) -> TouchSession | LibrarySession:
    """The session a contract describes: a :class:`LibrarySession` where ``spec.mesh`` names
    several meshes (``"a.stl,b.stl"``), else a :class:`TouchSession` (``models``: the loaded
    model, or a list of them, if at hand)."""
    if len(spec.meshes) > 1:
        return LibrarySession.from_spec(spec, models)
    if isinstance(models, (list, tuple)):
        models = models[0] if models else None
    return TouchSession.from_spec(spec, models)
