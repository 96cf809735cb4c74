"""Touch sessions: the loop a robot integrator closes, one contact at a time."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validation import as_float_array, as_positive, check_finite
from .errors import InputError, ObservabilityError
from .io import pose_from_dict, pose_to_dict
from .model import ObjectModel
from .planner import NextBestTouch, Proposal, RandomTouch, make_planner
from .pose import Pose
from .tiqf import RegistrationResult, TIQFOptions, TouchFilter

__all__ = ["TouchSession", "check_contact_units"]

FloatArray = NDArray[np.float64]
FORMAT = "activetouch-session"


def check_contact_units(model: ObjectModel, pose: Pose, contacts: FloatArray, what: str = "contacts") -> None:
    """Raise :class:`InputError` when contacts are far from the mesh at ``pose``.

    Far means a median distance to the surface above the object's size (and above
    5 cm): the usual cause is millimetres against a mesh in metres, or a pose in
    another frame. The message says which it looks like.
    """
    if len(contacts) == 0:
        return
    distance = float(np.median(model.distance_to_surface(contacts, pose)))
    size = float(np.max(model.extents))
    if distance <= max(size, 0.05):
        return
    hint = ""
    spread = float(np.max(np.ptp(contacts, axis=0))) if len(contacts) > 1 else 0.0
    if spread > 100 * size:
        hint = f" (their spread, {spread:.3g}, is {spread / size:.0f} times the mesh's: millimetres?)"
    elif np.max(np.abs(contacts)) > 100 * (size + np.linalg.norm(pose.translation)):
        hint = " (their coordinates are 100 times larger than the scene: millimetres?)"
    raise InputError(
        f"{what} lie {distance:.3g} m from the mesh at the initial pose on median, "
        "more than the object's size "
        f"({size:.3g} m){hint}; check the units (metres expected) and that contacts and pose share one frame"
    )


class TouchSession:
    """State of one object being touched: contacts, estimate, next proposal.

    Parameters
    ----------
    model : ObjectModel
        The object.
    initial_pose : Pose
        A rough pose (from vision, say), world frame.
    criterion : str
        Planner criterion (``"kl"``, ..., or ``"random"``).
    n_candidates : int
        Candidate rays per proposal.
    seed : int
        Seed of the proposals: the proposal after ``n`` contacts and ``k``
        reported misses uses the stream ``(seed, n, k)``, so a reloaded session
        proposes exactly the same ray, and a miss (:meth:`add_miss`) changes it.
    default_noise : float
        Standard deviation (m) assumed for contacts added without one, once any
        contact has one.
    check_units : bool
        Reject contacts far from the mesh at the initial pose (see
        :func:`check_contact_units`).
    options : TIQFOptions, optional
        Filter options.
    planner_options : dict, optional
        Extra :class:`~activetouch.planner.NextBestTouch` keyword arguments
        (``forbidden_directions``, ``workspace``, ``max_incidence_deg`` ...).
    source : dict, optional
        How to reload the model (``{"mesh": path, "scale_to": value}``); stored by
        :meth:`save`.
    """

    def __init__(
        self,
        model: ObjectModel,
        initial_pose: Pose,
        *,
        criterion: str = "kl",
        n_candidates: int = 100,
        seed: int = 0,
        default_noise: float = 0.005,
        check_units: bool = True,
        options: TIQFOptions | None = None,
        planner_options: dict[str, Any] | None = None,
        source: dict[str, Any] | None = None,
    ) -> None:
        self.model = model
        self.initial_pose = initial_pose
        self.criterion = criterion
        self.n_candidates = n_candidates
        self.seed = int(seed)
        self.default_noise = as_positive(default_noise, "default_noise")
        self.check_units = bool(check_units)
        self.options = options if options is not None else TIQFOptions()
        self.planner_options = dict(planner_options or {})
        self.source = dict(source or {})
        self.planner: NextBestTouch = make_planner(
            model, criterion, n_candidates, options=self.options, **self.planner_options
        )
        self._filter = TouchFilter(model, initial_pose, self.options, default_noise=self.default_noise)
        self._misses: list[list[float]] = []

    @property
    def contacts(self) -> FloatArray:
        """Contacts so far, world frame, metres, shape (n, 3)."""
        return self._filter.contacts

    @property
    def contact_noise(self) -> FloatArray | None:
        """Per-contact standard deviations (m), or ``None`` when no contact gave one."""
        return self._filter.contact_noise

    @property
    def estimate(self) -> RegistrationResult | None:
        """The latest registration (``None`` before three usable contacts)."""
        return self._filter.result

    @property
    def pose(self) -> Pose:
        """Current pose estimate, or the initial pose before the first registration."""
        return self._filter.pose

    def add_contact(self, point: Any, noise: float | None = None) -> RegistrationResult | None:
        """Add one contact (3,), metres, optionally with its standard deviation; re-register.

        Returns the new estimate, or ``None`` while fewer than three (non-collinear)
        contacts are known.
        """
        p = as_float_array(point, "contact")
        if p.shape != (3,):
            raise InputError(f"a contact must have shape (3,); received shape {p.shape}")
        check_finite(p, "contact")
        sigma = None if noise is None else as_positive(noise, "noise")
        if self.check_units:
            check_contact_units(self.model, self.initial_pose, p[None], what="the contact")
        self._extend(p[None], [sigma])
        return self.estimate

    def add_miss(self, origin: Any, direction: Any) -> None:
        """Report that the ray ``(origin, direction)`` touched nothing; the next proposal differs."""
        o, d = as_float_array(origin, "origin"), as_float_array(direction, "direction")
        if o.shape != (3,) or d.shape != (3,):
            raise InputError(f"origin and direction must have shape (3,); received {o.shape} and {d.shape}")
        check_finite(o, "origin")
        check_finite(d, "direction")
        self._misses.append([*o.tolist(), *d.tolist()])

    @property
    def misses(self) -> int:
        """Rays reported as missing the object."""
        return len(self._misses)

    def _extend(self, points: FloatArray, noise: list[float | None]) -> None:
        # Collinear so far: no estimate until a contact leaves the line.
        with contextlib.suppress(ObservabilityError):
            self._filter.extend(points, noise)

    def propose(self) -> Proposal:
        """The next touch: the planner's choice, or a random ray before the first estimate."""
        rng = np.random.default_rng([self.seed, len(self.contacts), len(self._misses)])
        if self.estimate is None:
            planner = RandomTouch(self.model, 1, **self.planner_options)
            cands = planner.candidates(self.pose, rng)
            return Proposal(
                cands.origins[0], cands.directions[0], cands.contacts[0], 0.0, 0, "random", cands, np.zeros(1)
            )
        return self.planner.propose(self.estimate, self.contacts, rng)

    # persistence ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready state (the estimate is recomputed on load, identically)."""
        return {
            "format": FORMAT,
            "version": 1,
            "model": {**self.source, "name": self.model.name, "faces": len(self.model.faces)},
            "initial_pose": pose_to_dict(self.initial_pose),
            "criterion": self.criterion,
            "n_candidates": self.n_candidates,
            "seed": self.seed,
            "default_noise": self.default_noise,
            "check_units": self.check_units,
            "options": {k: getattr(self.options, k) for k in self.options.__dataclass_fields__},
            "planner_options": self.planner_options,
            "contacts": self.contacts.tolist(),
            "noise": self._filter.noise,
            "misses": self._misses,
        }

    def save(self, path: str | Path) -> Path:
        """Write the session to a JSON file (atomically)."""
        file = Path(path)
        tmp = file.with_name(file.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        tmp.replace(file)
        return file

    @classmethod
    def load(cls, path: str | Path, model: ObjectModel | None = None) -> TouchSession:
        """Read a session saved by :meth:`save`; the model is reloaded from its source if not given."""
        file = Path(path)
        try:
            data = json.loads(file.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"{file}: no such session file") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{file}: not a readable session file ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise InputError(f"{file}: not an activetouch session (no 'format': '{FORMAT}')")
        source = {k: v for k, v in data["model"].items() if k in ("mesh", "scale_to")}
        if model is None:
            if "mesh" not in source:
                raise InputError(f"{file}: the session does not say which mesh it used; pass the model")
            model = ObjectModel.load(source["mesh"], scale_to=source.get("scale_to"))
        if len(model.faces) != data["model"]["faces"]:
            raise InputError(
                f"{file}: the session used a mesh with {data['model']['faces']} faces, "
                f"this one has {len(model.faces)}"
            )
        session = cls(
            model,
            pose_from_dict(data["initial_pose"], str(file)),
            criterion=data["criterion"],
            n_candidates=data["n_candidates"],
            seed=data["seed"],
            default_noise=data["default_noise"],
            check_units=data["check_units"],
            options=TIQFOptions(**data["options"]),
            planner_options=data["planner_options"],
            source=source,
        )
        session._misses = [list(m) for m in data.get("misses", [])]
        if data["contacts"]:
            session._extend(np.array(data["contacts"], dtype=np.float64), list(data["noise"]))
        return session
