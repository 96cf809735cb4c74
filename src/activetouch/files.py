"""Reading contacts and poses from files, with errors that name the file and line.

Contacts
    CSV with a header holding ``x, y, z`` (any order, case-insensitive), and
    optionally ``units`` (``m``, ``cm`` or ``mm``, per row), ``noise`` (the
    contact's standard deviation, in the same units) and the executed ray,
    ``ox, oy, oz`` (its origin, same units) and ``dx, dy, dz`` (its unit
    direction); a row may leave the six ray cells empty. A measured normal:
    ``nx, ny, nz`` (unit, outward: out of the object, towards the probe) and
    optionally ``normal_noise`` (its s.d., radians, whatever the units); a row may
    leave them empty. JSON: a list of ``[x, y, z]`` rows, or ``{"units": "mm",
    "contacts": [[x, y, z], ...], "noise": [...], "origins": [...], "directions":
    [...], "normals": [[nx, ny, nz] or null, ...], "normal_noise": s or [...]}``.
    Lengths are converted to metres.
Missed rays
    CSV with a header holding ``ox, oy, oz, dx, dy, dz`` (optionally ``units``
    for the origin), or JSON ``{"units": "m", "origins": [...], "directions":
    [...]}``.
Poses
    JSON ``{"translation": [x, y, z], "quaternion": [w, x, y, z]}`` (optionally
    ``"units"`` for the translation), or ``{"matrix": 4x4}``, or a bare 4x4 list.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .geometry.pose import Pose

__all__ = [
    "UNITS",
    "pose_to_dict",
    "read_contact_normals",
    "read_contacts",
    "read_misses",
    "read_pose",
    "read_symmetry",
    "read_touches",
]

FloatArray = NDArray[np.float64]
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def _unit(value: Any, where: str) -> float:
    key = str(value).strip().lower()
    if key not in UNITS:
        raise InputError(f"{where}: unknown unit {value!r}; expected one of m, cm, mm")
    return UNITS[key]


def _read_text(path: str | Path) -> tuple[Path, str]:
    file = Path(path)
    try:
        return file, file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{file}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{file}: cannot read it ({exc})") from None


RAY_COLUMNS = ("ox", "oy", "oz", "dx", "dy", "dz")
#: What a contacts file holds: points (n, 3), their noise (n,) or None, rays (n, 6) with NaN rows.
ContactRows = tuple[FloatArray, FloatArray | None, FloatArray]


def read_contacts(path: str | Path) -> tuple[FloatArray, FloatArray | None]:
    """Contacts ``(n, 3)`` in metres and their noise ``(n,)`` (metres) or ``None``."""
    points, noise, _ = read_touches(path)
    return points, noise


def read_touches(path: str | Path) -> ContactRows:
    """Contacts ``(n, 3)`` (m), their noise ``(n,)`` (m) or ``None``, and rays ``(n, 6)``.

    A ray row is the origin (m) and the direction; NaN where the file gives none.
    """
    file, text = _read_text(path)
    if file.suffix.lower() == ".json":
        return _contacts_json(file, text)
    return _contacts_csv(file, text)


NORMAL_COLUMNS = ("nx", "ny", "nz")


def read_contact_normals(path: str | Path) -> tuple[FloatArray, FloatArray | None] | None:
    """The measured normals of a contacts file: ``(n, 3)`` (NaN rows where none) and their s.d.
    ``(n,)`` (radians, NaN where none; ``None`` when the file gives none), or ``None`` without normals."""
    file, text = _read_text(path)
    if file.suffix.lower() == ".json":
        data = json.loads(text)  # read_touches has parsed it already
        if not isinstance(data, dict) or data.get("normals") is None:
            return None
        rows = data["normals"]
        if not isinstance(rows, list) or len(rows) != len(data["contacts"]):
            raise InputError(f"{file}: 'normals' needs one [nx, ny, nz] (or null) per contact")
        try:
            normals = np.array([[math.nan] * 3 if r is None else r for r in rows], dtype=np.float64)
            given = data.get("normal_noise")
            sd = None if given is None else np.broadcast_to(np.array(given, dtype=np.float64), (len(rows),))
        except (TypeError, ValueError):
            raise InputError(
                f"{file}: 'normals' must be [nx, ny, nz] numbers and 'normal_noise' radians"
            ) from None
        if normals.shape != (len(rows), 3):
            raise InputError(f"{file}: 'normals' must be [nx, ny, nz] rows")
        return normals, None if sd is None else np.where(np.isfinite(normals).all(axis=1), sd, np.nan)
    rows = _csv_rows(file, text)
    header = [cell.strip().lower() for cell in rows[0]]
    present = [c in header for c in NORMAL_COLUMNS]
    if not any(present):
        if "normal_noise" in header:
            raise InputError(f"{file}: a normal_noise column needs the normal's columns nx, ny, nz")
        return None
    if not all(present):
        raise InputError(f"{file}: normal columns must come as all three of {', '.join(NORMAL_COLUMNS)}")
    col = {name: header.index(name) for name in header}
    found: list[list[float]] = []
    sds: list[float] = []
    for number, row in enumerate(rows[1:], start=2):
        where = f"{file}, line {number}"
        cells = [row[col[c]].strip() for c in NORMAL_COLUMNS]
        noise_cell = row[col["normal_noise"]].strip() if "normal_noise" in col else ""
        if not any(cells):
            found.append([math.nan] * 3)
            sds.append(math.nan)
            continue
        try:
            found.append([float(v) for v in cells])
            sds.append(float(noise_cell) if noise_cell else math.nan)
        except ValueError:
            raise InputError(
                f"{where}: a normal needs three numbers (or three empty cells); got {cells}"
            ) from None
        _finite(np.array(found[-1]), where)
    sd = np.array(sds) if "normal_noise" in col else None
    return np.array(found, dtype=np.float64).reshape(-1, 3), sd


def read_misses(path: str | Path) -> FloatArray:
    """Missed rays ``(m, 6)``: origin (m) and direction per row."""
    file, text = _read_text(path)
    if file.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{file}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        if not isinstance(data, dict) or "origins" not in data or "directions" not in data:
            raise InputError(
                f"{file}: expected {{'origins': [[x, y, z], ...], 'directions': [[x, y, z], ...]}}"
            )
        scale = _unit(data.get("units", "m"), str(file))
        try:
            o = np.array(data["origins"], dtype=np.float64).reshape(-1, 3) * scale
            d = np.array(data["directions"], dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError):
            raise InputError(f"{file}: origins and directions must be lists of [x, y, z] numbers") from None
        if o.shape != d.shape:
            raise InputError(f"{file}: {len(o)} origins but {len(d)} directions")
        return _finite(np.concatenate([o, d], axis=1), str(file))
    rows = _csv_rows(file, text)
    header = [cell.strip().lower() for cell in rows[0]]
    missing = [c for c in RAY_COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"{file}: the header must name columns {', '.join(RAY_COLUMNS)} (missing {', '.join(missing)})"
        )
    col = {name: header.index(name) for name in header}
    out = []
    for where, row, scale in _records(file, rows, col):
        try:
            values = [float(row[col[c]]) for c in RAY_COLUMNS]
        except ValueError:
            raise InputError(f"{where}: not a number in {row}") from None
        out.append([v * scale for v in values[:3]] + values[3:])
        _finite(np.array(out[-1]), where)
    return np.array(out, dtype=np.float64).reshape(-1, 6)


def _csv_rows(file: Path, text: str) -> list[list[str]]:
    rows = list(
        csv.reader(line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#"))
    )
    if not rows:
        raise InputError(f"{file}: empty; expected a header and one row per entry")
    return rows


def _records(
    file: Path, rows: list[list[str]], col: dict[str, int]
) -> Iterator[tuple[str, list[str], float]]:
    """Data rows with their location and length-unit scale, checked against the header."""
    for number, row in enumerate(rows[1:], start=2):
        where = f"{file}, line {number}"
        if len(row) != len(rows[0]):
            raise InputError(f"{where}: {len(row)} fields, the header has {len(rows[0])}")
        yield where, row, _unit(row[col["units"]], where) if "units" in col else 1.0


def _finite(values: FloatArray, where: str) -> FloatArray:
    if not np.all(np.isfinite(values)):
        raise InputError(f"{where}: NaN or infinite coordinates")
    return values


def _contacts_csv(file: Path, text: str) -> ContactRows:
    rows = _csv_rows(file, text)
    header = [cell.strip().lower() for cell in rows[0]]
    missing = [c for c in ("x", "y", "z") if c not in header]
    if missing:
        raise InputError(
            f"{file}: the header must name columns x, y and z (missing {', '.join(missing)}); found {rows[0]}"
        )
    col = {name: header.index(name) for name in header}
    has_rays = [c in col for c in RAY_COLUMNS]
    if any(has_rays) and not all(has_rays):
        raise InputError(f"{file}: ray columns must come as all six of {', '.join(RAY_COLUMNS)}")
    points, noise, rays = [], [], []
    for where, row, scale in _records(file, rows, col):
        try:
            xyz = [float(row[col[c]]) * scale for c in ("x", "y", "z")]
            if "noise" in col:
                noise.append(float(row[col["noise"]]) * scale)
        except ValueError:
            raise InputError(f"{where}: not a number in {row}") from None
        _finite(np.array(xyz + noise[-1:]), where)
        points.append(xyz)
        ray = [math.nan] * 6
        if all(has_rays):
            cells = [row[col[c]].strip() for c in RAY_COLUMNS]
            if any(cells):
                try:
                    ray = [float(v) for v in cells]
                except ValueError:
                    raise InputError(
                        f"{where}: a ray needs six numbers (or six empty cells); got {cells}"
                    ) from None
                _finite(np.array(ray), where)
                ray[:3] = [v * scale for v in ray[:3]]
        rays.append(ray)
    if not points:
        raise InputError(f"{file}: no contacts below the header")
    sigma = np.array(noise) if noise else None
    if sigma is not None and np.any(sigma <= 0):
        raise InputError(f"{file}: noise values must be positive standard deviations")
    return np.array(points, dtype=np.float64), sigma, np.array(rays, dtype=np.float64).reshape(-1, 6)


def _contacts_json(file: Path, text: str) -> ContactRows:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{file}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    scale, noise, ray_data = 1.0, None, None
    if isinstance(data, dict):
        if "contacts" not in data:
            raise InputError(f"{file}: a JSON object needs a 'contacts' list of [x, y, z]")
        scale = _unit(data.get("units", "m"), str(file))
        noise = data.get("noise")
        if ("origins" in data) != ("directions" in data):
            raise InputError(f"{file}: give both 'origins' and 'directions' of the rays, or neither")
        if "origins" in data:
            ray_data = (data["origins"], data["directions"])
        data = data["contacts"]
    try:
        points = np.array(data, dtype=np.float64) * scale
    except (TypeError, ValueError):
        raise InputError(f"{file}: contacts must be a list of [x, y, z] numbers") from None
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise InputError(f"{file}: contacts must be a non-empty list of [x, y, z]; got shape {points.shape}")
    _finite(points, str(file))
    sigma = None
    if noise is not None:
        try:
            sigma = np.array(noise, dtype=np.float64) * scale
        except (TypeError, ValueError):
            raise InputError(f"{file}: 'noise' must be a list of numbers") from None
        if sigma.shape != (len(points),) or not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
            raise InputError(f"{file}: 'noise' needs one positive finite value per contact")
    rays = np.full((len(points), 6), np.nan)
    if ray_data is not None:
        try:
            o = np.array(ray_data[0], dtype=np.float64) * scale
            d = np.array(ray_data[1], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(
                f"{file}: 'origins' and 'directions' must be lists of [x, y, z] numbers"
            ) from None
        if o.shape != points.shape or d.shape != points.shape:
            raise InputError(f"{file}: 'origins' and 'directions' need one [x, y, z] per contact")
        _finite(o, str(file))
        _finite(d, str(file))
        rays = np.concatenate([o, d], axis=1)
    return points, sigma, rays


def read_pose(path: str | Path) -> Pose:
    """A pose from a JSON file (see the module docstring)."""
    file, text = _read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{file}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return pose_from_dict(data, str(file))


def pose_from_dict(data: Any, where: str = "pose") -> Pose:
    """A pose from parsed JSON: :meth:`Pose.from_dict`'s forms, a 4x4 list, and an optional ``units``
    of the translation (``m``, ``cm``, ``mm``)."""
    if isinstance(data, list):
        data = {"matrix": data}
    if isinstance(data, dict) and "units" in data:
        scale = _unit(data["units"], where)
        data = {key: value for key, value in data.items() if key != "units"}
        try:
            if "quaternion" in data:
                data["translation"] = (
                    np.asarray(data.get("translation", [0, 0, 0]), dtype=float) * scale
                ).tolist()
            elif "matrix" in data:
                matrix = np.array(data["matrix"], dtype=float)
                matrix[:3, 3] *= scale  # the units are the translation's, in either form
                data["matrix"] = matrix.tolist()
        except (TypeError, ValueError, IndexError):
            raise InputError(f"{where}: pose values must be numbers, the matrix 4x4") from None
    return Pose.from_dict(data, where)


def pose_to_dict(pose: Pose) -> dict[str, Any]:
    """JSON-ready form of a pose (:meth:`Pose.to_dict`): translation (m), quaternion (w, x, y, z), matrix."""
    return pose.to_dict()


#: The keys of a BOP ``models_info.json`` entry that declare a symmetry.
_BOP_SYMMETRY_KEYS = ("symmetries_discrete", "symmetries_continuous")


def read_symmetry(text: str) -> str | dict[str, Any] | None:
    """A declared symmetry from a command-line value: a short form, or a BOP ``models_info.json``.

    ``"detect"`` gives ``None`` (detect it). A short form (``none``, ``revolution:z``,
    ``cyclic:4:z`` ...) is returned as is, checked against the mesh later. An existing
    file, or ``FILE:ID``, is read as BOP's ``models_info.json`` (``{id: entry}``: the
    entry ``ID``, or the only one) or as one entry; the entry's symmetry keys are
    returned (``symmetries_discrete``: 4x4 row-major with translations in mm;
    ``symmetries_continuous``: axis and offset in mm).
    """
    value = text.strip()
    if value == "detect":
        return None
    name, key = value, None
    if not Path(value).is_file() and ".json:" in value:
        name, _, key = value.rpartition(":")
    if not Path(name).is_file():
        if name.endswith(".json"):
            raise InputError(f"{name}: no such file (a BOP models_info.json, or FILE:ID)")
        return value
    file, body = _read_text(name)
    try:
        data = json.loads(body)
    except json.JSONDecodeError as exc:
        raise InputError(f"{file}: not JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise InputError(f"{file}: a models_info.json is a JSON object of models (or one model's entry)")
    if not any(k in data for k in (*_BOP_SYMMETRY_KEYS, "diameter")):
        ids = sorted(data, key=lambda k: (len(k), k))
        if key is None and len(ids) != 1:
            more = ", ..." if len(ids) > 8 else ""
            raise InputError(
                f"{file} holds {len(ids)} models (ids {', '.join(ids[:8])}{more}); name one: {file}:ID"
            )
        chosen = ids[0] if key is None else key
        if chosen not in data:
            raise InputError(f"{file} has no model {chosen!r}; its ids are {', '.join(ids[:8])}")
        data = data[chosen]
        if not isinstance(data, dict):
            raise InputError(f"{file}: model {chosen!r} is not a JSON object")
    return {k: data[k] for k in _BOP_SYMMETRY_KEYS if k in data}
