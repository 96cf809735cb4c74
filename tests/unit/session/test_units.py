"""Units far off are refused on every path, with the unit named: a noise, a prior's spread."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.cli import main
from activetouch.errors import InputError

INITIAL = at.Pose.from_rotvec([0.1, 0.0, 0.2], [0.4, 0.0, 0.1])


def test_a_noise_in_millimetres_is_refused_everywhere(potato: at.ObjectModel) -> None:
    session = at.TouchSession(potato, INITIAL, prior=at.PosePrior(INITIAL, 0.2, 0.02))
    point = INITIAL.apply(potato.surface_points[:1])[0]
    for noise in (2, 5.0, np.float64(0.06)):
        with pytest.raises(InputError, match=r"metres, at most 0.05.*millimetres\? 2 mm is 0.002"):
            session.add_contact(point, noise=noise)
        with pytest.raises(InputError, match=r"contact 2 of 2: noise is a standard deviation in metres"):
            session.add_contacts(np.stack([point, point]), noise=[0.002, noise])
        with pytest.raises(InputError, match="default_noise is a standard deviation in metres"):
            at.SessionSpec(mesh="potato", initial_pose=INITIAL, default_noise=noise)
    assert len(session.contacts) == 0  # nothing half-added
    session.add_contact(point, noise=0.05)  # the largest a sensor may claim
    assert len(session.contacts) == 1


def test_a_prior_spread_in_millimetres_is_refused() -> None:
    with pytest.raises(InputError, match=r"translation_sd is in metres, at most 2; received 20"):
        at.PosePrior(INITIAL, math.radians(10.0), 20.0)
    with pytest.raises(InputError, match=r"half_extent is in metres, at most 2; received 50"):
        at.PosePrior.unknown_orientation([0.4, 0.0, 0.1], 50.0)
    with pytest.raises(InputError, match=r"translation_sd is in metres"):
        at.PosePrior.unknown_orientation([0.4, 0.0, 0.1], translation_sd=[0.01, 0.01, 30.0])
    assert at.PosePrior(INITIAL, 0.2, 1.5).translation_sd[0] == pytest.approx(1.5)


def test_the_command_line_names_its_own_option(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    contacts = tmp_path / "c.csv"
    points = INITIAL.apply(potato.surface_points[:8])
    np.savetxt(contacts, points, delimiter=",", header="x,y,z", comments="")
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(INITIAL.to_dict()))
    argv = ["estimate", "--mesh", "potato", "--contacts", str(contacts), "--initial-pose", str(pose)]
    assert main([*argv, "--noise", "5"]) == 2
    err = capsys.readouterr().err
    assert "--noise is a standard deviation in metres" in err and "Traceback" not in err
    assert main([*argv, "--noise", "0.002"]) != 2  # accepted (its exit status is the fit's)


def test_one_contact_far_off_is_one_contact(potato: at.ObjectModel) -> None:
    session = at.TouchSession(potato, INITIAL, prior=at.PosePrior(INITIAL, 0.2, 0.02))
    with pytest.raises(InputError, match=r"^the contact lies 300 m .*\(its coordinates") as one:
        session.add_contact([300.4, 0.0, 0.1])
    assert "on median" not in str(one.value)
    with pytest.raises(InputError, match=r"^the contacts lie .* on median"):
        session.add_contacts(np.array([[300.4, 0.0, 0.1], [301.0, 0.0, 0.1]]))


def test_strings_nulls_and_booleans_are_not_numbers(potato: at.ObjectModel) -> None:
    session = at.TouchSession(potato, INITIAL, prior=at.PosePrior(INITIAL, 0.2, 0.02))
    point = INITIAL.apply(potato.surface_points[:1])[0]
    for bad, words in (
        (["0.3", point[1], point[2]], "it holds the str '0.3'"),
        ([None, point[1], point[2]], "it holds null"),
        ([True, point[1], point[2]], "it holds the bool True"),
    ):
        with pytest.raises(InputError, match=re.escape(words)):
            session.add_contact(bad)
        with pytest.raises(InputError, match=re.escape(words)):
            session.add_contacts([point.tolist(), bad])
    with pytest.raises(InputError, match=r"first at index \(0,\): nan; expected finite"):
        session.add_contact([float("nan"), 0.0, 0.0])
    assert len(session.contacts) == 0


def test_a_pose_in_millimetres_is_named_and_a_bad_value_before_the_missing_pose(
    potato: at.ObjectModel,
) -> None:
    in_mm = at.Pose([1, 0, 0, 0], [400.0, 0.0, 100.0])
    session = at.TouchSession(potato, in_mm, prior=at.PosePrior(in_mm, 0.2, 0.02))
    with pytest.raises(
        InputError, match=r"the initial pose is 412 m from the origin.*translation in millimetres"
    ):
        session.add_contacts(INITIAL.apply(potato.surface_points[:5]))
    with pytest.raises(InputError, match=r"prior rotation_sd must be a finite positive number; received -1"):
        at.SessionSpec.from_dict({"mesh": "potato", "prior": {"rotation_sd": -1, "translation_sd": 0.02}})
    with pytest.raises(InputError, match="stated about initial_pose"):
        at.SessionSpec.from_dict({"mesh": "potato", "prior": {"rotation_sd": 0.2, "translation_sd": 0.02}})


def _cli(args: list[str], tmp_path: Path, potato: at.ObjectModel) -> int:
    contacts = tmp_path / "c.csv"
    np.savetxt(contacts, INITIAL.apply(potato.surface_points[:8]), delimiter=",", header="x,y,z", comments="")
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(INITIAL.to_dict()))
    args = [str(pose) if a == "pose.json" else a for a in args]
    return main(["estimate", "--mesh", "potato", "--contacts", str(contacts), *args])


def _spec(**fields: object) -> at.SessionSpec:
    """A session's specification from its JSON form: the path of session files and service bodies."""
    return at.SessionSpec.from_dict({"mesh": "potato", "initial_pose": INITIAL.to_dict(), **fields})


