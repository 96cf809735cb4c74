"""The session file: its format, its versions and their upgrades, and a one-object file's model.

A session file holds a session's spec, the identity of its model(s) and its evidence
in the order it came; the estimate is recomputed on load, identically. Files of every
earlier version still load, with the options that reproduce what they were saved with.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..estimation.bank_options import HypothesesOptions
from ..estimation.log import EvidenceLog
from ..estimation.prior import PosePrior
from ..estimation.tiqf import TIQFOptions
from ..files import pose_from_dict
from ..objects.model import ObjectModel
from ..spec import SessionSpec

__all__ = ["FORMAT", "VERSION", "read_one_object", "read_session_file", "upgraded_spec", "write_json"]

FORMAT = "activetouch-session"
#: Version 9 (0.10.1) saves whether a library holds the banks of objects all but ruled
#: out; version 8 (0.10.0) the slice check and the renewed search's fivefold schedule;
#: version 7 (0.9.0) saves the planner's options typed (``planner_options`` with its
#: ``sampler``) and the fingertip's radius at the top only; version 6 (0.8.0) the
#: symmetry group's use and declaration; version 5 (0.7.0)
#: the objective's test, the renewed search and the soft miss;
#: version 4 (0.5.0) the twins; version 3 (0.4.0)
#: the outlier model and the anneal; version 2 holds the spec; version 1 files (the fields
#: flat) still load.
VERSION = 9
#: Options that came with versions 3 to 9 and change estimates or proposals, with the
#: values that reproduce a file saved before them: it reloads with the estimate (and the
#: proposal) it was saved with.
_BEFORE_VERSION_3 = {"outlier_rate": 0.0, "anneal_iterations": 0}
_BEFORE_VERSION_4 = {"max_twins": 0}
_BEFORE_VERSION_5 = {"objective_test": False, "recheck_draws": 0, "soft_miss": False}
_BEFORE_VERSION_6 = {"symmetry": False}
_BEFORE_VERSION_8 = {"slice_search": False, "slice_confidence": False, "recheck_surer": 0.0}
_BEFORE_VERSION_9 = {"hold_ruled_out": False}


def write_json(file: Path, data: dict[str, Any]) -> Path:
    """Write a session file atomically (a temporary file, then a rename)."""
    if file.is_dir():
        raise InputError(f"cannot save the session to {str(file)!r}: it is a folder; give a file name")
    tmp = file.with_name(file.name + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        tmp.replace(file)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(f"cannot save the session to {str(file)!r}: {exc.strerror}") from None
    return file


def read_session_file(file: Path) -> dict[str, Any]:
    """A session file's JSON, refusing what is not one."""
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{file}: no such session file") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{file}: not a readable session file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{file}: not an activetouch session (no 'format': '{FORMAT}')")
    version = data.get("version", 2)
    if isinstance(version, int) and version > VERSION:
        raise InputError(
            f"{file}: a session file of version {version}, from a newer activetouch (this one reads up "
            f"to version {VERSION}): upgrade activetouch"
        )
    return data


def upgraded_spec(data: dict[str, Any]) -> dict[str, Any]:
    """A version-2-or-later file's spec fields, with the options that reproduce what it was
    saved with: each option that came after its version, off."""
    fields = dict(data["spec"])
    version = data.get("version", 2)
    if version < VERSION:
        earlier = {**_BEFORE_VERSION_3} if version < 3 else {}
        for since, before in (
            (4, _BEFORE_VERSION_4),
            (5, _BEFORE_VERSION_5),
            (6, _BEFORE_VERSION_6),
            (8, _BEFORE_VERSION_8),
            (9, _BEFORE_VERSION_9),
        ):
            if version < since:
                earlier.update(before)
        fields["hypotheses_options"] = {**earlier, **(fields.get("hypotheses_options") or {})}
    return fields


def read_one_object(
    data: dict[str, Any], file: Path, model: ObjectModel | None
) -> tuple[SessionSpec, ObjectModel, dict[str, Any], EvidenceLog]:
    """A one-object session file's spec (upgraded to this version), model, model source and evidence.

    The model is reloaded from its source unless given, and refused if its mesh changed
    since the session was saved.
    """
    source = {k: v for k, v in data["model"].items() if k in ("mesh", "scale_to", "sha256")}
    if "spec" in data:
        fields = upgraded_spec(data)
        spec = SessionSpec.from_dict(fields)
    else:
        spec = _spec_of_version_1(data, file)
    if model is None:
        if "mesh" not in source:
            raise InputError(f"{file}: the session does not say which mesh it used; pass the model")
        model = ObjectModel.load(source["mesh"], scale_to=source.get("scale_to"))
    saved_hash, current_hash = source.get("sha256"), model.source.get("sha256")
    if saved_hash and current_hash and saved_hash != current_hash:
        raise InputError(
            f"{file}: the mesh {model.source.get('mesh')} changed since the session was saved "
            f"(sha256 {current_hash[:12]}..., saved {saved_hash[:12]}...); "
            "restore it, or start a new session"
        )
    if len(model.faces) != data["model"]["faces"]:
        raise InputError(
            f"{file}: the session used a mesh with {data['model']['faces']} faces, "
            f"this one has {len(model.faces)}"
        )
    return spec, model, source, EvidenceLog.from_dict(data, str(file))


def _spec_of_version_1(data: dict[str, Any], file: Path) -> SessionSpec:
    """The spec of a session file written before the contract (version 1, or none)."""
    initial = None if data["initial_pose"] is None else pose_from_dict(data["initial_pose"], str(file))
    return SessionSpec(
        mesh=str(data["model"].get("mesh") or data["model"].get("name")),
        scale_to=data["model"].get("scale_to"),
        initial_pose=initial,
        prior=PosePrior.from_dict(data["prior"]) if "prior" in data else None,
        # Files from before the hypotheses estimator had TIQF only.
        estimator=data.get("estimator", "tiqf"),
        criterion=data["criterion"],
        n_candidates=data["n_candidates"],
        seed=data["seed"],
        default_noise=data["default_noise"],
        check_units=data["check_units"],
        hypotheses_options=HypothesesOptions(
            **{
                **_BEFORE_VERSION_3,
                **_BEFORE_VERSION_4,
                **_BEFORE_VERSION_5,
                **_BEFORE_VERSION_6,
                **_BEFORE_VERSION_8,
                **_BEFORE_VERSION_9,
                **_known(HypothesesOptions, data.get("hypotheses_options", {})),
            }
        ),
        tiqf_options=TIQFOptions(**_renamed(data["options"], {"covariance": "covariance_mode"})),
        planner_options=data["planner_options"],
    )


def _renamed(fields: dict[str, Any], renames: dict[str, str]) -> dict[str, Any]:
    """Option fields of a file saved before a field was renamed, under their current names."""
    return {renames.get(k, k): v for k, v in fields.items()}


def _known(cls: Any, fields: dict[str, Any]) -> dict[str, Any]:
    """The fields of a saved options record that ``cls`` still has (removed ones are dropped)."""
    names = set(cls.__dataclass_fields__)
    return {k: v for k, v in fields.items() if k in names}
