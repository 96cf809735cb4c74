"""The service with a real server (uvicorn in a subprocess on a free loopback port) and a real client."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.sensors import SimulatedSensor
from activetouch.service import pose_with_covariance
from tests.loop import touch_once, touch_until
from tests.server import INITIAL, SPEC, TRUTH, Server

httpx = pytest.importorskip("httpx")

pytestmark = pytest.mark.slow


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    running = Server(tmp_path / "state").start()
    yield running
    running.stop()


def _library() -> at.TouchSession:
    model = at.ObjectModel.load("potato")
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    return at.TouchSession(model, INITIAL, prior=prior, criterion="dopt", seed=3)


def _touch(client: httpx.Client, url: str, sensor: SimulatedSensor) -> dict:
    ray = client.get(f"{url}/next-touch").json()
    contact = sensor.touch(ray["origin"], ray["direction"])
    if contact is None:
        reply = client.post(f"{url}/misses", json={"origin": ray["origin"], "direction": ray["direction"]})
    else:
        body = {
            "point": contact.tolist(),
            "noise": 0.002,
            "origin": ray["origin"],
            "direction": ray["direction"],
        }
        reply = client.post(f"{url}/contacts", json=body)
    assert reply.status_code == 200, reply.text
    return reply.json()


def _library_touch(session: at.TouchSession, sensor: SimulatedSensor) -> None:
    touch_once(session, sensor, 0.002)


def test_the_service_equals_the_library(server: Server) -> None:
    model = at.ObjectModel.load("potato")
    with httpx.Client(timeout=60) as client:
        created = client.post(f"{server.url}/v1/sessions", json=SPEC)
        assert created.status_code == 201
        url = f"{server.url}/v1/sessions/{created.json()['id']}"
        remote_sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(0))
        for _ in range(8):
            reply = _touch(client, url, remote_sensor)
        local, sensor = _library(), SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(0))
        for _ in range(8):
            _library_touch(local, sensor)
        # The service answers the library's own JSON: the same keys and the same numbers.
        assert reply == local.summary()
        assert reply["estimate"]["pose"]["quaternion"] == local.estimate.quaternion.tolist()
        ray = client.get(f"{url}/next-touch").json()
        assert ray["origin"] == local.propose().origin.tolist()
        assert client.get(f"{server.url}/v1/health").json()["sessions"] == 1


def test_the_stop_over_http_is_the_sessions(server: Server) -> None:
    model = at.ObjectModel.load("potato")
    with httpx.Client(timeout=60) as client:
        url = f"{server.url}/v1/sessions/{client.post(f'{server.url}/v1/sessions', json=SPEC).json()['id']}"
        sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(0))
        local, mine = _library(), SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(0))
        for _ in range(8):
            reply = _touch(client, url, sensor)
            _library_touch(local, mine)
            assert reply["stop_at"] == 0.9 and reply["done"] is local.done()
        confidence = local.estimate.confidence
        for asked in (max(confidence - 0.01, 0.01), min(confidence + 0.01, 1.0)):
            at_threshold = client.get(f"{url}/estimate", params={"stop_at": asked}).json()
            assert at_threshold["stop_at"] == asked and at_threshold["done"] is local.done(asked)
        refused = client.get(f"{url}/estimate", params={"stop_at": "1.5"})
        assert refused.status_code == 400 and "(0, 1]" in refused.json()["error"]


def test_a_killed_server_loses_nothing(tmp_path: Path) -> None:
    model = at.ObjectModel.load("potato")
    state = tmp_path / "state"
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(1))
    first = Server(state).start()
    with httpx.Client(timeout=60) as client:
        sid = client.post(f"{first.url}/v1/sessions", json=SPEC).json()["id"]
        for _ in range(12):
            _touch(client, f"{first.url}/v1/sessions/{sid}", sensor)
        before = client.get(f"{first.url}/v1/sessions/{sid}/estimate").json()
        first.kill()  # SIGKILL: no chance to clean up
        second = Server(state).start()
        try:
            url = f"{second.url}/v1/sessions/{sid}"
            assert client.get(f"{url}/estimate").json() == before  # bit for bit
            for _ in range(18):
                reply = _touch(client, url, sensor)
            evidence = client.get(url).json()
        finally:
            second.stop()
    local, local_sensor = _library(), SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(1))
    for _ in range(30):
        _library_touch(local, local_sensor)
    assert len(evidence["events"]) == 30 and evidence["contacts"] == local.contacts.tolist()
    assert reply["estimate"]["pose"]["quaternion"] == local.estimate.quaternion.tolist()


def test_a_truncated_log_line_is_cut_with_a_warning(tmp_path: Path) -> None:
    from activetouch.service import SessionStore

    store = SessionStore(tmp_path)
    sid = store.create(SPEC)
    store.add(sid, "contact", {"point": [0.0, 0.0, 0.1], "noise": 0.002})
    log = tmp_path / f"{sid}.jsonl"
    log.write_text(log.read_text() + '{"contact": {"point": [0.0, 0.0', encoding="utf-8")
    with pytest.warns(UserWarning, match="cut short"):
        again = SessionStore(tmp_path)
    assert len(again.entry(sid).session.contacts) == 1 and log.read_text().endswith("}\n")


@pytest.mark.parametrize(
    ("path", "body", "status", "reason"),
    [
        ("/contacts", b"{not json", 400, "not valid JSON"),
        ("/contacts", b'{"point": [0.0, 0.1]}', 400, "shape (3,)"),
        ("/contacts", b'{"point": [0.0, NaN, 0.1]}', 400, "not a number"),
        ("/contacts", b'{"point": [30.0, 20.0, 10.0]}', 400, "units"),
        ("/contacts", b'{"point": [0.0, 0.0, 0.1], "colour": "red"}', 400, "a contact is"),
        ("/misses", b'{"origin": [0, 0, 1]}', 400, "a miss is"),
        ("/contacts", b'{"point": [0.0, 0.0, 0.1], "pad": "' + b"x" * 1_100_000 + b'"}', 413, "larger than"),
        ("/contacts", b'[{"point": [0.0, 0.0, 0.1]}, {"point": [0.0, 0.1]}]', 400, "contact 2 of 2"),
        ("/contacts", b"[]", 400, "non-empty list"),
    ],
)
def test_bad_input_gets_a_reason_and_changes_nothing(
    server: Server, path: str, body: bytes, status: int, reason: str
) -> None:
    with httpx.Client(timeout=60) as client:
        sid = client.post(f"{server.url}/v1/sessions", json=SPEC).json()["id"]
        url = f"{server.url}/v1/sessions/{sid}"
        before = client.get(url).json()
        reply = client.post(f"{url}{path}", content=body, headers={"content-type": "application/json"})
        assert reply.status_code == status and reason in reply.json()["error"], reply.text
        assert "Traceback" not in reply.text
        assert client.get(url).json() == before
        # Unknown sessions and meshes, and paths outside the data folder.
        assert client.get(f"{server.url}/v1/sessions/nope/estimate").status_code == 404
        for mesh, code in (("no-such-object", 400), ("../../etc/passwd", 400)):
            bad = client.post(f"{server.url}/v1/sessions", json={**SPEC, "mesh": mesh})
            assert bad.status_code == code and bad.json()["error"]
        assert client.get(f"{server.url}/v1/health").status_code == 200  # still serving


def test_the_token_guards_every_route_but_health(tmp_path: Path) -> None:
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    guarded = Server(tmp_path / "state", "--token-file", str(token)).start()
    try:
        with httpx.Client(timeout=60) as client:
            assert client.get(f"{guarded.url}/v1/health").status_code == 200
            assert client.post(f"{guarded.url}/v1/sessions", json=SPEC).status_code == 401
            wrong = {"authorization": "Bearer nope"}
            assert client.post(f"{guarded.url}/v1/sessions", json=SPEC, headers=wrong).status_code == 401
            right = {"authorization": "Bearer s3cret"}
            assert client.post(f"{guarded.url}/v1/sessions", json=SPEC, headers=right).status_code == 201
            assert (
                client.get(f"{guarded.url}/openapi.json", headers=right).json()["info"]["title"]
                == "activetouch"
            )
    finally:
        guarded.stop()
    refused = subprocess.run(
        [sys.executable, "-m", "activetouch", "serve", "--host", "0.0.0.0", "--state-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ},
    )
    assert refused.returncode == 2 and "without a token" in refused.stderr


def test_pose_with_covariance_against_finite_differences(potato: at.ObjectModel) -> None:
    from tests.helpers import touch_randomly as touch_model

    contacts, origins, directions, _ = touch_model(potato, TRUTH, 10, 0.003, seed=2)
    belief = at.estimate_pose(
        potato, at.make_touches(contacts, origins, directions, noise=0.003), at.PosePrior(INITIAL, 0.2, 0.02)
    )
    rot, c = belief.rotation, belief.centroid
    u = belief.translation + rot @ c
    jac = np.empty((6, 6))
    h = 1e-7
    for k in range(6):
        delta = np.zeros(6)
        delta[k] = h
        out = []
        for sign in (1.0, -1.0):
            moved = so3.exp(sign * delta[:3]) @ rot
            t = u + sign * delta[3:] - moved @ c
            out.append(np.concatenate([t, so3.log(moved @ rot.T)]))
        jac[:, k] = (out[0] - out[1]) / (2 * h)
    expected = jac @ belief.covariance @ jac.T
    message = pose_with_covariance(belief)
    np.testing.assert_allclose(np.array(message["covariance"]).reshape(6, 6), expected, rtol=1e-6, atol=1e-18)
    q = message["pose"]["orientation"]
    assert quaternion_from_matrix(rot) @ np.array([q["w"], q["x"], q["y"], q["z"]]) == pytest.approx(1.0)
    assert math.isclose(message["pose"]["position"]["x"], float(belief.translation[0]))


@pytest.mark.parametrize("workers", [None, 1])
def test_concurrent_sessions_all_answer(tmp_path: Path, workers: int | None) -> None:
    """Four clients at once, with the default workers and with one: each request waits its turn
    and every one is answered (none holds a worker while it waits for a session another holds)."""
    import threading

    extra = () if workers is None else ("--workers", str(workers))
    server = Server(tmp_path / "state", *extra).start()
    model = at.ObjectModel.load("potato")
    statuses: list[int] = []

    def client(k: int) -> None:
        robot = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(10 + k))
        with httpx.Client(timeout=120) as client:
            reply = client.post(f"{server.url}/v1/sessions", json=SPEC)
            statuses.append(reply.status_code)
            url = f"{server.url}/v1/sessions/{reply.json()['id']}"
            for _ in range(5):
                _touch(client, url, robot)  # asserts 200 for each
                statuses.append(200)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(4)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=300)
        assert statuses.count(201) == 4 and statuses.count(200) == 20
        health = httpx.get(f"{server.url}/v1/health", timeout=10).json()
    finally:
        server.stop()
    assert health["sessions"] == 4 and health["meshes"] == 1  # the mesh loaded once
    assert health["workers"] == (os.cpu_count() if workers is None else workers)


def _unknown_orientation_spec(mesh: str, model: at.ObjectModel) -> dict:
    """A session from no orientation, the centroid's box about 1 cm off the truth's, mi."""
    centroid = TRUTH.translation + TRUTH.rotation @ model.centroid
    prior = {"orientation": "unknown", "centre": (centroid + 0.01).tolist(), "half_extent": 0.05}
    return {"mesh": mesh, "prior": prior, "criterion": "mi", "seed": 1}


def test_a_session_with_an_unknown_orientation_over_http(server: Server) -> None:
    model = at.ObjectModel.load("potato")
    spec = _unknown_orientation_spec("potato", model)
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(2))
    with httpx.Client(timeout=60) as client:
        created = client.post(f"{server.url}/v1/sessions", json=spec)
        assert created.status_code == 201, created.text
        url = f"{server.url}/v1/sessions/{created.json()['id']}"
        for _ in range(8):
            reply = _touch(client, url, sensor)
        assert 0.0 <= reply["estimate"]["confidence"] <= 1.0 and reply["estimate"]["modes"]
        bad = dict(spec, prior={"rotation_sd": 0.2, "translation_sd": 0.02})
        refused = client.post(f"{server.url}/v1/sessions", json=bad)
        assert refused.status_code == 400 and "initial_pose" in refused.json()["error"]


def test_every_refusal_is_one_error_line_with_one_status(tmp_path: Path) -> None:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    at.ObjectModel.load("potato").mesh.export(meshes / "part.stl")
    plain, with_data = (
        Server(tmp_path / "a").start(),
        Server(tmp_path / "b", "--data-dir", str(meshes)).start(),
    )
    try:
        with httpx.Client(timeout=60) as client:
            for server in (plain, with_data):
                refusals = [
                    (client.get(f"{server.url}/v1/nowhere"), 404, "no route /v1/nowhere"),
                    (client.delete(f"{server.url}/v1/health"), 405, "DELETE is not allowed"),
                    (client.post(f"{server.url}/v1/sessions", json={**SPEC, "colour": 1}), 400, "colour"),
                    (
                        client.post(f"{server.url}/v1/sessions", json={**SPEC, "mesh": "nope.stl"}),
                        400,
                        "nope",
                    ),
                    (
                        client.post(f"{server.url}/v1/sessions", json={**SPEC, "criterion": "x"}),
                        400,
                        "criterion",
                    ),
                    (client.get(f"{server.url}/v1/sessions/{'0' * 32}"), 404, "no session"),
                ]
                for reply, status, words in refusals:
                    assert reply.status_code == status and list(reply.json()) == ["error"], reply.text
                    assert words in reply.json()["error"] and "\n" not in reply.json()["error"]
            # Only the server with the data folder has the file; the other names what it knows.
            spec = {**SPEC, "mesh": "part.stl"}
            assert client.post(f"{with_data.url}/v1/sessions", json=spec).status_code == 201
            assert client.post(f"{plain.url}/v1/sessions", json=spec).status_code == 400
    finally:
        plain.stop()
        with_data.stop()


def test_a_body_that_arrives_too_slowly_gets_408_and_its_connection_closes(tmp_path: Path) -> None:
    server = Server(tmp_path / "state", "--read-timeout", "1").start()
    try:
        with socket.create_connection(("127.0.0.1", server.port), timeout=20) as sock:
            head = (
                "POST /v1/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                "Content-Length: 200\r\n\r\n"
            )
            sock.sendall(head.encode() + b'{"mesh": ')  # and nothing more
            start = time.monotonic()
            received = b""
            while time.monotonic() - start < 20:
                chunk = sock.recv(4096)
                if not chunk:  # the server closed the connection
                    break
                received += chunk
            waited = time.monotonic() - start
        assert received.startswith(b"HTTP/1.1 408") and b'"error"' in received, received
        assert waited < 15  # not the 40 s a partial body used to hold its connection
        assert httpx.get(f"{server.url}/v1/health", timeout=10).status_code == 200
    finally:
        server.stop()


def test_the_session_cap_and_idle_sessions_that_reopen_from_their_logs(tmp_path: Path) -> None:
    from activetouch.service import ServiceError, ServiceLimits, SessionStore

    store = SessionStore(tmp_path, limits=ServiceLimits(max_sessions=2, idle_timeout_s=60.0))
    first, second = store.create(SPEC), store.create(SPEC)
    store.add(first, "contact", {"point": TRUTH.translation.tolist(), "noise": 0.002})
    with pytest.raises(ServiceError, match="cap") as refused:
        store.create(SPEC)
    assert refused.value.status == 503 and len(store) == 2
    before = store.entry(first).session.to_dict()
    # An hour later nobody has asked: both leave memory, their logs stay.
    assert sorted(store.expire(now=time.monotonic() + 120.0)) == sorted([first, second])
    assert len(store) == 0 and store.on_disk == 2
    # The next request naming one reopens it from its log, with the same evidence.
    assert store.entry(first).session.to_dict() == before and len(store) == 1
    third = store.create(SPEC)  # room again
    assert len(store) == 2 and third not in (first, second)
    with pytest.raises(ServiceError, match="cap"):
        store.entry(second)  # reopening counts against the cap too
    # A restarted server holds the most recent sessions, up to its cap.
    assert len(SessionStore(tmp_path, limits=ServiceLimits(max_sessions=2))) == 2
    with pytest.raises(at.InputError, match="--max-sessions"):
        ServiceLimits(max_sessions=0)
    with pytest.raises(at.InputError, match="--workers must be a positive integer; received 0"):
        ServiceLimits(workers=0)


def test_serve_prints_one_line_with_its_url_when_ready(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "activetouch", "serve", "--port", "0", "--state-dir", str(tmp_path)]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert process.stdout is not None
        line = process.stdout.readline()  # blocks until the server says it listens
        assert line.startswith("activetouch serve: listening on http://127.0.0.1:"), line
        url = line.split()[4]
        assert httpx.get(f"{url}/v1/health", timeout=10).json()["status"] == "ok"
    finally:
        process.terminate()
        process.wait(timeout=30)


def test_a_batch_of_contacts_is_one_update_and_survives_a_restart(tmp_path: Path) -> None:
    from activetouch.service import SessionStore

    model = at.ObjectModel.load("potato")
    local = _library()
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(4))
    touch_until(local, sensor, 10, 0.002)
    rays = np.array(local.to_dict()["rays"])
    batch = [
        {"point": p.tolist(), "noise": 0.002, "origin": r[:3].tolist(), "direction": r[3:].tolist()}
        for p, r in zip(local.contacts, rays, strict=True)
    ]
    store = SessionStore(tmp_path)
    sid = store.create(SPEC)
    reply = store.add(sid, "contact", batch)
    assert reply["contacts"] == 10 and store.entry(sid).session.to_dict()["updates"] == [10]
    # The library's batch is the service's batch.
    expected = _library()
    expected.add_contacts(local.contacts, 0.002, origins=rays[:, :3], directions=rays[:, 3:])
    assert reply == expected.summary()
    # Its log line is one batch: a restarted server replays it as one update.
    assert len((tmp_path / f"{sid}.jsonl").read_text().splitlines()) == 2
    assert SessionStore(tmp_path).entry(sid).session.summary() == reply


def test_contacts_with_normals_and_a_ball_over_the_store(tmp_path: Path) -> None:
    """A ball's centres with their normals, one by one and as a batch: the library's numbers."""
    from activetouch.service import ServiceError, SessionStore

    model = at.ObjectModel.load("potato")
    spec = {**SPEC, "probe_radius": 0.004}
    truth_sensor = SimulatedSensor(
        model, TRUTH, 0.002, np.random.default_rng(5), probe_radius=0.004, normal_noise=0.1
    )
    local = at.TouchSession.from_spec(at.SessionSpec.from_dict(spec), model)
    store = SessionStore(tmp_path)
    sid = store.create(spec)
    batch = []
    while len(batch) < 8:
        ray = local.propose()
        contact = truth_sensor.touch(ray.origin, ray.direction)
        if contact is None:  # a miss is evidence too, and moves the next proposal on
            local.add_miss(ray.origin, ray.direction)
            store.add(sid, "miss", {"origin": ray.origin.tolist(), "direction": ray.direction.tolist()})
            continue
        item = {
            "point": contact.tolist(),
            "noise": 0.002,
            "origin": ray.origin.tolist(),
            "direction": ray.direction.tolist(),
            "normal": truth_sensor.last_normal.tolist(),
            "normal_noise": 0.1,
        }
        if len(batch) % 3 == 2:
            del item["normal"], item["normal_noise"]  # some contacts come without one
        local.add_contact(
            contact,
            0.002,
            origin=ray.origin,
            direction=ray.direction,
            normal=item.get("normal"),
            normal_noise=item.get("normal_noise"),
        )
        reply = store.add(sid, "contact", item)
        batch.append(item)
    assert reply == local.summary()
    # The same contacts as one batch: the library's batch, normals missing where they are.
    expected = at.TouchSession.from_spec(at.SessionSpec.from_dict(spec), model)
    expected.add_contacts(
        [c["point"] for c in batch],
        0.002,
        origins=[c["origin"] for c in batch],
        directions=[c["direction"] for c in batch],
        normals=[c.get("normal", [np.nan] * 3) for c in batch],
        normal_noise=[c.get("normal_noise", np.nan) for c in batch],
    )
    assert store.add(store.create(spec), "contact", batch) == expected.summary()
    bad = {**batch[0], "normal": (-np.array(batch[0]["normal"])).tolist()}
    with pytest.raises((ServiceError, at.InputError), match="towards the probe"):
        store.add(sid, "contact", bad)
    assert store.entry(sid).session.summary() == reply  # the refused contact left nothing behind


def test_a_retraction_is_an_event_that_survives_a_kill(tmp_path: Path) -> None:
    """A planted bad contact taken back over HTTP: the session without it, across SIGKILL and restart."""
    model = at.ObjectModel.load("potato")
    state = tmp_path / "state"
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(6))
    first = Server(state).start()
    with httpx.Client(timeout=60) as client:
        sid = client.post(f"{first.url}/v1/sessions", json=SPEC).json()["id"]
        url = f"{first.url}/v1/sessions/{sid}"
        for _ in range(5):
            _touch(client, url, sensor)
        ray = client.get(f"{url}/next-touch").json()
        early = (np.array(ray["origin"]) + 0.1 * np.array(ray["direction"])).tolist()
        bad = {"point": early, "noise": 0.002, "origin": ray["origin"], "direction": ray["direction"]}
        assert client.post(f"{url}/contacts", json=bad).status_code == 200
        for _ in range(5):
            _touch(client, url, sensor)
        index = next(k for k, c in enumerate(client.get(url).json()["contacts"]) if c == early)
        refused = client.delete(f"{url}/contacts/99")
        assert refused.status_code == 400 and "no contact 99 to retract" in refused.json()["error"]
        assert client.delete(f"{url}/contacts/x").status_code == 400
        reply = client.delete(f"{url}/contacts/{index}")
        assert reply.status_code == 200, reply.text
        evidence = client.get(url).json()
        first.kill()  # SIGKILL: the retraction is already on disk
        second = Server(state).start()
        try:
            assert client.get(f"{second.url}/v1/sessions/{sid}/estimate").json() == reply.json()
        finally:
            second.stop()
    assert early not in evidence["contacts"] and len(evidence["contacts"]) == reply.json()["contacts"]
    # The library's session that never had it: the same events, one by one.
    local, rays = _library(), iter(np.array(_log_rays(state / f"{sid}.jsonl", early)))
    c = m = 0
    for event in evidence["events"]:
        if event == "c":
            r = next(rays)
            local.add_contact(evidence["contacts"][c], 0.002, origin=r[:3], direction=r[3:])
            c += 1
        else:
            miss = evidence["misses"][m]
            local.add_miss(miss[:3], miss[3:])
            m += 1
    assert reply.json() == local.summary()


def _log_rays(log: Path, early: list[float]) -> list[list[float]]:
    """The rays of a service log's contacts, in order, leaving out the one at ``early``."""
    import json

    rows = []
    for line in log.read_text().splitlines():
        event = json.loads(line)
        if "contact" in event and event["contact"]["point"] != early:
            rows.append([*event["contact"]["origin"], *event["contact"]["direction"]])
    return rows


