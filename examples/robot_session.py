"""A robot session with the default estimator: rays, misses, D-optimal touches, the floor.

The integrator's loop of the README, against a simulated robot on the built-in
"potato" object; offline, a few seconds: ``python examples/robot_session.py``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.geometry.quaternion import quaternion_from_rotation, rotation_from_quaternion
from activetouch.planning.floor import cramer_rao, floor_rms
from activetouch.report.metrics import rotation_error_deg
from activetouch.sensors import SimulatedSensor


def main(touches: int = 12, seed: int = 3) -> list[float]:
    model = at.ObjectModel.load("potato")
    truth = at.Pose(quaternion_from_rotation(Rotation.random(random_state=seed)), np.array([0.4, 0.0, 0.1]))
    # A vision guess 25 degrees and 3 cm off; we say how unsure it is.
    error = Rotation.from_rotvec(np.radians(25) * np.array([0.0, 0.6, 0.8]))
    initial = at.Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(truth.quaternion)),
        truth.translation + np.array([0.03, 0.0, -0.01]),
    )
    prior = at.PosePrior(initial, math.radians(20), 0.03)
    robot = SimulatedSensor(model, truth, noise=0.002, rng=np.random.default_rng(seed))
    session = at.TouchSession(model, initial, prior=prior, criterion="dopt", default_noise=0.002, seed=seed)
    origins, directions, errors = [], [], []
    while len(session.contacts) < touches:
        touch = session.propose()
        contact = robot.touch(touch.origin, touch.direction)
        if contact is None:
            session.add_miss(touch.origin, touch.direction)  # evidence: the object is not there
            continue
        session.add_contact(contact, origin=touch.origin, direction=touch.direction)
        origins.append(touch.origin)
        directions.append(touch.direction)
        estimate = session.estimate
        if estimate is None:
            continue
        errors.append(rotation_error_deg(estimate.pose, truth))
        floor, _ = floor_rms(
            cramer_rao(model, truth, np.array(origins), np.array(directions), 0.002, prior),
            truth,
            model.centroid,
        )
        # The floor bounds the rms error over many runs with these touches, not this run's error.
        trust = "confident" if estimate.confident else "not yet confident"
        print(
            f"touch {len(session.contacts):2d}: rotation error {errors[-1]:6.2f} deg "
            f"(rms bound over runs {floor:5.2f}), confidence {estimate.confidence:.2f} ({trust}), "
            f"{len(estimate.modes)} mode(s), {session.misses} missed rays"
        )
    return errors


if __name__ == "__main__":
    main()
