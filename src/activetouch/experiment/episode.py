"""The paper's simulation protocol: episodes, paired seeds, sweeps, resumable results.

An episode (docs/method.md §4): a true pose, an initial estimate off by a random
rotation (XYZ Euler angles uniform in ±``init_rotation_deg``) and translation
(uniform in ±``init_translation_m`` per axis), three random touches, then the
policy's touches up to ``touches``. After every touch from the third on, all
contacts are registered from the initial estimate and the errors are recorded.
A ray that misses the object adds no contact, is counted in ``missed_rays`` and
the policy plans again.

Seeds are paired: run ``r`` of every policy shares the true pose, the initial
error and the first three touches (rays and noise); only what the policy chooses
differs. An episode's rows depend only on the configuration, the policy and the
run, so serial, multi-process and Dask sweeps write identical files.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import replace
from enum import IntEnum
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ActiveTouchError
from ..estimation.prior import PosePrior, Prior, RestingPrior
from ..geometry import so3
from ..geometry.plane import SupportPlane
from ..geometry.pose import Pose
from ..geometry.quaternion import quaternion_from_matrix, quaternion_from_rotation, rotation_from_quaternion
from ..objects.model import ObjectModel
from ..objects.symmetry import SymmetryGroup
from ..planning.candidates import CandidateSampler
from ..planning.floor import cramer_rao, floor_rms
from ..planning.proposal import Proposal
from ..report import metrics
from ..report.replay import EpisodeReplay
from ..sensors import FalseContacts, FrontOfBall, TouchSensor, execute, make_sensor, random_touch
from ..tracking.tracker import Tracker
from .config import ExperimentConfig

__all__ = [
    "EpisodeError",
    "episode_poses",
    "episode_tracker",
    "metric_points",
    "run_episode",
    "simulate_episode",
]

#: Criteria whose choices are recorded at every decision on the 6-D belief (``choices``).
COMPARED = ("dopt", "kl", "renyi", "bhattacharyya", "fisher", "wasserstein")
#: Rays that may miss in a row before an episode is given up: the object is out of reach.
HARD_MISS_LIMIT = 1000
#: The true position is uniform in a cube of this half side (m) around the world origin: a
#: table-top workspace; the errors do not depend on it, the rays are drawn around the object.
WORKSPACE_HALF_SIDE = 0.2
#: Seeds handed to SciPy's and the bank's generators are drawn below this (a positive int32).
SEED_BOUND = 2**31
#: Smallest contact s.d. (m) the estimators and the floor assume: a noise-free simulation
#: (``noise=0``) still needs a finite likelihood.
MIN_NOISE = 1e-4
#: Smallest prior s.d. (radians, metres) for a zero initial error: a proper, tiny prior.
MIN_PRIOR_ROTATION = 1e-6
MIN_PRIOR_TRANSLATION = 1e-9


class EpisodeError(ActiveTouchError):
    """An episode that cannot go on (its rays keep missing, no candidate hits): recorded as failed."""


# --- one episode ---------------------------------------------------------------------------


class Stream(IntEnum):
    """The named random streams of a run (part of the seed's spawn key; the numbers are fixed)."""

    #: The true pose and the initial error, shared by every estimator and policy.
    POSES = 0
    #: The random first touches and their noise, shared by every estimator and policy.
    FIRST_TOUCHES = 1
    #: The policy's candidate rays (keyed by the policy, shared across estimators).
    POLICY = 2
    #: The noise of the policy's touches (keyed by the policy).
    POLICY_NOISE = 3
    #: The seed of the hypothesis bank's draws.
    BANK = 4
    #: The noise of the measured normals (keyed by the policy), apart from the contacts' own.
    NORMAL_NOISE = 5
    #: Which of the policy's touches stop early, and where (keyed by the policy).
    FALSE_CONTACTS = 6


def _stream(config: ExperimentConfig, run: int, stream: Stream, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(run, int(stream), *key)))


def _policy_key(policy: str) -> int:
    return zlib.crc32(policy.encode())


#: The table of ``ExperimentConfig.table``: the plane z = 0.
TABLE = SupportPlane([0.0, 0.0, 1.0], 0.0)


def table_prior(model: ObjectModel, config: ExperimentConfig) -> RestingPrior:
    """The prior of an object on the table: resting over the whole region."""
    return PosePrior.resting_on(TABLE, np.zeros(3), config.table_half_extent, model=model)


def _table_ignored(model: ObjectModel, config: ExperimentConfig) -> Prior:
    """The prior of an estimator that does not know of the table: the box that holds every
    resting centroid, and any orientation."""
    resting = table_prior(model, config)
    return PosePrior.unknown_orientation(resting.centre, resting.half_extent)


