"""The integrator's loop, once for every test: propose, touch, add the contact or the miss."""

from __future__ import annotations

import activetouch as at
from activetouch.sensors import SimulatedSensor


def touch_once(session: at.TouchSession, sensor: SimulatedSensor, noise: float | None = None) -> at.Proposal:
    """One touch of the loop: the session's proposal, executed by the sensor, fed back with its ray."""
    proposal = session.propose()
    contact = sensor.touch(proposal.origin, proposal.direction)
    if contact is None:
        session.add_miss(proposal.origin, proposal.direction)
    else:
        session.add_contact(contact, noise, origin=proposal.origin, direction=proposal.direction)
    return proposal


def touch_until(
    session: at.TouchSession, sensor: SimulatedSensor, contacts: int, noise: float | None = None
) -> at.TouchSession:
    """Touch until the session holds ``contacts`` contacts (misses are evidence on the way)."""
    for _ in range(20 * contacts):  # a mesh that keeps being missed ends the loop, not the test run
        if len(session.contacts) >= contacts:
            return session
        touch_once(session, sensor, noise)
    raise AssertionError(f"{contacts} contacts not reached in {20 * contacts} touches")