def test_a_session_on_a_table_over_the_store_reports_false_contacts(tmp_path: Path) -> None:
    """The resting prior in the service's body; a planted false contact named in the estimate."""
    from activetouch.service import SessionStore

    model = at.ObjectModel.load("potato")
    table = at.SupportPlane([0.0, 0.0, 1.0], 0.0)
    spec = {
        "mesh": "potato",
        "prior": {
            "orientation": "resting",
            "plane": table.to_dict(),
            "centre": [0, 0, 0],
            "half_extent": 0.05,
        },
        "seed": 2,
    }
    stable = at.objects.stable_poses(model)
    truth = at.Pose.from_matrix(
        np.block(
            [
                [
                    stable.rotations[0],
                    (np.array([0.01, -0.02, stable.heights[0]]) - stable.rotations[0] @ model.centroid)[
                        :, None
                    ],
                ],
                [np.zeros(3), 1.0],
            ]
        )
    )
    sensor = SimulatedSensor(model, truth, 0.001, np.random.default_rng(3), support_plane=table)
    store = SessionStore(tmp_path)
    sid = store.create(spec)
    local = at.TouchSession.from_spec(at.SessionSpec.from_dict(spec), model)
    for k in range(12):
        ray = local.propose()
        contact = sensor.touch(ray.origin, ray.direction)
        if k == 8 and contact is not None:
            contact = ray.origin + 0.5 * (contact - ray.origin)  # stopped half way: false
        if contact is None or sensor.last_table:
            body = {"origin": ray.origin.tolist(), "direction": ray.direction.tolist()}
            local.add_miss(ray.origin, ray.direction)
            reply = store.add(sid, "miss", body)
            continue
        body = {
            "point": contact.tolist(),
            "noise": 0.001,
            "origin": ray.origin.tolist(),
            "direction": ray.direction.tolist(),
        }
        local.add_contact(contact, 0.001, origin=ray.origin, direction=ray.direction)
        reply = store.add(sid, "contact", body)
    assert reply == local.summary()
    outliers = reply["estimate"]["outliers"]
    assert len(outliers["probabilities"]) == reply["contacts"] and len(outliers["likely"]) == 1
    assert reply["estimate"]["confident"]


