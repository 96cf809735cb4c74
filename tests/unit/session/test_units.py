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
