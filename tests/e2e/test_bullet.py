"""The Bullet fingertip: its contacts against the exact swept ball, and a sweep driven by it."""

from __future__ import annotations

import numpy as np
import pytest

import activetouch as at
from activetouch.errors import InputError
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.episode import run_episode
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.planning.candidates import box_rays
from activetouch.sensors.bullet import bullet_available

pytestmark = pytest.mark.skipif(
    not bullet_available(), reason="pybullet is not installed (pip install 'activetouch[physics]')"
)

RADIUS = 0.005


def _sensor(model: at.ObjectModel, pose: at.Pose, noise: float = 0.0) -> object:
    from activetouch.sensors.bullet import BulletSensor

    return BulletSensor(model, pose, noise, np.random.default_rng(0), probe_radius=RADIUS)


def test_bullet_contacts_agree_with_the_swept_ball(potato: at.ObjectModel) -> None:
    pose = at.Pose(quaternion_from_matrix(so3.exp(np.array([0.4, -0.3, 1.1]))), np.array([0.1, -0.05, 0.2]))
    sensor = _sensor(potato, pose)
    origins, directions = box_rays(potato.bounds, 0.03, pose, 120, np.random.default_rng(3))
    ours = potato.intersect(origins, directions, pose, radius=RADIUS)
    travel = np.array([sensor.first_contact(o, d)[0] for o, d in zip(origins, directions, strict=True)])
    hit = np.isfinite(travel)
    # The same rays touch: allow the few that pass within a hair of the object (Bullet's tolerance).
    assert np.count_nonzero(hit != ours.hit) <= 2
    both = hit & ours.hit
    assert both.sum() >= 30
    difference = travel[both] - ours.distances[both]
    assert np.median(np.abs(difference)) < 2e-5  # 0.02 mm
    assert np.percentile(np.abs(difference), 90) < 1e-4
    # Bullet's contact normal is the offset surface's normal at the centre.
    normals = np.array(
        [sensor.first_contact(o, d)[1] for o, d in zip(origins[both], directions[both], strict=True)]
    )
    cosine = np.einsum("ij,ij->i", normals, ours.normals[both])
    assert np.median(cosine) > np.cos(np.radians(1.0))


def test_bullet_sensor_reports_noisy_centres_and_misses(potato: at.ObjectModel) -> None:
    pose = at.Pose.identity()
    sensor = _sensor(potato, pose, noise=0.001)
    up = np.array([0.0, 0.0, 1.0])
    below = potato.centroid - 0.5 * up
    contact = sensor.touch(below, up)
    assert contact is not None
    distance = potato.distance_to_surface(contact[None], pose, method="exact")[0]
    assert abs(distance - RADIUS) < 0.005  # a centre a radius off the surface, with 1 mm noise
    assert sensor.touch(below + np.array([1.0, 0.0, 0.0]), up) is None
    assert sensor.misses == 1
    from activetouch.sensors.bullet import BulletSensor

    with pytest.raises(InputError, match="probe_radius must be above 0"):
        BulletSensor(potato, pose, 0.001, np.random.default_rng(0), probe_radius=0.0)


def test_sweep_with_the_bullet_sensor_is_deterministic(potato: at.ObjectModel) -> None:
    config = ExperimentConfig(
        object="potato",
        policies=("dopt",),
        estimators=("hypotheses",),
        runs=1,
        touches=6,
        noise=0.001,
        sensor="bullet",
        probe_radius=RADIUS,
    )
    rows = run_episode(potato, config, "dopt", 0, "hypotheses")
    again = run_episode(potato, config, "dopt", 0, "hypotheses")
    columns = ("rotation_error_deg", "position_error_m", "crb_rotation_deg", "missed_rays")
    assert [[r[c] for c in columns] for r in rows] == [[r[c] for c in columns] for r in again]
    assert rows[-1]["touch"] == 6 and rows[-1]["failure"] == ""
    # The ball's front given as a point probe is another model of the same touches.
    front = run_episode(
        potato, ExperimentConfig(**{**config.__dict__, "contact_point": "front"}), "dopt", 0, "hypotheses"
    )
    assert front[0]["rotation_error_deg"] != rows[0]["rotation_error_deg"]
