"""A simulated episode runs the robot's code path: a session reopened from its evidence agrees with it."""

from __future__ import annotations

import pytest

import activetouch as at
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import episode_tracker

CONFIGS = {
    "local": ExperimentConfig(
        object="potato", runs=1, touches=7, policies=("dopt",), estimators=("hypotheses",)
    ),
    "global": ExperimentConfig(
        object="potato",
        runs=1,
        touches=8,
        random_touches=5,
        init_rotation_deg=180.0,
        policies=("mi",),
        estimators=("hypotheses",),
    ),
    "table": ExperimentConfig(
        object="potato", runs=1, touches=7, policies=("dopt",), estimators=("hypotheses",), table=True
    ),
    "tiqf": ExperimentConfig(object="potato", runs=1, touches=7, policies=("kl",), estimators=("tiqf",)),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_a_session_reopened_from_an_episodes_evidence_has_its_estimate(
    potato: at.ObjectModel, name: str
) -> None:
    config = CONFIGS[name]
    estimator = "tiqf" if name == "tiqf" else "hypotheses"
    tracker = episode_tracker(potato, config, config.policies[0], 0, estimator)
    assert len(tracker.log.contacts) == config.touches and tracker.estimate is not None
    # The session is built from the contract alone: the episode's prior, options, noise and seed.
    known = tracker.prior.orientation_known
    spec = at.SessionSpec(
        mesh="potato",
        initial_pose=tracker.prior.pose if known else None,
        prior=tracker.prior,
        estimator=estimator,
        seed=tracker.seed,
        default_noise=tracker.default_noise,
        hypotheses_options=tracker.hypotheses_options,
        tiqf_options=tracker.tiqf_options,
    )
    session = at.TouchSession.from_spec(spec, potato, evidence=tracker.log)
    assert session.estimate is not None
    assert session.estimate.to_dict() == tracker.estimate.to_dict()
    # And the evidence itself came through whole: every contact and every missed ray, with
    # the bank's updates where they came (TIQF registers everything once, at the end).
    replayed, episode = session.evidence.to_dict(), tracker.log.to_dict()
    if estimator == "tiqf":
        assert replayed.pop("updates") == [len(tracker.log)]
        episode.pop("updates")
    assert replayed == episode