def episode_poses(config: ExperimentConfig, run: int, model: ObjectModel | None = None) -> tuple[Pose, Pose]:
    """The true pose and the initial estimate of run ``run`` (shared by all policies).

    On a table (``config.table``, which needs ``model``) the truth rests in a stable
    pose, untilted, and the initial estimate is the truth (unused: the prior is the
    table's).
    """
    rng = _stream(config, run, Stream.POSES)
    if config.table:
        assert model is not None  # the stable poses are the model's
        prior = table_prior(model, config)
        stable = prior.stable
        k = int(rng.choice(len(stable), p=stable.probabilities))
        turn = so3.exp(np.array([[0.0, 0.0, rng.uniform(0.0, 2.0 * np.pi)]]))[0]
        rot = turn @ stable.rotations[k]
        u = np.array([*rng.uniform(-1.0, 1.0, 2) * config.table_half_extent, stable.heights[k]])
        truth = Pose(quaternion_from_matrix(rot), u - rot @ model.centroid)
        return truth, truth
    truth_rot = Rotation.random(random_state=int(rng.integers(SEED_BOUND)))
    truth = Pose(
        quaternion_from_rotation(truth_rot), rng.uniform(-WORKSPACE_HALF_SIDE, WORKSPACE_HALF_SIDE, 3)
    )
    error = Rotation.from_euler("xyz", rng.uniform(-1, 1, 3) * config.init_rotation_deg, degrees=True)
    initial = Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(truth.quaternion)),
        truth.translation + rng.uniform(-1, 1, 3) * config.init_translation_m,
    )
    return truth, initial


def metric_points(model: ObjectModel, count: int) -> np.ndarray:
    """The vertices ADD and ADI average over: a fixed seeded subset of ``count`` (0: all)."""
    if count == 0 or count >= len(model.vertices):
        return model.vertices
    index = np.sort(np.random.default_rng(0).choice(len(model.vertices), count, replace=False))
    return model.vertices[index]


def episode_prior(model: ObjectModel, config: ExperimentConfig, truth: Pose, initial: Pose) -> Prior:
    """The prior of an episode's estimator: the table's, an unknown orientation, or the protocol's."""
    if config.table:
        return table_prior(model, config) if config.table_prior else _table_ignored(model, config)
    if config.global_search:
        # Orientation unknown: the box is centred at the true centroid moved by the
        # initial translation error, so the centroid is uniform in the box.
        centre = initial.translation + truth.rotation @ model.centroid
        return PosePrior.unknown_orientation(centre, config.init_translation_m)
    # The moment-matched Gaussian of the protocol's uniform initial error; a zero bound
    # still needs a proper (tiny) prior.
    return PosePrior.uniform(
        initial,
        max(np.radians(config.init_rotation_deg), MIN_PRIOR_ROTATION),
        max(config.init_translation_m, MIN_PRIOR_TRANSLATION),
    )


def _floor(
    model: ObjectModel,
    config: ExperimentConfig,
    prior: Prior,
    rays: np.ndarray,
    truth: Pose,
    group: SymmetryGroup,
) -> tuple[float, float]:
    """Cramér-Rao floors (rotation degrees, position metres) of the touches ``rays`` (n, 6).

    The physical probe's rows (a ball's, whatever the estimator is told), so that the
    floor is what the touches allowed; a grazing touch that the exact ball misses at
    the truth adds nothing, and neither does a false contact (the caller leaves them
    out: what an oracle that knew which contacts were false would have). Up to the
    part's ``group``: on the directions other than a free spin.
    """
    radius = float(config.probe_radius)
    # Another engine's touch may graze where the exact ball passes a hair's breadth clear
    # (Bullet stops within its tolerance), and on a table a touch of the table whose noise
    # lifts it out of the table's band is logged as a contact: a ray that misses the true pose
    # carries no information of the model's.
    hit = model.intersect(rays[:, :3], rays[:, 3:], truth, radius=radius).hit
    rays = rays[hit]
    cov = cramer_rao(
        model,
        truth,
        rays[:, :3],
        rays[:, 3:],
        max(config.noise, MIN_NOISE),
        prior,
        probe_radius=radius,
        normal_noise=config.normal_noise,
        group=group,
    )
    return floor_rms(cov, truth, model.centroid)


def _seed_int(config: ExperimentConfig, run: int) -> int:
    return int(_stream(config, run, Stream.BANK).integers(SEED_BOUND))


def run_episode(
    model: ObjectModel, config: ExperimentConfig, policy: str, run: int, estimator: str = "tiqf"
) -> list[dict[str, Any]]:
    """Simulate one episode and return its rows (one per touch from the third on).

    Run ``run`` shares its true pose, initial error and random first touches across
    policies and estimators; the policy's own streams are shared across estimators.

    Raises
    ------
    EpisodeError
        The episode cannot go on: more than ``HARD_MISS_LIMIT`` rays in a row missed.
    """
    return _Episode(model, config, policy, run, estimator).run()


