"""``activetouch serve`` as a subprocess for the tests, and the session they open on it."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

import activetouch as at
from activetouch.files import pose_to_dict

INITIAL = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
TRUTH = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
SPEC = {
    "mesh": "potato",
    "initial_pose": pose_to_dict(INITIAL),
    "prior": {"rotation_sd": 0.2, "translation_sd": 0.02},
    "criterion": "dopt",
    "seed": 3,
}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Server:
    """``activetouch serve`` as a subprocess."""

    def __init__(self, state: Path, *extra: str) -> None:
        self.state, self.extra = state, extra
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> Server:
        argv = [sys.executable, "-m", "activetouch", "serve", "--port", str(self.port)]
        argv += ["--state-dir", str(self.state), *self.extra]
        self.process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(self.process.stderr.read().decode() if self.process.stderr else "died")
            try:
                if httpx.get(f"{self.url}/v1/health", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("the server did not start within 120 s")

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=30)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            self.process.wait(timeout=30)