def test_a_library_session_over_http_equals_the_library(server: Server) -> None:
    model = at.ObjectModel.load("potato")
    spec = {**SPEC, "mesh": ["potato", "crystal"], "criterion": "mi"}
    with httpx.Client(timeout=120) as client:
        created = client.post(f"{server.url}/v1/sessions", json=spec)
        assert created.status_code == 201, created.text
        url = f"{server.url}/v1/sessions/{created.json()['id']}"
        remote = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(0))
        for _ in range(6):
            reply = _touch(client, url, remote)
        ray = client.get(f"{url}/next-touch").json()
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    local = at.LibrarySession(
        [model, at.ObjectModel.load("crystal")], INITIAL, prior=prior, criterion="mi", seed=3
    )
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(0))
    for _ in range(6):
        touch_once(local, sensor, 0.002)
    assert reply == local.summary()
    assert reply["estimate"]["object"] == "potato" and reply["estimate"]["probability"] > 0.5
    assert ray["origin"] == local.propose().origin.tolist()


def test_a_symmetric_part_over_http_carries_its_group(server: Server) -> None:
    model = at.ObjectModel.load("cylinder")
    spec = {**_unknown_orientation_spec("cylinder", model), "symmetry": "cylinder:z"}
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(2))
    with httpx.Client(timeout=60) as client:
        created = client.post(f"{server.url}/v1/sessions", json=spec)
        assert created.status_code == 201, created.text
        url = f"{server.url}/v1/sessions/{created.json()['id']}"
        for _ in range(8):
            reply = _touch(client, url, sensor)
        group = reply["estimate"]["symmetry"]
        assert group["label"] == "revolution and a half turn" and group["source"] == "declared"
        assert len(reply["estimate"]["free_axes"]) == 1
        refused = client.post(f"{server.url}/v1/sessions", json=dict(spec, symmetry="spiral:z"))
        assert refused.status_code == 400 and "unknown symmetry" in refused.json()["error"]


