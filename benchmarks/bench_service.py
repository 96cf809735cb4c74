"""Load on loopback: concurrent clients driving touch sessions through ``activetouch serve``.

``python benchmarks/bench_service.py [--clients 16] [--touches 30] [--object bunny] [--workers N]``

Starts a server on a free 127.0.0.1 port, runs ``clients`` threads that each create a
session and take ``touches`` simulated touches (next-touch, then a contact or a miss),
and reports requests per second, p50/p99 latencies, errors and the meshes the server
loaded. Then one client's evidence goes, one request at a time, to a fresh server and
to ``TouchSession.add_contact`` in this process: the overhead of HTTP and JSON.
Bounded: every request times out, and the load stops after ``--budget`` seconds.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import httpx
import numpy as np

import activetouch as at
from activetouch.sensors import SimulatedSensor

TRUTH = at.Pose.from_euler("xyz", [20, -10, 35], [0.3, 0.1, 0.05], degrees=True)
INITIAL = at.Pose.from_euler("xyz", [5, 0, 25], [0.31, 0.09, 0.06], degrees=True)


def start_server(*extra: str) -> tuple[subprocess.Popen[bytes], str]:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    state = tempfile.mkdtemp(prefix="activetouch-bench-")
    argv = [sys.executable, "-m", "activetouch", "serve", "--port", str(port), "--state-dir", state, *extra]
    server = subprocess.Popen(argv)
    url = f"http://127.0.0.1:{port}"
    for _ in range(1200):
        try:
            httpx.get(f"{url}/v1/health", timeout=1.0)
            return server, url
        except httpx.HTTPError:
            time.sleep(0.1)
    server.kill()
    raise RuntimeError("the server did not start")


def touch_body(robot: SimulatedSensor, ray: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The route and body of the robot's answer to a proposed ray."""
    rays = {"origin": ray["origin"], "direction": ray["direction"]}
    contact = robot.touch(ray["origin"], ray["direction"])
    if contact is None:
        return "misses", rays
    return "contacts", {"point": contact.tolist(), "noise": 0.002, **rays}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--touches", type=int, default=30)
    parser.add_argument("--object", default="bunny")
    parser.add_argument("--budget", type=float, default=600.0, help="seconds before the load stops itself")
    parser.add_argument("--workers", type=int, default=None, help="the server's --workers (default its own)")
    args = parser.parse_args()
    model = at.ObjectModel.load(args.object)
    pose = {"translation": INITIAL.translation.tolist(), "quaternion": INITIAL.quaternion.tolist()}
    spec = {"mesh": args.object, "initial_pose": pose, "prior": {"rotation_sd": 0.3, "translation_sd": 0.02}}
    spec["criterion"] = "dopt"
    latency: dict[str, list[float]] = {"contacts": [], "misses": [], "next-touch": []}
    errors: list[str] = []
    evidence: dict[int, list[tuple[str, dict[str, Any]]]] = {}
    deadline = time.monotonic() + args.budget
    lock = threading.Lock()
    extra = () if args.workers is None else ("--workers", str(args.workers))
    server, url = start_server(*extra)

    def client(k: int) -> None:
        robot = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(k))
        mine: list[tuple[str, dict[str, Any]]] = []
        with httpx.Client(timeout=120) as http:
            base = f"{url}/v1/sessions/{http.post(f'{url}/v1/sessions', json=spec).json()['id']}"
            while len(mine) < args.touches and time.monotonic() < deadline:
                start = time.perf_counter()
                ray = http.get(f"{base}/next-touch")
                asked = time.perf_counter() - start
                route, body = touch_body(robot, ray.json())
                start = time.perf_counter()
                reply = http.post(f"{base}/{route}", json=body)
                with lock:
                    latency["next-touch"].append(asked)
                    latency[route].append(time.perf_counter() - start)
                    if ray.status_code != 200 or reply.status_code != 200:
                        errors.append(f"{ray.status_code} {reply.status_code} {reply.text[:100]}")
                mine.append((route, body))
        evidence[k] = mine

    try:
        threads = [threading.Thread(target=client, args=(k,)) for k in range(args.clients)]
        start = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=max(deadline - time.monotonic(), 1.0))
        wall = time.perf_counter() - start
        meshes = httpx.get(f"{url}/v1/health", timeout=10).json()["meshes"]
    finally:
        server.terminate()
        server.wait(timeout=30)
    requests = sum(len(v) for v in latency.values())
    print(
        f"{args.clients} clients x {args.touches} touches on {args.object}: {requests} requests in "
        f"{wall:.1f} s, {requests / wall:.1f} requests/s, {len(errors)} errors, meshes loaded: {meshes}"
    )
    for route, values in latency.items():
        if values:
            ms = np.array(values) * 1e3
            p50, p99 = np.percentile(ms, [50, 99])
            print(f"  {route:10s} n={len(ms):4d}  p50 {p50:7.1f} ms  p99 {p99:7.1f} ms")

    # Overhead: the same evidence, one request at a time, against the same calls in-process.
    served: list[float] = []
    local: list[float] = []
    server, url = start_server()
    try:
        with httpx.Client(timeout=120) as http:
            base = f"{url}/v1/sessions/{http.post(f'{url}/v1/sessions', json=spec).json()['id']}"
            prior = at.PosePrior(INITIAL, 0.3, 0.02)
            session = at.TouchSession(model, INITIAL, prior=prior, criterion="dopt")
            for route, body in evidence[0]:
                start = time.perf_counter()
                http.post(f"{base}/{route}", json=body)
                served.append(time.perf_counter() - start)
                start = time.perf_counter()
                if route == "misses":
                    session.add_miss(body["origin"], body["direction"])
                else:
                    ray = {"origin": body["origin"], "direction": body["direction"]}
                    session.add_contact(body["point"], body["noise"], **ray)
                local.append(time.perf_counter() - start)
    finally:
        server.terminate()
        server.wait(timeout=30)
    contacts = [i for i, (route, _) in enumerate(evidence[0]) if route == "contacts"]
    p50_served = float(np.median(np.array(served)[contacts])) * 1e3
    p50_local = float(np.median(np.array(local)[contacts])) * 1e3
    print(
        f"one client alone: POST contacts p50 {p50_served:.2f} ms, TouchSession.add_contact p50 "
        f"{p50_local:.2f} ms, ratio {p50_served / p50_local:.2f}"
    )


if __name__ == "__main__":
    main()
