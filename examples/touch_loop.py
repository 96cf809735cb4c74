"""A simulated robot closes the loop: touch, estimate, ask for the next touch, repeat.

Runs offline on the built-in "potato" object in a few seconds:
``python examples/touch_loop.py``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.geometry.quaternion import quaternion_from_rotation, rotation_from_quaternion
from activetouch.report.metrics import position_error, rotation_error_deg
from activetouch.sensors import SimulatedSensor


def main(touches: int = 12, seed: int = 1) -> list[float]:
    rng = np.random.default_rng(seed)
    model = at.ObjectModel.load("potato")
    truth = at.Pose(quaternion_from_rotation(Rotation.random(random_state=seed)), np.array([0.4, 0.0, 0.1]))
    # A rough initial guess, 15 degrees and 2 cm off, as a vision system might give.
    error = Rotation.from_rotvec(np.radians(15) * np.array([0.6, 0.0, 0.8]))
    initial = at.Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(truth.quaternion)),
        truth.translation + np.array([0.02, -0.01, 0.0]),
    )
    sensor = SimulatedSensor(model, truth, noise=0.001, rng=rng)
    planner = at.NextBestTouch(model, criterion="kl", n_candidates=200)
    contacts: list[np.ndarray] = []
    estimate = None
    errors = []
    misses = 0
    while len(contacts) < touches:
        if estimate is None or misses >= 10:
            # The first three touches, and any touch after ten planned rays missed
            # the real object, are random rays at the current belief.
            ray = at.RandomTouch(model, 1).candidates(initial if estimate is None else estimate.pose, rng)
            origin, direction = ray.origins[0], ray.directions[0]
        else:
            proposal = planner.propose(estimate, np.array(contacts), rng)
            origin, direction = proposal.origin, proposal.direction
        contact = sensor.touch(origin, direction)
        if contact is None:
            misses += 1
            continue
        misses = 0
        contacts.append(contact)
        if len(contacts) >= 3:
            estimate = at.register_to_model(model, np.array(contacts), initial)
            errors.append(rotation_error_deg(estimate.pose, truth))
            print(
                f"touch {len(contacts):2d}: rotation error {errors[-1]:6.2f} deg, "
                f"position error {position_error(estimate.pose, truth) * 1e3:6.2f} mm"
            )
    return errors


if __name__ == "__main__":
    main()