def test_units_far_off_are_refused_over_http(server: Server) -> None:
    with httpx.Client(timeout=60) as client:
        for bad, words in (
            ({**SPEC, "default_noise": 3}, "default_noise is a standard deviation in metres"),
            ({**SPEC, "prior": {"rotation_sd": 0.2, "translation_sd": 20}}, "translation_sd is in metres"),
        ):
            refused = client.post(f"{server.url}/v1/sessions", json=bad)
            assert refused.status_code == 400 and words in refused.json()["error"], refused.text
        url = f"{server.url}/v1/sessions/{client.post(f'{server.url}/v1/sessions', json=SPEC).json()['id']}"
        point = TRUTH.apply(at.ObjectModel.load("potato").surface_points[:1])[0].tolist()
        refused = client.post(f"{url}/contacts", json={"point": point, "noise": 2})
        assert refused.status_code == 400 and "millimetres? 2 mm is 0.002" in refused.json()["error"]
        for bad, words in ((["0.3", *point[1:]], "the str '0.3'"), ([None, *point[1:]], "holds null")):
            refused = client.post(f"{url}/contacts", json={"point": bad})
            assert refused.status_code == 400 and words in refused.json()["error"], refused.text
        assert client.get(f"{url}/estimate").json()["contacts"] == 0


