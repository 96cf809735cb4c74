"""The evidence of one object, in the order it came: contacts (with their rays) and missed rays.

A :class:`EvidenceLog` is what a session or a simulated episode accumulates; the
estimator adapters (:mod:`activetouch.estimation.estimators`) turn it into an
estimate with one ``update(log)``. It serialises itself, so a saved session replays
exactly the same evidence in the same order, and with the same updates: a batch of
contacts is one update of the bank, not one per contact, and the log says where each
update came (:attr:`EvidenceLog.updates`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .evidence import Touches, make_touches

__all__ = ["EvidenceLog"]

FloatArray = NDArray[np.float64]

CONTACT, MISS = "c", "m"


class EvidenceLog:
    """Contacts, their noise and rays, and missed rays, with the order of events.

    Values are trusted here: validate them at the boundary first (the session does,
    with :func:`~activetouch.estimation.evidence.check_ray` and friends).
    """

    def __init__(self) -> None:
        self._contacts: list[FloatArray] = []
        self._noise: list[float | None] = []
        self._rays: list[list[float] | None] = []
        # Each contact's measured normal and its s.d. (radians), or None.
        self._normals: list[list[float] | None] = []
        self._normal_noise: list[float | None] = []
        self._misses: list[list[float]] = []
        self._events: list[str] = []
        # The number of events at each estimator update, in order.
        self._updates: list[int] = []
        # The evidence validated so far, and the default noise it was validated with.
        self._validated: tuple[float, Touches] | None = None

    def __len__(self) -> int:
        """Number of events (contacts and misses)."""
        return len(self._events)

    def add_contact(
        self,
        point: Any,
        noise: float | None = None,
        origin: Any = None,
        direction: Any = None,
        normal: Any = None,
        normal_noise: float | None = None,
    ) -> None:
        """Record a contact (3,), its s.d. (m, or ``None``), its executed ray (or ``None``), and its
        measured outward normal (3,) with its s.d. (radians), or ``None``."""
        self._contacts.append(np.asarray(point, dtype=np.float64))
        self._noise.append(noise)
        ray = None if origin is None or direction is None else [*map(float, origin), *map(float, direction)]
        self._rays.append(ray)
        self._normals.append(None if normal is None else [*map(float, normal)])
        self._normal_noise.append(None if normal is None or normal_noise is None else float(normal_noise))
        self._events.append(CONTACT)

    def add_miss(self, origin: Any, direction: Any) -> None:
        """Record a ray that touched nothing (unit direction)."""
        self._misses.append([*map(float, origin), *map(float, direction)])
        self._events.append(MISS)

    def mark_update(self) -> None:
        """Record that the estimator was updated with every event so far."""
        if not self._updates or self._updates[-1] != len(self._events):
            self._updates.append(len(self._events))

    @property
    def updates(self) -> list[int]:
        """The number of events at each update so far, increasing."""
        return list(self._updates)

    @property
    def contacts(self) -> FloatArray:
        """Contacts so far, world frame, metres, shape (n, 3)."""
        return np.array(self._contacts, dtype=np.float64).reshape(-1, 3)

    @property
    def given_noise(self) -> list[float | None]:
        """The standard deviation given with each contact (``None`` where none was)."""
        return list(self._noise)

    def noise(self, default: float) -> FloatArray | None:
        """Per-contact standard deviations (m), ``default`` where none was given; ``None`` if none was."""
        if all(value is None for value in self._noise):
            return None
        return np.array([default if v is None else v for v in self._noise])

    @property
    def rays(self) -> FloatArray:
        """The executed ray of each contact, ``(origin, direction)`` rows (n, 6); NaN where unknown."""
        rows = [r if r is not None else [np.nan] * 6 for r in self._rays]
        return np.array(rows, dtype=np.float64).reshape(-1, 6)

    @property
    def normals(self) -> FloatArray | None:
        """Measured normals (n, 3), NaN rows where none; ``None`` when no contact has one."""
        if all(v is None for v in self._normals):
            return None
        rows = [v if v is not None else [np.nan] * 3 for v in self._normals]
        return np.array(rows, dtype=np.float64).reshape(-1, 3)

    @property
    def normal_noise(self) -> FloatArray | None:
        """Their standard deviations (n,), radians, NaN where none; ``None`` when no contact has a normal."""
        if all(v is None for v in self._normals):
            return None
        return np.array([np.nan if v is None else v for v in self._normal_noise], dtype=np.float64)

    @property
    def misses(self) -> int:
        """Rays that touched nothing so far."""
        return len(self._misses)

    @property
    def missed_rays(self) -> FloatArray:
        """The rays that touched nothing, ``(origin, direction)`` rows (m, 6)."""
        return np.array(self._misses, dtype=np.float64).reshape(-1, 6)

    @property
    def last_event(self) -> str | None:
        """``"c"`` (contact), ``"m"`` (miss) or ``None`` for an empty log."""
        return self._events[-1] if self._events else None

    def touches(self, default_noise: float) -> Touches:
        """All the evidence as validated :class:`Touches` (rays of NaN where unknown).

        Validation is per row, so only the rows added since the last call (with the
        same ``default_noise``) are validated again; the result is the same.
        """
        rays = self.rays
        misses = np.array(self._misses, dtype=np.float64).reshape(-1, 6)
        given = self.noise(default_noise)
        sd = (
            np.full(len(rays), float(default_noise)) if given is None else np.asarray(given, dtype=np.float64)
        )
        done = (
            self._validated if self._validated is not None and self._validated[0] == default_noise else None
        )
        normals, normal_sd = self.normals, self.normal_noise
        if done is not None and (done[1].normals is None) != (normals is None):
            done = None  # the first normal arrived: validate everything again, with normals
        n0, m0 = (len(done[1]), len(done[1].miss_origins)) if done is not None else (0, 0)
        new = make_touches(
            self.contacts[n0:],
            rays[n0:, :3],
            rays[n0:, 3:],
            noise=sd[n0:],
            miss_origins=misses[m0:, :3],
            miss_directions=misses[m0:, 3:],
            normals=None if normals is None else normals[n0:],
            normal_noise=None if normal_sd is None else normal_sd[n0:],
        )
        if done is not None:
            old = done[1]
            joined = (
                None
                if old.normals is None or new.normals is None or old.normal_noise is None
                else (
                    np.concatenate([old.normals, new.normals]),
                    np.concatenate([old.normal_noise, new.normal_noise]),
                )
            )
            new = Touches(
                np.concatenate([old.contacts, new.contacts]),
                np.concatenate([old.origins, new.origins]),
                np.concatenate([old.directions, new.directions]),
                np.concatenate([old.noise, new.noise]),
                np.concatenate([old.miss_origins, new.miss_origins]),
                np.concatenate([old.miss_directions, new.miss_directions]),
                *(joined if joined is not None else (None, None)),
            )
        self._validated = (default_noise, new)
        return new

    # persistence ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``normals`` and ``normal_noise`` only where a contact has a normal)."""
        data: dict[str, Any] = {
            "contacts": self.contacts.tolist(),
            "noise": self.given_noise,
            "rays": self._rays,
            "misses": self._misses,
            "events": "".join(self._events),
            "updates": list(self._updates),
        }
        if any(v is not None for v in self._normals):
            data["normals"] = list(self._normals)
            data["normal_noise"] = list(self._normal_noise)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str) -> EvidenceLog:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            The events do not match the contacts and misses.
        """
        contacts = np.array(data["contacts"], dtype=np.float64).reshape(-1, 3)
        noise = list(data["noise"])
        misses = [list(m) for m in data.get("misses", [])]
        rays = list(data.get("rays", [None] * len(contacts)))
        events = data.get("events", CONTACT * len(contacts) + MISS * len(misses))
        expected = sorted(CONTACT * len(contacts) + MISS * len(misses))
        normals = list(data.get("normals", [None] * len(contacts)))
        normal_noise = list(data.get("normal_noise", [None] * len(contacts)))
        if (
            sorted(events) != expected
            or len(rays) != len(contacts)
            or len(noise) != len(contacts)
            or len(normals) != len(contacts)
            or len(normal_noise) != len(contacts)
        ):
            raise InputError(f"{where}: its events do not match its contacts and misses")
        log = cls()
        # A log written before batches updated after every event.
        updates = [int(u) for u in data.get("updates", range(1, len(events) + 1))]
        if updates != sorted(set(updates)) or (updates and not 0 < updates[0] <= updates[-1] <= len(events)):
            raise InputError(f"{where}: its updates do not match its events")
        marks = set(updates)
        c = m = 0
        for count, event in enumerate(events, start=1):
            if event == CONTACT:
                ray = rays[c]
                origin, direction = (None, None) if ray is None else (ray[:3], ray[3:])
                log.add_contact(contacts[c], noise[c], origin, direction, normals[c], normal_noise[c])
                c += 1
            else:
                log.add_miss(misses[m][:3], misses[m][3:])
                m += 1
            if count in marks:
                log.mark_update()
        return log

    def without(self, kind: str, index: int) -> EvidenceLog:
        """This log as if one event had never come: contact (``kind="contact"``) or miss
        (``"miss"``) number ``index`` (0-based, in the order they came).

        The updates stay where they came, counted without that event; an update that
        took only that event is dropped. Replaying the result is therefore the
        session that never received it, bit for bit. ``index`` is trusted: check it
        against :attr:`contacts` or :attr:`misses` first.
        """
        skip = CONTACT if kind == "contact" else MISS
        marks = set(self._updates)
        log = EvidenceLog()
        seen = 0
        for count, (event, values) in enumerate(self.events(), start=1):
            dropped = event == skip and seen == index
            seen += event == skip
            if not dropped:
                if event == CONTACT:
                    log.add_contact(*values)
                else:
                    log.add_miss(*values)
            if count in marks and len(log):
                log.mark_update()
        return log

    def events(self) -> Iterator[tuple[str, tuple[Any, ...]]]:
        """The events in order: ``("c", (point, noise, origin, direction, normal, normal_noise))``,
        ``("m", (origin, direction))``.

        ``origin`` and ``direction`` are ``None`` for a contact without its ray,
        ``normal`` and ``normal_noise`` for one without a normal.
        Feeding them to :meth:`add_contact` and :meth:`add_miss` of a new log
        rebuilds this one exactly.
        """
        c = m = 0
        for event in self._events:
            if event == CONTACT:
                ray = self._rays[c]
                origin, direction = (None, None) if ray is None else (np.array(ray[:3]), np.array(ray[3:]))
                normal = None if self._normals[c] is None else np.array(self._normals[c])
                yield (
                    CONTACT,
                    (self._contacts[c], self._noise[c], origin, direction, normal, self._normal_noise[c]),
                )
                c += 1
            else:
                yield MISS, (np.array(self._misses[m][:3]), np.array(self._misses[m][3:]))
                m += 1