def simulate_episode(
    model: ObjectModel, config: ExperimentConfig, policy: str, run: int, estimator: str = "tiqf"
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """:func:`run_episode`'s rows and the episode's replay (:mod:`.replay`), the same rows.

    Raises
    ------
    EpisodeError
        As :func:`run_episode`.
    """
    episode = _Episode(model, config, policy, run, estimator)
    rows = episode.run()
    return rows, episode.replay.to_dict(episode.tracker.log, episode.false_contacts)


def episode_tracker(
    model: ObjectModel, config: ExperimentConfig, policy: str, run: int, estimator: str = "tiqf"
) -> Tracker:
    """The tracker of one simulated episode, after its last touch: its evidence, estimate and planner.

    The episode is :func:`run_episode`'s; a :class:`~activetouch.session.TouchSession`
    reopened from the tracker's log with its options has the same estimate, bit for bit.
    """
    episode = _Episode(model, config, policy, run, estimator)
    episode.run()
    return episode.tracker


class _Episode:
    """One episode's phases: random first touches until a pose is fixed, then the policy's."""

    def __init__(self, model: ObjectModel, config: ExperimentConfig, policy: str, run: int, estimator: str):
        self.model, self.config, self.policy, self.run_index, self.estimator = (
            model,
            config,
            policy,
            run,
            estimator,
        )
        self.truth, self.initial = episode_poses(config, run, model)
        noise = max(config.noise, MIN_NOISE)
        self.table = TABLE if config.table else None
        planner = config.planner_options
        if planner.normal_noise is None and config.normal_noise is not None:
            planner = replace(planner, normal_noise=config.normal_noise)  # the sensor's normals
        # The tracker gives the planner the rest: the noise, the estimator's options, the radius,
        # and the resting prior's table (with table_prior; without, rays may cross it).
        self.tracker = Tracker(
            model,
            episode_prior(model, config, self.truth, self.initial),
            estimator=estimator,
            policy=policy,
            n_candidates=config.candidates,
            tiqf_options=config.tiqf_options,
            hypotheses_options=config.hypotheses_options,
            default_noise=noise,
            seed=_seed_int(config, run),
            probe_radius=config.estimator_probe_radius,
            planner_options=planner,
        )
        # The contacts (indices in the log) that stopped early on something else.
        self.false_contacts: list[int] = []
        self.first = CandidateSampler(
            model,
            1,
            max_incidence_deg=config.planner_options.sampler.max_incidence_deg,
            support_plane=TABLE if config.table and config.table_prior else None,
        )
        # A contact this close to the table is the table's: logged as a miss of the object.
        self.table_rule = None if self.table is None else (self.table, config.estimator_probe_radius, noise)
        self.points = metric_points(model, config.metric_points)
        # Errors up to the part's symmetry group (declared or detected, found once per model).
        self.group = model.symmetry if config.symmetry else SymmetryGroup.trivial()
        sensor = make_sensor(
            config.sensor,
            model,
            self.truth,
            config.noise,
            _stream(config, run, Stream.FIRST_TOUCHES),
            probe_radius=config.probe_radius,
            normal_noise=config.normal_noise,
            normal_rng=_stream(config, run, Stream.NORMAL_NOISE),
            support_plane=TABLE if config.table else None,
        )
        self.base_sensor = sensor
        front = config.contact_point == "front" and config.probe_radius > 0
        self.sensor: TouchSensor = FrontOfBall(sensor, config.probe_radius) if front else sensor
        self.false: FalseContacts | None = None
        if config.false_contacts > 0:
            self.false = FalseContacts(
                self.sensor,
                config.false_contacts,
                _stream(config, run, Stream.FALSE_CONTACTS, _policy_key(policy)),
            )
            self.sensor = self.false
        # A ball starts its approach two radii behind the planned origin, clear of the object.
        self.backoff = 2.0 * float(config.probe_radius)
        self.rows: list[dict[str, Any]] = []
        self.replay = EpisodeReplay((model.name, estimator, policy, run), self.truth)

    def run(self) -> list[dict[str, Any]]:
        estimate, misses = self._first_touches()
        self._record(estimate, 0.0, misses=misses, fallback=False, choices="")
        # The policy's touches use their own streams from here on.
        self.sensor.rng = _stream(self.config, self.run_index, Stream.POLICY_NOISE, _policy_key(self.policy))
        if self.config.normal_noise is not None:
            self.base_sensor.normal_rng = _stream(  # type: ignore[attr-defined]
                self.config, self.run_index, Stream.NORMAL_NOISE, _policy_key(self.policy)
            )
        policy_rng = _stream(self.config, self.run_index, Stream.POLICY, _policy_key(self.policy))
        if self.false is not None:
            self.false.active = True  # the first touches are the robot's own, clean
        while len(self.tracker.log.contacts) < self.config.touches:
            estimate = self._policy_touch(estimate, policy_rng)
        return self.rows

    def _first_touches(self) -> tuple[Any, int]:
        """Random touches aimed where the prior lets the object be, until the contacts fix a pose."""
        tracker, rng = self.tracker, self.sensor.rng
        misses = 0
        estimate = None
        while estimate is None:
            if misses > HARD_MISS_LIMIT:
                raise EpisodeError(f"{misses} random rays missed the object")
            if (
                random_touch(
                    self.sensor,
                    self.first,
                    tracker.prior,
                    rng,
                    tracker.log,
                    backoff=self.backoff,
                    table=self.table_rule,
                )
                is None
            ):
                misses += 1
                continue
            if len(tracker.log.contacts) >= self.config.random_touches:
                estimate = tracker.update()
        return estimate, misses

    def _policy_touch(self, estimate: Any, rng: np.random.Generator) -> Any:
        """One planned touch: plan, execute, and plan again after a miss (randomly after ``max_misses``)."""
        tracker = self.tracker
        misses = 0
        decision = 0.0
        while True:
            fallback = misses >= self.config.max_misses
            start = time.perf_counter()
            # The criteria's choices on the same candidates, where the belief model weighs hits (6-D).
            proposal = tracker.propose(rng, fallback=fallback, compare=COMPARED)
            decision += time.perf_counter() - start
            origin, contact = execute(self.sensor, proposal.origin, proposal.direction, self.backoff)
            if contact is not None and self.table_rule is not None:
                plane, radius, noise = self.table_rule
                if plane.touches(contact[None], radius, noise)[0]:
                    contact = None  # the table, not the object: the ray went past it
            if contact is not None:
                break
            misses += 1
            # Logged without an update: the protocol plans again on the same estimate.
            tracker.log.add_miss(origin, proposal.direction)
            if misses > HARD_MISS_LIMIT:
                raise EpisodeError(f"{misses} rays in a row missed the object, random ones included")
        if self.false is not None and self.false.last_false:
            self.false_contacts.append(len(tracker.log.contacts))
        estimate = tracker.add_contact(
            contact, None, origin, proposal.direction, self.sensor.last_normal, self.sensor.normal_noise
        )
        choices = ";".join(f"{name}={index}" for name, index in proposal.choices.items())
        self._record(estimate, decision, misses=misses, fallback=fallback, choices=choices, proposal=proposal)
        return estimate

    def _record(
        self,
        estimate: Any,
        decision_time: float,
        *,
        misses: int,
        fallback: bool,
        choices: str,
        proposal: Proposal | None = None,
    ) -> None:
        points, model = self.points, self.model
        pose = estimate.pose
        truth = self.group.nearest(pose, self.truth, model.centroid)
        tracker = self.tracker
        belief = tracker.belief
        crb_rotation, crb_position = _floor(
            model,
            self.config,
            tracker.prior,
            np.delete(tracker.log.rays, self.false_contacts, axis=0),
            self.truth,
            self.group,
        )
        self.rows.append(
            {
                "object": model.name,
                "estimator": self.estimator,
                "policy": self.policy,
                "run": self.run_index,
                "seed": self.config.seed,
                "touch": len(tracker.log.contacts),
                "position_error_m": metrics.position_error(pose, truth),
                "rotation_error_deg": metrics.rotation_error_deg(pose, truth),
                "add_m": metrics.add(points, pose, truth),
                "adi_m": metrics.adi(points, pose, truth, model.nearest_vertex_distance),
                "decision_time_s": decision_time,
                "missed_rays": misses,
                "fallback": fallback,
                "residual_m": estimate.residual,
                "iterations": estimate.iterations,
                "converged": estimate.converged,
                "nees": "" if belief is None else belief.nees(truth),
                "ambiguous": "" if belief is None else belief.ambiguous,
                "belief": tracker.planner.belief,
                "crb_rotation_deg": crb_rotation,
                "crb_position_m": crb_position,
                "choices": choices,
                "failure": "",
                "confidence": "" if belief is None else belief.confidence,
                "modes": "" if belief is None else len(belief.modes),
                "false_contacts": len(self.false_contacts),
                "outliers": "" if belief is None else len(belief.likely_outliers),
                "outliers_caught": ""
                if belief is None
                else len(set(belief.likely_outliers) & set(self.false_contacts)),
            }
        )
        self.replay.add(tracker.log, estimate, proposal, self.rows[-1])
