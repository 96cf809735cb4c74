"""How evidence comes into a session: the public ``add_*`` and ``retract``, checked once.

:class:`EvidenceIntake` checks what a user hands a session (:mod:`.checks`) and passes
the checked values to three hooks of the session it is part of, which log them and
re-estimate: :meth:`~EvidenceIntake._take_contacts`, ``_take_misses`` and
``_take_retraction``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..estimation.evidence import check_ray
from . import checks

__all__ = ["EvidenceIntake"]


class EvidenceIntake:
    """The evidence methods of a session; the session gives ``default_noise``,
    ``estimator``, ``contacts``, ``misses`` and the three hooks."""

    if TYPE_CHECKING:  # the session's
        default_noise: float
        estimator: str

        @property
        def contacts(self) -> Any: ...

        @property
        def misses(self) -> int: ...

    def add_contact(
        self,
        point: Any,
        noise: float | None = None,
        *,
        origin: Any = None,
        direction: Any = None,
        normal: Any = None,
        normal_noise: float | None = None,
    ) -> Any:
        """Add one contact (3,), metres, optionally with its s.d. and executed ray; re-estimate.

        Parameters
        ----------
        point : array-like, shape (3,)
            The contact, world frame, metres.
        noise : float, optional
            Its standard deviation, metres (default ``default_noise``).
        origin, direction : array-like, shape (3,), optional
            The ray the robot executed (unit direction). The ``hypotheses``
            estimator then uses the exact ray likelihood; without it the contact is
            scored point-to-plane.
        normal : array-like, shape (3,), optional
            The measured contact normal (an F/T fingertip, a tactile skin): unit,
            world frame, pointing **out of the object, towards the probe**. The
            ``hypotheses`` estimator scores it with a von Mises-Fisher term
            (``docs/estimators.md``); a contact without one scores as before.
        normal_noise : float, optional
            Its standard deviation, radians (default :data:`DEFAULT_NORMAL_NOISE`, 10°).

        Returns the new estimate, or ``None`` while fewer than three (non-collinear)
        contacts are known.
        """
        p, sigma, o, d = checks.checked_contact(
            point, noise, origin, direction, default_noise=self.default_noise
        )
        n, n_sd = checks.checked_normal(normal, normal_noise, d, self.estimator)
        return self._take_contacts([(p, sigma, o, d, n, n_sd)], single=True)

    def add_contacts(
        self,
        points: Any,
        noise: Any = None,
        *,
        origins: Any = None,
        directions: Any = None,
        normals: Any = None,
        normal_noise: Any = None,
    ) -> Any:
        """Add many contacts at once (a tactile array, a sliding finger, a file) with one update.

        Parameters
        ----------
        points : array-like, shape (n, 3)
            The contacts, world frame, metres, in the order they came.
        noise : float or sequence of shape (n,), optional
            Their standard deviations, metres; ``None`` (for all, or per contact)
            means ``default_noise``.
        origins, directions : array-like, shape (n, 3), optional
            The executed rays; a row of NaN marks a contact without its ray.
        normals : array-like, shape (n, 3), optional
            Measured outward normals (see :meth:`add_contact`); a row of NaN marks a
            contact without one.
        normal_noise : float or array-like, shape (n,), optional
            Their standard deviations, radians (default 10°).

        One update of the estimator for the whole batch, so the cost grows with the
        contacts once, not once per contact; the bank's estimate can differ slightly
        from that of the same contacts added one by one (its refinement is
        incremental). A saved session replays the batch as one update.
        """
        rows = checks.checked_batch(
            points,
            noise,
            origins,
            directions,
            normals,
            normal_noise,
            default_noise=self.default_noise,
            estimator=self.estimator,
        )
        return self._take_contacts(rows, single=False)

    def add_miss(self, origin: Any, direction: Any) -> Any:
        """Report that the ray ``(origin, direction)`` touched nothing; re-estimate.

        The ``hypotheses`` estimator takes it as evidence against every pose at
        which that ray would hit; with either estimator the next proposal differs.
        """
        return self._take_misses([check_ray(origin, direction, "the missed ray")])

    def add_misses(self, origins: Any, directions: Any) -> Any:
        """Report many rays (n, 3) that touched nothing, with one update."""
        return self._take_misses(checks.checked_misses(origins, directions))

    def retract(self, index: int, kind: str = "contact") -> Any:
        """Take back a contact (or, with ``kind="miss"``, a missed ray), as if it had never come.

        Parameters
        ----------
        index : int
            Its position among the session's contacts (or misses), 0-based, in the
            order they came: after a retraction the later ones move up by one.
        kind : {"contact", "miss"}

        Returns
        -------
        The estimate of the session without it, bit for bit the same as a session
        that never received it: the evidence is replayed without it, with the same
        updates (the bank is incremental, so re-estimating from the rest at once
        would settle elsewhere where the likelihood has several basins).
        """
        return self._take_retraction(
            kind, checks.checked_retraction(index, kind, len(self.contacts), self.misses)
        )

    def _take_contacts(self, rows: list[checks.Contact], *, single: bool) -> Any:
        """Log checked contacts with one update, and return the estimate."""
        raise NotImplementedError

    def _take_misses(self, rays: list[tuple[Any, Any]]) -> Any:
        """Log checked missed rays, update once where the estimator learns from misses."""
        raise NotImplementedError

    def _take_retraction(self, kind: str, index: int) -> Any:
        """Replay the evidence without one checked contact or miss."""
        raise NotImplementedError