_PLANE = {"normal": [0, 0, 1], "offset": 0.0}
_RESTING = {"orientation": "resting", "plane": _PLANE, "centre": [0.4, 0.0, 0.1], "half_extent": 0.05}
# Each length and noise 1,000 times off (given in millimetres), on each path that takes it.
FAR_OFF = {
    "contact noise, library": lambda s, p, t: s.add_contact(p, noise=2.0),
    "contact noise, batch": lambda s, p, t: s.add_contacts(p[None], noise=2.0),
    "default noise, library": lambda s, p, t: at.SessionSpec(
        mesh="potato", initial_pose=INITIAL, default_noise=2
    ),
    "default noise, file": lambda s, p, t: _spec(default_noise=2),
    "default noise, CLI": lambda s, p, t: t(["--initial-pose", "pose.json", "--noise", "2"]),
    "translation s.d., library": lambda s, p, t: at.PosePrior(INITIAL, 0.2, 20.0),
    "translation s.d., file": lambda s, p, t: _spec(prior={"rotation_sd": 0.2, "translation_sd": 20}),
    "translation s.d., CLI": lambda s, p, t: t(
        ["--initial-pose", "pose.json", "--prior-translation-m", "20"]
    ),
    "half extent, library": lambda s, p, t: at.PosePrior.unknown_orientation([0.4, 0, 0.1], 50.0),
    "half extent, file": lambda s, p, t: _spec(
        initial_pose=None, prior={"orientation": "unknown", "centre": [0.4, 0, 0.1], "half_extent": 50}
    ),
    "half extent, CLI": lambda s, p, t: t(["--box", "0.4,0,0.1,50"]),
    "probe radius, library": lambda s, p, t: at.SessionSpec(
        mesh="potato", initial_pose=INITIAL, probe_radius=5
    ),
    "probe radius, file": lambda s, p, t: _spec(probe_radius=5),
    "probe radius, CLI": lambda s, p, t: t(["--initial-pose", "pose.json", "--probe-radius", "5"]),
    "table offset, library": lambda s, p, t: at.SupportPlane([0, 0, 1], 700.0),
    "table offset, file": lambda s, p, t: _spec(
        initial_pose=None, prior={**_RESTING, "plane": {**_PLANE, "offset": 700}}
    ),
    "table offset, CLI": lambda s, p, t: t(["--box", "0.4,0,0.1,0.05", "--table", "0,0,1,700"]),
    "table height s.d., file": lambda s, p, t: _spec(initial_pose=None, prior={**_RESTING, "height_sd": 2}),
}


@pytest.mark.parametrize("case", list(FAR_OFF))
def test_every_length_and_noise_1000_times_off_is_refused(
    case: str,
    potato: at.ObjectModel,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    session = at.TouchSession(potato, INITIAL, prior=at.PosePrior(INITIAL, 0.2, 0.02))
    point = INITIAL.apply(potato.surface_points[:1])[0]
    cli = lambda args: _cli(args, tmp_path, potato)  # noqa: E731
    if case.endswith("CLI"):
        assert FAR_OFF[case](session, point, cli) == 2
        said = capsys.readouterr().err
    else:
        with pytest.raises(InputError) as refused:
            FAR_OFF[case](session, point, cli)
        said = str(refused.value)
    # One line that names the unit, and nothing half-added.
    assert "metres" in said and "millimetres?" in said and "Traceback" not in said, said
    assert len(session.contacts) == 0


def test_the_default_noise_is_said_once(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The table says it on its "noise" line; JSON, which has no such line, gets the note.
    for extra, out_has, err_has in (([], True, False), (["--json"], False, True)):
        _cli(["--initial-pose", "pose.json", *extra], tmp_path, potato)
        out, err = capsys.readouterr()
        said = "5 mm per contact, the default" in out, "assumed 5 mm per contact" in err
        assert said == (out_has, err_has), (extra, out, err)
