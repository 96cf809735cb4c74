"""Symmetric parts through the contract: a session, its file, the command line."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.cli import main
from activetouch.errors import InputError
from activetouch.files import read_symmetry
from tests.helpers import touch_randomly

TRUTH = at.Pose.from_rotvec([0.4, 0.2, -0.3], [0.3, 0.1, 0.05])


def _contacts(model: at.ObjectModel, count: int, seed: int = 0) -> np.ndarray:
    """Rows x, y, z, ox, oy, oz, dx, dy, dz of random touches of ``model`` at ``TRUTH`` (σ 1 mm)."""
    contacts, origins, directions, _ = touch_randomly(model, TRUTH, count, 0.001, seed)
    return np.hstack([contacts, origins, directions])


def _csv(path: Path, rows: np.ndarray) -> Path:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["x", "y", "z", "ox", "oy", "oz", "dx", "dy", "dz"])
        writer.writerows(rows.tolist())
    return path


@pytest.fixture(scope="module")
def can() -> at.ObjectModel:
    return at.ObjectModel.load("cylinder")


def test_the_command_line_names_the_free_axis_of_a_can(
    can: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    contacts = _csv(tmp_path / "can.csv", _contacts(can, 30))
    centre = TRUTH.translation + TRUTH.rotation @ can.centroid
    box = ",".join(f"{v:.4f}" for v in [*(centre + 0.01), 0.05])
    base = ["estimate", "--mesh", "cylinder", "--contacts", str(contacts), "--box", box, "--noise", "0.001"]
    assert main([*base, "--json"]) == 0
    detected = json.loads(capsys.readouterr().out)
    estimate = detected["estimate"]
    assert estimate["symmetry"]["label"] == "revolution and a half turn"
    assert estimate["confidence"] > 0.9 and detected["done"]
    # The free axis is the can's axis in the world, up to its sign (the half turn).
    axis = np.array(estimate["free_axes"][0])
    assert abs(float(axis @ (TRUTH.rotation @ np.array([0.0, 0.0, 1.0])))) > math.cos(math.radians(2.0))
    assert main(base) == 0
    text = capsys.readouterr().out
    assert "free axis" in text and "the spin about it is free" in text and "done at 0.9" in text
    # Declared with none, the same touches leave the spin's equivalents as modes, never sure.
    assert main([*base, "--json", "--symmetry", "none"]) == 0
    plain = json.loads(capsys.readouterr().out)["estimate"]
    assert plain["confidence"] < 0.5 and plain["free_axes"] == []
    # Declared in BOP's form (a models_info.json of two models, the can's id named), the same
    # estimate as the detected group.
    bop = {"1": {"diameter": 130.0}, "7": {"diameter": 131.0, **can.symmetry.to_bop()}}
    info = tmp_path / "models_info.json"
    info.write_text(json.dumps(bop))
    assert main([*base, "--json", "--symmetry", f"{info}:7"]) == 0
    declared = json.loads(capsys.readouterr().out)["estimate"]
    assert declared["symmetry"]["source"] == "declared"
    np.testing.assert_allclose(declared["pose"]["quaternion"], estimate["pose"]["quaternion"], atol=1e-9)
    assert declared["confidence"] == pytest.approx(estimate["confidence"], abs=1e-9)
    assert main([*base, "--symmetry", str(info)]) == 2
    assert "holds 2 models" in capsys.readouterr().err


def test_read_symmetry_forms(tmp_path: Path) -> None:
    assert read_symmetry("detect") is None
    assert read_symmetry("revolution:z") == "revolution:z"
    entry = tmp_path / "entry.json"
    entry.write_text(
        json.dumps({"diameter": 50.0, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    )
    assert read_symmetry(str(entry)) == {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    with pytest.raises(InputError, match="no such file"):
        read_symmetry(str(tmp_path / "missing.json"))
    with pytest.raises(InputError, match="has no model '9'"):
        (tmp_path / "info.json").write_text(json.dumps({"1": {"diameter": 1.0}, "2": {"diameter": 2.0}}))
        read_symmetry(f"{tmp_path / 'info.json'}:9")


def test_a_declared_group_survives_the_session_file(can: at.ObjectModel, tmp_path: Path) -> None:
    rows = _contacts(can, 16, seed=2)
    centre = TRUTH.translation + TRUTH.rotation @ can.centroid
    prior = at.PosePrior.unknown_orientation(centre + 0.005, 0.05)
    session = at.TouchSession(can.with_symmetry("cylinder:z"), None, prior=prior, default_noise=0.001)
    for row in rows:
        session.add_contact(row[:3], origin=row[3:6], direction=row[6:])
    assert session.spec.symmetry == "cylinder:z"
    assert session.estimate.symmetry["source"] == "declared"
    again = at.TouchSession.load(session.save(tmp_path / "can.json"))
    assert again.spec.symmetry == "cylinder:z"
    np.testing.assert_array_equal(again.estimate.quaternion, session.estimate.quaternion)
    assert again.estimate.confidence == session.estimate.confidence
    # A spec that declares a group for a library is refused, as is a form the mesh cannot have.
    with pytest.raises(InputError, match="for one mesh"):
        at.SessionSpec(mesh="cylinder,box", prior=prior, symmetry="none")
    with pytest.raises(InputError, match="moves the part's centroid"):
        at.TouchSession.from_spec(
            at.SessionSpec(
                mesh="cylinder",
                prior=prior,
                symmetry={"symmetries_discrete": [[1, 0, 0, 100, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
            )
        )


def test_a_version_5_session_file_reloads_without_the_group(can: at.ObjectModel, tmp_path: Path) -> None:
    rows = _contacts(can, 12, seed=3)
    centre = TRUTH.translation + TRUTH.rotation @ can.centroid
    prior = at.PosePrior.unknown_orientation(centre, 0.05)
    session = at.TouchSession(can, None, prior=prior, default_noise=0.001)
    for row in rows:
        session.add_contact(row[:3], origin=row[3:6], direction=row[6:])
    data = session.to_dict()
    data["version"] = 5
    data["spec"].pop("symmetry")
    del data["spec"]["hypotheses_options"]["symmetry"]
    file = tmp_path / "old.json"
    file.write_text(json.dumps(data))
    old = at.TouchSession.load(file)
    assert not old.spec.hypotheses_options.symmetry
    assert old.estimate.symmetry["label"] == "none" and session.estimate.symmetry["label"] != "none"