def test_an_unknown_mesh_is_named_before_any_other_field(server: Server) -> None:
    with httpx.Client(timeout=60) as client:
        for mesh, words in (
            ("nosuch.stl", "unknown mesh 'nosuch.stl'"),
            ("../token", "unknown mesh '../token'"),
            ("/etc/passwd", "unknown mesh '/etc/passwd'"),
            (["potato", "nosuch.stl"], "unknown mesh 'nosuch.stl'"),
        ):
            # No initial pose either: the mesh is what the user must fix first.
            refused = client.post(f"{server.url}/v1/sessions", json={"mesh": mesh})
            assert refused.status_code == 400 and words in refused.json()["error"], refused.text
        refused = client.post(f"{server.url}/v1/sessions", json={"mesh": "potato"})
        assert refused.status_code == 400 and "initial_pose is needed" in refused.json()["error"]


def test_a_warning_reaches_the_client_in_the_reply(server: Server) -> None:
    model = at.ObjectModel.load("potato")
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(4))
    with httpx.Client(timeout=60) as client:
        url = f"{server.url}/v1/sessions/{client.post(f'{server.url}/v1/sessions', json=SPEC).json()['id']}"
        replies: list[dict] = []
        for _ in range(40):
            if len(replies) == 6:
                break
            ray = client.get(f"{url}/next-touch").json()
            contact = sensor.touch(ray["origin"], ray["direction"])
            if contact is None:
                client.post(f"{url}/misses", json={"origin": ray["origin"], "direction": ray["direction"]})
            else:  # the point alone, no ray: scored point-to-plane, and said so
                replies.append(client.post(f"{url}/contacts", json={"point": contact.tolist()}).json())
        assert len(replies) == 6 and replies[-1]["estimate"] is not None
        said = [w for r in replies for w in r.get("warnings", [])]
        assert len(said) == 1 and said[0].startswith(
            "RayFallbackWarning: 3 of the first 3 contacts came without their ray"
        )
        assert "warnings" not in replies[-1]  # said once, where it happened


def test_a_warning_at_creation_reaches_the_client(tmp_path: Path) -> None:
    import trimesh

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=(12.0, 8.0, 4.0)).export(meshes / "big.stl")  # in cm, read as m
    server = Server(tmp_path / "state", "--data-dir", str(meshes)).start()
    try:
        with httpx.Client(timeout=60) as client:
            created = client.post(f"{server.url}/v1/sessions", json={**SPEC, "mesh": "big.stl"})
            assert created.status_code == 201, created.text
            said = created.json()["warnings"]
            assert len(said) == 1 and said[0].startswith("UnitsWarning: mesh 'big' has a longest side of 12")
            # The model is shared: a second session on it is told too, one on another mesh is not.
            second = client.post(f"{server.url}/v1/sessions", json={**SPEC, "mesh": "big.stl"})
            assert second.json()["warnings"] == said
            again = client.post(f"{server.url}/v1/sessions", json=SPEC)
            assert "warnings" not in again.json()
    finally:
        server.stop()
