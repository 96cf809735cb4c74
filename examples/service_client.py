"""A robot stack talking to ``activetouch serve`` over HTTP, with nothing but the standard library.

Run a server (``pip install "activetouch[serve]"``, then ``activetouch serve``) and
``python examples/service_client.py http://127.0.0.1:8750``; without a URL this script
starts its own server on a free loopback port. The "robot" is a simulated sensor
touching the built-in potato at a pose the service does not know.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import urllib.request
from typing import Any

import numpy as np

import activetouch as at
from activetouch.report.metrics import rotation_error_deg
from activetouch.sensors import SimulatedSensor


def call(method: str, url: str, body: dict[str, Any] | None = None) -> Any:
    """One JSON request; the reply's JSON."""
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(
        url, data=data, method=method, headers={"content-type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=60) as reply:
        return json.loads(reply.read())


def start_server() -> tuple[subprocess.Popen[str], str]:
    """``activetouch serve`` on any free loopback port; it prints its URL once it listens."""
    state = tempfile.mkdtemp(prefix="activetouch-state-")
    argv = [sys.executable, "-m", "activetouch", "serve", "--port", "0", "--state-dir", state]
    server = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert server.stdout is not None
    line = server.stdout.readline()  # "activetouch serve: listening on http://127.0.0.1:PORT (...)"
    if "listening on" not in line:
        server.kill()
        raise RuntimeError(f"the server did not start: {line!r}")
    return server, line.split()[4]


def main(url: str | None = None, touches: int = 15) -> list[float]:
    server = None
    if url is None:
        server, url = start_server()
    try:
        truth = at.Pose.from_euler("xyz", [20, -10, 35], [0.3, 0.1, 0.05], degrees=True)
        initial = at.Pose.from_euler("xyz", [5, 0, 25], [0.31, 0.09, 0.06], degrees=True)  # from vision
        robot = SimulatedSensor(at.ObjectModel.load("potato"), truth, 0.002, np.random.default_rng(0))
        session = call(
            "POST",
            f"{url}/v1/sessions",
            {
                "mesh": "potato",
                "initial_pose": {
                    "translation": initial.translation.tolist(),
                    "quaternion": initial.quaternion.tolist(),
                },
                "prior": {"rotation_sd": 0.3, "translation_sd": 0.02},
                "criterion": "dopt",
            },
        )
        base = f"{url}/v1/sessions/{session['id']}"
        errors = []
        while len(errors) < touches:
            ray = call("GET", f"{base}/next-touch")
            contact = robot.touch(ray["origin"], ray["direction"])
            if contact is None:
                call("POST", f"{base}/misses", {"origin": ray["origin"], "direction": ray["direction"]})
                continue
            body = {
                "point": contact.tolist(),
                "noise": 0.002,
                "origin": ray["origin"],
                "direction": ray["direction"],
            }
            reply = call("POST", f"{base}/contacts", body)
            estimate = reply["estimate"]
            if estimate is None:
                continue  # fewer than three contacts: no pose yet
            pose = at.Pose.from_dict(estimate["pose"])
            errors.append(rotation_error_deg(pose, truth))
            print(
                f"contact {reply['contacts']:2d}: rotation error {errors[-1]:6.2f} deg, "
                f"confidence {estimate['confidence']:.2f}"
            )
        return errors
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=30)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
