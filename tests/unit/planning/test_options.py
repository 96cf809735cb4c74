"""The planner's options: typed, grouped, one home per name, the same in every room."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import activetouch as at
from activetouch.errors import InputError
from activetouch.planning.options import PlannerOptions, SamplerOptions
from activetouch.planning.planner import make_planner


def test_sampler_fields_given_flat_or_nested_are_the_same_options() -> None:
    box = ([0.2, -0.4, 0.7], [0.8, 0.4, 1.2])
    upward = [[[0, 0, 1], math.pi / 2]]
    flat = PlannerOptions.build(alpha=0.5, workspace=box, forbidden_directions=upward, max_incidence_deg=70)
    nested = PlannerOptions.build(
        alpha=0.5, sampler={"workspace": box, "forbidden_directions": upward, "max_incidence_deg": 70}
    )
    typed = PlannerOptions(
        alpha=0.5,
        sampler=SamplerOptions(
            workspace=((0.2, -0.4, 0.7), (0.8, 0.4, 1.2)),
            forbidden_directions=(((0.0, 0.0, 1.0), math.pi / 2),),
            max_incidence_deg=70.0,
        ),
    )
    assert flat == nested == typed
    assert hash(flat) == hash(typed)  # JSON's lists became tuples: the options compare and hash
    # Through JSON and back, unchanged: what a session file and config.json hold.
    again = PlannerOptions.build(**json.loads(json.dumps(flat.to_dict())))
    assert again == flat
    # A base keeps what an override leaves alone.
    assert PlannerOptions.build(flat, margin=0.01).sampler.workspace == flat.sampler.workspace


def test_the_sampler_options_reach_the_planners_candidates(potato: at.ObjectModel) -> None:
    pose = at.Pose.identity()
    centre = potato.centroid
    box = (centre - np.array([1.0, 1.0, 0.0]), centre + np.array([1.0, 1.0, 1.0]))
    planner = make_planner(potato, "dopt", 40, options=PlannerOptions.build(workspace=box))
    cands = planner.candidates(pose, np.random.default_rng(0))
    assert np.all(cands.origins[:, 2] >= centre[2])
    assert planner.sampler.workspace is not None


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"noise": 0.002}, "noise is not a planner option: the contact noise is the session's default_noise"),
        (
            {"probe_radius": 0.005},
            "probe_radius is not a planner option: the fingertip's radius is given once",
        ),
        ({"hypotheses_options": {}}, "the planner looks ahead with the estimator's own hypotheses_options"),
        ({"support_plane": {}}, "the table is the prior's"),
        ({"belief": "7d"}, "belief must be one of auto, tiqf, 6d"),
        ({"alpha": 0}, "alpha, the Rényi order, must be a positive number"),
        ({"workspace": ([1, 1, 1], [0, 0, 0])}, "workspace lo must be below hi"),
        ({"forbidden_directions": [[[0, 0, 1], 4.0]]}, "half angle must be in"),
        ({"forbidden_directions": 3}, "forbidden_directions must be a list of"),
        ({"max_incidence_deg": 120}, r"max_incidence_deg must be in \(0, 90\]"),
        ({"sampler": {"margn": 0.1}}, "unknown sampler option"),
        ({"mode_candiates": 3}, "unknown planner option"),
    ],
)
def test_a_bad_planner_option_is_one_line_that_says_what_to_do(overrides: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        PlannerOptions.build(**overrides)


def test_auto_resolves_to_the_estimators_belief(potato: at.ObjectModel) -> None:
    assert PlannerOptions().resolved("6d").belief == "6d"
    assert PlannerOptions(belief="tiqf").resolved("6d").belief == "tiqf"
    # In a session: the hypotheses estimator's 6-D belief unless told; TIQF's with tiqf.
    pose = at.Pose.identity()
    assert at.TouchSession(potato, pose).planner.belief == "6d"
    assert at.TouchSession(potato, pose, planner_options={"belief": "tiqf"}).planner.belief == "tiqf"
    assert at.TouchSession(potato, pose, estimator="tiqf").planner.belief == "tiqf"
    assert at.TouchSession(potato, pose, criterion="mi").planner.belief == "mixture"
