"""Touch sessions and the robot-facing command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.cli import main
from activetouch.files import read_contacts, read_pose
from activetouch.geometry.quaternion import quaternion_from_rotation, rotation_from_quaternion
from activetouch.report.metrics import rotation_error_deg
from activetouch.sensors import SimulatedSensor
from activetouch.session import TouchSession
from tests.loop import touch_until


def _scene(seed: int = 3) -> tuple[at.Pose, at.Pose]:
    truth = at.Pose(quaternion_from_rotation(Rotation.random(random_state=seed)), np.array([0.3, -0.1, 0.05]))
    error = Rotation.from_rotvec(np.radians(12) * np.array([0.0, 0.6, 0.8]))
    initial = at.Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(truth.quaternion)),
        truth.translation + np.array([0.01, 0.005, -0.01]),
    )
    return truth, initial


def _write_pose(path: Path, pose: at.Pose) -> Path:
    path.write_text(
        json.dumps({"translation": pose.translation.tolist(), "quaternion": pose.quaternion.tolist()})
    )
    return path


def _write_contacts(path: Path, contacts: np.ndarray) -> Path:
    np.savetxt(path, contacts, delimiter=",", header="x,y,z", comments="", fmt="%.17g")
    return path


def test_session_round_trip(potato: at.ObjectModel, tmp_path: Path) -> None:
    truth, initial = _scene()
    sensor = SimulatedSensor(potato, truth, 0.001, np.random.default_rng(0))
    session = TouchSession(
        potato, initial, criterion="kl", n_candidates=50, seed=9, source={"mesh": "potato"}
    )
    assert session.estimator == "hypotheses"
    while len(session.contacts) < 7:
        proposal = session.propose()
        contact = sensor.touch(proposal.origin, proposal.direction)
        if contact is None:
            session.add_miss(proposal.origin, proposal.direction)
        elif len(session.contacts) == 4:
            with pytest.warns(at.RayFallbackWarning, match="without their ray"):
                session.add_contact(contact, noise=0.001)  # one contact without its ray
            session.add_miss(
                truth.translation + np.array([0.5, 0, 0]), [1.0, 0, 0]
            )  # a ray away from the object
        else:
            noise = 0.001 if len(session.contacts) % 2 else None
            session.add_contact(contact, noise=noise, origin=proposal.origin, direction=proposal.direction)

    path = session.save(tmp_path / "session.json")
    with pytest.warns(at.RayFallbackWarning, match="without their ray"):  # the replay says it again
        again = TouchSession.load(path)
        assert again.estimate is not None and session.estimate is not None
    assert np.array_equal(again.estimate.quaternion, session.estimate.quaternion)
    assert np.array_equal(again.estimate.covariance, session.estimate.covariance)
    a, b = session.propose(), again.propose()
    assert np.array_equal(a.origin, b.origin) and a.score == b.score
    assert np.array_equal(again.noise, session.noise)
    assert again.misses == session.misses


def test_per_contact_noise_changes_the_weighting(potato: at.ObjectModel) -> None:
    truth, initial = _scene(5)
    rng = np.random.default_rng(1)
    local = potato.surface_points[rng.choice(len(potato.surface_points), 12, replace=False)]
    contacts = truth.apply(local)
    contacts[::3] += rng.normal(scale=0.01, size=(4, 3))  # four bad contacts
    sigma = np.where(np.arange(12) % 3 == 0, 0.01, 0.0005)
    plain = at.register_to_model(potato, contacts, initial)
    weighted = at.register_to_model(potato, contacts, initial, noise=sigma)
    assert rotation_error_deg(weighted.pose, truth) < rotation_error_deg(plain.pose, truth)
    with pytest.raises(at.InputError, match="one value per contact"):
        at.register_to_model(potato, contacts, initial, noise=sigma[:3])


def test_session_rejects_far_contacts(potato: at.ObjectModel) -> None:
    session = TouchSession(potato, at.Pose.identity())
    with pytest.raises(at.InputError, match="check the units"):
        session.add_contact([30.0, 40.0, 10.0])
    assert len(session.contacts) == 0


def test_file_round_trips(tmp_path: Path) -> None:
    pose = at.Pose(np.array([0.5, 0.5, -0.5, 0.5]), np.array([0.1, 0.2, 0.3]))
    assert np.allclose(read_pose(_write_pose(tmp_path / "p.json", pose)).matrix, pose.matrix)
    (tmp_path / "m.json").write_text(json.dumps({"matrix": pose.matrix.tolist()}))
    assert np.allclose(read_pose(tmp_path / "m.json").matrix, pose.matrix)
    points = np.random.default_rng(0).normal(size=(5, 3))
    read, noise = read_contacts(_write_contacts(tmp_path / "c.csv", points))
    assert np.array_equal(read, points) and noise is None
    (tmp_path / "u.csv").write_text("x,y,z,units,noise\n1,2,3,mm,0.5\n0.1,0.2,0.3,m,0.001\n")
    read, noise = read_contacts(tmp_path / "u.csv")
    assert np.allclose(read, [[0.001, 0.002, 0.003], [0.1, 0.2, 0.3]]) and np.allclose(noise, [0.0005, 0.001])
    (tmp_path / "c.json").write_text(json.dumps({"units": "cm", "contacts": [[1, 2, 3]] * 3}))
    assert np.allclose(read_contacts(tmp_path / "c.json")[0], [[0.01, 0.02, 0.03]] * 3)


@pytest.mark.slow
def test_scripted_robot_loop_through_the_cli(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth, initial = _scene()
    pose_file = _write_pose(tmp_path / "initial.json", initial)
    sensor = SimulatedSensor(potato, truth, 0.001, np.random.default_rng(4))
    contacts: list[np.ndarray] = []
    errors = []
    common = ["--mesh", "potato", "--initial-pose", str(pose_file), "--json"]
    for step in range(40):
        if len(contacts) >= 14:
            break
        contacts_file = tmp_path / "contacts.csv"
        if contacts:
            _write_contacts(contacts_file, np.array(contacts))
        else:
            contacts_file.write_text("x,y,z\n")
        args = [
            "next-touch",
            *common,
            "--contacts",
            str(contacts_file),
            "--seed",
            str(step),
            "--candidates",
            "60",
        ]
        if not contacts:
            # An empty file cannot be read as contacts: start from one random touch.
            ray = at.RandomTouch(potato, 1).candidates(initial, np.random.default_rng(step))
            origin, direction = ray.origins[0], ray.directions[0]
        else:
            assert main(args) == 0
            reply = json.loads(capsys.readouterr().out)
            touch = reply["proposal"]
            origin, direction = np.array(touch["origin"]), np.array(touch["direction"])
            if reply["estimate"] is not None:
                estimate = read_pose_dict(reply["estimate"]["pose"])
                errors.append(rotation_error_deg(estimate, truth))
        contact = sensor.touch(origin, direction)
        if contact is not None:
            contacts.append(contact)
    _write_contacts(tmp_path / "contacts.csv", np.array(contacts))
    assert main(["estimate", *common, "--contacts", str(tmp_path / "contacts.csv")]) == 0
    final = json.loads(capsys.readouterr().out)
    final_error = rotation_error_deg(read_pose_dict(final["estimate"]["pose"]), truth)
    assert len(errors) > 5
    assert final_error < 0.5 * errors[0], (errors, final_error)


def read_pose_dict(data: dict[str, list[float]]) -> at.Pose:
    return at.Pose(np.array(data["quaternion"]), np.array(data["translation"]))


def test_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth, initial = _scene()
    pose_file = _write_pose(tmp_path / "initial.json", initial)
    model = at.ObjectModel.load("potato")
    contacts = truth.apply(model.surface_points[:5])
    contacts_file = _write_contacts(tmp_path / "c.csv", contacts)
    png = tmp_path / "scene.png"
    args = [
        "next-touch",
        "--mesh",
        "potato",
        "--contacts",
        str(contacts_file),
        "--initial-pose",
        str(pose_file),
    ]
    assert main([*args, "--plot", str(png)]) == 0
    assert png.stat().st_size > 20_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "next touch" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        (lambda d: (d / "c.csv").write_text("a,b,c\n1,2,3\n"), "must name columns x, y and z"),
        (lambda d: (d / "c.csv").write_text("x,y,z\n1,2\n"), "line 2: 2 fields"),
        (lambda d: (d / "c.csv").write_text("x,y,z\n1,nan,3\n0,0,0\n1,1,1\n"), "NaN or infinite"),
        (lambda d: (d / "c.csv").write_text("x,y,z\n1,abc,3\n"), "not a number"),
        (lambda d: (d / "c.csv").write_text("x,y,z\n0.01,0,0\n0,0.01,0\n"), "too few usable contacts"),
        (lambda d: (d / "c.csv").write_text("x,y,z,units\n1,2,3,inch\n"), "unknown unit 'inch'"),
        (lambda d: (d / "p.json").write_text("{not json"), "not valid JSON"),
        (lambda d: (d / "p.json").write_text('{"quaternion": [0, 0, 0, 0]}'), "non-zero"),
        (lambda d: (d / "p.json").write_text('{"matrix": [[1, 0], [0, 1]]}'), "shape (4, 4)"),
        (lambda d: (d / "c.csv").unlink(), "no such file"),
        (lambda d: (d / "c.csv").write_text("x,y,z\n30,40,10\n31,40,10\n30,41,10\n"), "check the units"),
    ],
)
def test_bad_robot_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], setup: object, message: str
) -> None:
    _write_pose(tmp_path / "p.json", at.Pose.identity())
    model = at.ObjectModel.load("potato")
    _write_contacts(tmp_path / "c.csv", model.surface_points[:5])
    setup(tmp_path)  # type: ignore[operator]
    args = [
        "--mesh",
        "potato",
        "--contacts",
        str(tmp_path / "c.csv"),
        "--initial-pose",
        str(tmp_path / "p.json"),
    ]
    assert main(["estimate", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_unknown_criterion_and_mesh(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _write_pose(tmp_path / "p.json", at.Pose.identity())
    _write_contacts(tmp_path / "c.csv", at.ObjectModel.load("potato").surface_points[:5])
    base = ["--contacts", str(tmp_path / "c.csv"), "--initial-pose", str(tmp_path / "p.json")]
    assert main(["next-touch", "--mesh", "potato", *base, "--criterion", "entropy"]) == 2
    assert "unknown criterion 'entropy'" in capsys.readouterr().err
    (tmp_path / "broken.stl").write_bytes(b"solid nothing")
    assert main(["estimate", "--mesh", str(tmp_path / "broken.stl"), *base]) == 2
    assert "broken.stl" in capsys.readouterr().err


def _ray_files(tmp_path: Path, model: at.ObjectModel) -> tuple[Path, Path, at.Pose]:
    """Contacts with their rays (one without) and one missed ray, from a simulated robot."""
    truth = at.Pose(
        quaternion_from_rotation(Rotation.from_rotvec([0.2, -0.1, 0.3])), np.array([0.3, 0.0, 0.1])
    )
    sensor = SimulatedSensor(model, truth, 0.001, np.random.default_rng(3))
    planner = at.RandomTouch(model, 1)
    rng = np.random.default_rng(4)
    lines = ["x,y,z,ox,oy,oz,dx,dy,dz"]
    while len(lines) < 9:
        ray = planner.candidates(truth, rng)
        o, d = ray.origins[0], ray.directions[0]
        c = sensor.touch(o, d)
        if c is not None:
            cells = [*c, *o, *d] if len(lines) != 4 else [*c, "", "", "", "", "", ""]
            lines.append(",".join(str(v) for v in cells))
    (tmp_path / "c.csv").write_text("\n".join(lines) + "\n")
    x, y, z = truth.translation
    (tmp_path / "m.csv").write_text(f"ox,oy,oz,dx,dy,dz\n{x + 0.5},{y},{z},1,0,0\n")
    _write_pose(tmp_path / "p.json", truth)
    return tmp_path / "c.csv", tmp_path / "m.csv", truth


def test_cli_estimate_with_rays_and_misses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = at.ObjectModel.load("potato")
    contacts, misses, truth = _ray_files(tmp_path, model)
    base = ["--mesh", "potato", "--contacts", str(contacts), "--initial-pose", str(tmp_path / "p.json")]
    assert main(["estimate", *base, "--misses", str(misses), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    estimate = out["estimate"]
    assert estimate["estimator"] == "hypotheses" and out["misses"] == 1 and out["contacts"] == 8
    assert np.array(estimate["covariance"]).shape == (6, 6) and isinstance(estimate["ambiguous"], bool)
    assert len(estimate["hypotheses"]["scores"]) >= 1
    assert "1 of 8 contacts" in captured.err and "point-to-plane" in captured.err
    pose = at.Pose.from_dict(estimate["pose"])
    assert rotation_error_deg(pose, truth) < 3
    assert out["stop_at"] == 0.9 and out["done"] is (estimate["confidence"] >= 0.9)
    # Asked at a threshold just above and just below the confidence, it says so.
    for offset in (-0.01, 0.01):
        stop = min(max(estimate["confidence"] + offset, 0.01), 1.0)
        code = main(["estimate", *base, "--misses", str(misses), "--stop-at", str(stop), "--json"])
        asked = json.loads(capsys.readouterr().out)
        assert code == 0 and asked["stop_at"] == stop
        assert asked["done"] is (asked["estimate"]["confidence"] >= stop)
    assert main(["estimate", *base, "--stop-at", "90"]) == 2
    assert "--stop-at must be a confidence in (0, 1]" in capsys.readouterr().err
    assert main(["estimate", *base, "--estimator", "tiqf", "--json"]) == 0
    tiqf = json.loads(capsys.readouterr().out)["estimate"]
    assert np.array(tiqf["quaternion_covariance"]).shape == (4, 4) and len(tiqf["rotation_sd"]) == 3
    assert main(["next-touch", *base, "--misses", str(misses), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["proposal"]["direction"]) == 3
    assert main(["next-touch", *base, "--criterion", "kl", "--json"]) == 0
    proposal = json.loads(capsys.readouterr().out)["proposal"]
    assert 0.0 <= proposal["hit_probability"] <= 1.0 and proposal["criterion"] == "kl"
    assert proposal["score"] > 0


@pytest.mark.parametrize(
    ("change", "extra", "message"),
    [
        (lambda t: t.replace(",1,0,0\n", ",2,0,0\n"), ["--misses", "m.csv"], "unit vector"),
        (lambda t: t, ["--prior-rotation-deg", "0"], "--prior-rotation-deg"),
        (lambda t: t, ["--prior-translation-m", "-1"], "--prior-translation-m"),
        (lambda t: t.replace("ox,oy", "ox,oq"), ["--misses", "m.csv"], "must name columns"),
    ],
)
def test_cli_bad_ray_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: object, extra: list[str], message: str
) -> None:
    model = at.ObjectModel.load("potato")
    contacts, misses, _ = _ray_files(tmp_path, model)
    misses.write_text(change(misses.read_text()))  # type: ignore[operator]
    args = ["--mesh", "potato", "--contacts", str(contacts), "--initial-pose", str(tmp_path / "p.json")]
    extra = [str(tmp_path / e) if e.endswith(".csv") else e for e in extra]
    assert main(["estimate", *args, *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_cli_contact_off_its_ray(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = at.ObjectModel.load("potato")
    contacts, _, _ = _ray_files(tmp_path, model)
    lines = contacts.read_text().splitlines()
    cells = lines[1].split(",")
    cells[3] = str(float(cells[3]) + 0.05)  # move the origin 5 cm sideways
    lines[1] = ",".join(cells)
    contacts.write_text("\n".join(lines) + "\n")
    args = ["--mesh", "potato", "--contacts", str(contacts), "--initial-pose", str(tmp_path / "p.json")]
    assert main(["estimate", *args]) == 2
    err = capsys.readouterr().err
    assert "from its ray" in err and len(err.strip().splitlines()) == 1, err


def test_promises_kept_for_bad_files_and_values(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = at.ObjectModel.load("potato")
    _write_pose(tmp_path / "p.json", at.Pose.identity())
    _write_contacts(tmp_path / "c.csv", model.surface_points[:5] * 1e200)
    base = [
        "--mesh",
        "potato",
        "--contacts",
        str(tmp_path / "c.csv"),
        "--initial-pose",
        str(tmp_path / "p.json"),
    ]
    for extra in ([], ["--no-unit-check"]):
        assert main(["estimate", *base, *extra]) == 2
        err = capsys.readouterr().err
        assert "beyond any workspace" in err and len(err.strip().splitlines()) == 1, err
    _write_contacts(tmp_path / "c.csv", model.surface_points[:5])
    assert main(["estimate", *base, "--plot", str(tmp_path)]) == 2
    assert "names a folder" in capsys.readouterr().err
    assert main(["estimate", *base, "--plot", str(tmp_path / "missing" / "a.png")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "afile").write_text("x")
    for argv, message in (
        (["reproduce", "--out", str(tmp_path / "afile"), "--runs", "1"], "names a file"),
        (["reproduce", "--out", str(tmp_path / "r"), "--workers", "0"], "--workers must be a positive"),
        (["reproduce", "--out", str(tmp_path / "r"), "--workers", "-3"], "--workers must be a positive"),
        (["bench", "--repetitions", "0"], "--repetitions must be at least 1"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    with pytest.raises(at.InputError, match="seed must be a non-negative integer"):
        TouchSession(model, at.Pose.identity(), seed="abc")  # type: ignore[arg-type]
    session = TouchSession(model, at.Pose.identity())
    with pytest.raises(at.InputError, match="it is a folder"):
        session.save(tmp_path)
    assert not list(tmp_path.glob("*.tmp"))


def test_resume_with_a_damaged_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    out.mkdir()
    (out / "results.csv").write_text("x\n")
    for text in ("{not json", '{"versions": {}}', '{"config": 3}'):
        (out / "config.json").write_text(text)
        argv = [
            "reproduce",
            "--object",
            "potato",
            "--out",
            str(out),
            "--resume",
            "--runs",
            "1",
            "--workers",
            "1",
        ]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "config.json is damaged" in err and len(err.strip().splitlines()) == 1, err


def test_units_both_ways(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    potato = at.ObjectModel.load("potato")
    with pytest.warns(at.UnitsWarning, match="scale_to"):
        at.ObjectModel(potato.vertices * 1000, potato.faces, name="potato-mm")
    with pytest.warns(at.UnitsWarning, match="implausible"):
        at.ObjectModel(potato.vertices / 1000, potato.faces, name="potato-km")
    mesh = tmp_path / "potato_mm.stl"
    potato.mesh.copy().apply_scale(1000).export(mesh)
    _write_pose(tmp_path / "p.json", at.Pose.identity())
    _write_contacts(tmp_path / "c.csv", potato.surface_points[:6])  # metres
    base = ["--contacts", str(tmp_path / "c.csv"), "--initial-pose", str(tmp_path / "p.json")]
    assert main(["estimate", "--mesh", str(mesh), *base]) == 2
    err = capsys.readouterr().err
    assert "mesh in millimetres against contacts in metres" in err
    assert "warning:" in err and "scale_to" in err and "Traceback" not in err
    assert len([line for line in err.splitlines() if "error:" in line]) == 1
    assert (
        main(["estimate", "--mesh", str(mesh), "--scale-to", str(float(np.max(potato.extents))), *base]) == 0
    )


def test_far_from_unit_quaternions_are_refused() -> None:
    with pytest.raises(at.InputError, match=r"norm 7, outside \[0.9, 1.1\]"):
        at.Pose(np.array([7.0, 0.0, 0.0, 0.0]), np.zeros(3))
    slightly = at.Pose(np.array([1.02, 0.0, 0.0, 0.0]), np.zeros(3))
    assert np.allclose(slightly.quaternion, [1, 0, 0, 0])


def test_the_readme_robot_snippet_reloads_its_mesh(tmp_path: Path) -> None:
    potato = at.ObjectModel.load("potato")
    part = tmp_path / "part.stl"
    potato.mesh.export(part)
    model = at.ObjectModel.load(str(part), scale_to=0.12)
    assert model.source["sha256"] and model.source["scale_to"] == 0.12
    truth = at.Pose(np.array([1.0, 0, 0, 0]), np.array([0.4, 0.0, 0.1]))
    session = TouchSession(model, truth, criterion="kl", seed=1)
    sensor = SimulatedSensor(model, truth, 0.001, np.random.default_rng(0))
    touch_until(session, sensor, 5, noise=0.001)
    saved = session.save(tmp_path / "session.json")
    again = TouchSession.load(saved)  # no model argument, as in the README
    assert np.array_equal(again.estimate.quaternion, session.estimate.quaternion)
    # The mesh changes on disk: the session refuses it rather than estimating on another object.
    potato.mesh.copy().apply_scale(1.01).export(part)
    with pytest.raises(at.InputError, match="changed since the session was saved"):
        TouchSession.load(saved)


def test_damaged_session_files_are_named(tmp_path: Path) -> None:
    potato = at.ObjectModel.load("potato")
    session = TouchSession(potato, at.Pose.identity())
    data = session.to_dict()
    broken_specs = (
        {k: v for k, v in data["spec"].items() if k != "initial_pose"},
        {**data["spec"], "criterion": "entropy"},
        {**data["spec"], "colour": "red"},
    )
    for spec, message in zip(
        broken_specs, ("initial_pose is needed", "unknown criterion", "colour"), strict=True
    ):
        (tmp_path / "s.json").write_text(json.dumps({**data, "spec": spec}))
        with pytest.raises(at.InputError, match=message):
            TouchSession.load(tmp_path / "s.json", model=potato)
    for key in ("spec", "model"):
        broken = {k: v for k, v in data.items() if k != key}
        (tmp_path / "s.json").write_text(json.dumps(broken))
        with pytest.raises(at.InputError, match=r"damaged session file|does not say which mesh"):
            TouchSession.load(tmp_path / "s.json", model=potato if key != "model" else None)
    (tmp_path / "s.json").write_text(json.dumps({**data, "events": "cm", "contacts": []}))
    with pytest.raises(at.InputError, match="events do not match"):
        TouchSession.load(tmp_path / "s.json", model=potato)


def test_a_pose_files_units_apply_to_either_form() -> None:
    from activetouch.files import pose_from_dict

    shifted = [[1, 0, 0, 100], [0, 1, 0, -20], [0, 0, 1, 5], [0, 0, 0, 1]]
    as_matrix = pose_from_dict({"matrix": shifted, "units": "mm"})
    as_quaternion = pose_from_dict({"quaternion": [1, 0, 0, 0], "translation": [100, -20, 5], "units": "mm"})
    np.testing.assert_allclose(as_matrix.translation, [0.1, -0.02, 0.005])
    np.testing.assert_allclose(as_quaternion.translation, as_matrix.translation)
    with pytest.raises(at.InputError, match="matrix 4x4"):
        pose_from_dict({"matrix": [[1, 0], [0, 1]], "units": "mm"})


def test_a_dense_batch_is_checked_at_once_and_estimated_like_the_whole(potato: at.ObjectModel) -> None:
    """320 contacts in one batch: the subset pass moves the estimate within its s.d.; a bad row is named."""
    truth = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
    start = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
    rays = at.CandidateSampler(potato, 320).draw(truth, np.random.default_rng(1))
    sensor = SimulatedSensor(potato, truth, 0.001, np.random.default_rng(2))
    points = np.array([sensor.touch(o, d) for o, d in zip(rays.origins, rays.directions, strict=True)])
    estimates, spread = {}, {}
    for contacts in (128, 100_000):  # the default subset, and every contact in every pass
        options = at.HypothesesOptions(prefit_contacts=contacts)
        session = at.TouchSession(potato, start, default_noise=0.001, hypotheses_options=options)
        session.add_contacts(points, origins=rays.origins, directions=rays.directions)
        estimates[contacts] = session.estimate.pose
        spread[contacts] = np.degrees(np.sqrt(np.trace(session.estimate.covariance[:3, :3])))
    # The two differ by about the estimate's own s.d. (0.33 deg here; 0.37 deg apart since 0.4.0's
    # outlier model and anneal, 0.22 before), and both are at the truth.
    assert rotation_error_deg(estimates[128], estimates[100_000]) < 1.5 * spread[128]
    assert rotation_error_deg(estimates[128], truth) < 2 * spread[128]
    assert rotation_error_deg(estimates[100_000], truth) < 2 * spread[100_000]
    bad = points.copy()
    bad[150] += 0.05 * np.cross(rays.directions[150], [0.0, 0.0, 1.0])  # 5 cm off its ray
    session = at.TouchSession(potato, start, default_noise=0.001)
    with pytest.raises(at.InputError, match=r"contact 151 of 320: the contact .* from its ray"):
        session.add_contacts(bad, origins=rays.origins, directions=rays.directions)
    assert len(session.contacts) == 0


def test_done_is_the_confidence_at_the_stop(potato: at.ObjectModel) -> None:
    from tests.loop import touch_once

    truth, initial = _scene()
    session = TouchSession(potato, initial, prior=at.PosePrior(initial, 0.3, 0.02), seed=2)
    assert not session.done() and session.summary()["done"] is False  # no estimate yet
    sensor = SimulatedSensor(potato, truth, 0.001, np.random.default_rng(5))
    seen = []
    for _ in range(60):
        if session.done() or len(session.contacts) >= 25:
            break
        touch_once(session, sensor, 0.001)
        if session.estimate is not None:
            conf = session.estimate.confidence
            seen.append(conf)
            assert session.done() is (conf >= 0.9) and session.done(0.5) is (conf >= 0.5)
            assert session.summary()["done"] is session.done() and session.summary()["stop_at"] == 0.9
    assert session.done() and max(seen[:-1], default=0.0) < 0.9  # it stopped at the first crossing
    assert rotation_error_deg(session.pose, truth) < 5.0
    with pytest.raises(at.InputError, match=r"\(0, 1\]"):
        session.done(1.5)
    tiqf = TouchSession(potato, initial, estimator="tiqf")
    with pytest.raises(at.InputError, match="no confidence"):
        tiqf.done()
    assert "done" not in tiqf.summary()
