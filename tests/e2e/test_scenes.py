"""Real scenes: misses that contradict the estimate, and contacts taken back."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.cli import main
from activetouch.estimation.fit import miss_depths
from activetouch.estimation.log import EvidenceLog
from activetouch.report.metrics import rotation_error_deg
from activetouch.sensors import SimulatedSensor
from tests.loop import touch_until

RADIUS = 0.05
TRUTH = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
INITIAL = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])


def _sphere(inverted: bool = False) -> at.ObjectModel:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)
    if inverted:
        mesh.invert()  # normals inward: many real meshes come so
    return at.ObjectModel.from_trimesh(mesh, name="sphere")


@pytest.mark.parametrize("inverted", [False, True])
@pytest.mark.parametrize("radius", [0.0, 0.004])
def test_a_missed_rays_depth_inside_a_sphere_is_the_closed_form(inverted: bool, radius: float) -> None:
    """A ray passing ``b`` from the centre of a sphere of radius R reaches ``R - b (+ r)`` deep."""
    model = _sphere(inverted)
    pose = at.Pose.from_rotvec([0.2, 0.1, -0.3], [0.1, -0.2, 0.3])
    rng = np.random.default_rng(7)
    offsets = np.array([0.0, 0.01, 0.025, 0.04, 0.049, 0.06])
    d = rng.normal(size=(len(offsets), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    side = np.cross(d, rng.normal(size=(len(offsets), 3)))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    centre = pose.translation  # the sphere's centre is the frame's origin
    origins = centre + offsets[:, None] * side - 0.3 * d
    depth, points, _ = miss_depths(model, origins, d, pose, radius)
    expected = np.maximum(RADIUS - offsets + radius, 0.0)
    # The icosphere's facets lie up to 0.1 mm inside the true sphere; the path is sampled.
    np.testing.assert_allclose(depth, expected, atol=3e-4)
    deep = depth > 0.005
    # The deepest point is the path's closest approach to the centre.
    np.testing.assert_allclose(np.linalg.norm(points[deep] - centre, axis=1), offsets[deep], atol=2e-3)


def _session(model: at.ObjectModel, seed: int = 3) -> at.TouchSession:
    return at.TouchSession(model, INITIAL, prior=at.PosePrior(INITIAL, 0.2, 0.02), seed=seed)


def _through(model: at.ObjectModel, pose: at.Pose, count: int, rng: np.random.Generator) -> np.ndarray:
    """Rays aimed at random points deep inside the posed object, as (origin, direction) rows."""
    inner = model.surface_points[rng.choice(len(model.surface_points), count)]
    target = pose.apply(0.5 * (inner + model.centroid))
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.hstack([target - 0.4 * d, d])


def _beside(model: at.ObjectModel, pose: at.Pose, count: int, rng: np.random.Generator) -> np.ndarray:
    """Rays that truly miss the posed object, aimed close beside it."""
    rows = []
    while len(rows) < count:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        target = pose.apply(model.centroid) + rng.uniform(-0.08, 0.08, 3)
        o = target - 0.4 * d
        if not model.intersect(o[None], d[None], pose).hit[0]:
            rows.append([*o, *d])
    return np.array(rows)


def test_misses_through_a_right_estimate_drive_its_confidence_down_and_misses_beside_it_do_not(
    potato: at.ObjectModel,
) -> None:
    sensor = SimulatedSensor(potato, TRUTH, 0.002, np.random.default_rng(0))
    session = touch_until(_session(potato), sensor, 20, 0.002)
    assert rotation_error_deg(session.pose, TRUTH) < 3
    rng = np.random.default_rng(1)
    beside = _session(potato)
    beside.add_contacts(session.contacts, 0.002, **_rays(session))
    clean = beside.estimate
    beside.add_misses(*np.hsplit(_beside(potato, TRUTH, 10, rng), 2))
    assert beside.estimate.fit.ok and beside.estimate.fit.misses_inside == 0
    assert beside.estimate.confidence >= clean.confidence - 0.05
    through = _session(potato)
    through.add_contacts(session.contacts, 0.002, **_rays(session))
    through.add_misses(*np.hsplit(_through(potato, TRUTH, 10, rng), 2))
    fit = through.estimate.fit
    assert through.estimate.confidence <= 0.1 and not fit.ok
    assert fit.misses_inside >= 5 and "missed ray" in fit.reason and fit.max_miss_depth > 0.01
    # The fit's JSON round trip keeps the misses.
    assert at.PoseBelief.from_dict(through.estimate.to_dict()).fit == fit


def _rays(session: at.TouchSession) -> dict[str, np.ndarray]:
    rays = np.array(session.to_dict()["rays"])
    return {"origins": rays[:, :3], "directions": rays[:, 3:]}


def test_the_cli_names_misses_through_the_estimate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model = at.ObjectModel.load("potato")
    sensor = SimulatedSensor(model, TRUTH, 0.002, np.random.default_rng(2))
    session = touch_until(_session(model), sensor, 15, 0.002)
    rays = np.array(session.to_dict()["rays"])
    rows = np.hstack([session.contacts, rays, np.full((len(rays), 1), 0.002)])
    header = "x,y,z,ox,oy,oz,dx,dy,dz,noise"
    np.savetxt(tmp_path / "c.csv", rows, delimiter=",", header=header, comments="")
    # Ten missed rays straight through the centroid of the estimated object.
    rng = np.random.default_rng(3)
    d = rng.normal(size=(10, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centre = session.pose.apply(model.centroid)
    misses = np.hstack([centre - 0.4 * d, d])
    np.savetxt(tmp_path / "m.csv", misses, delimiter=",", header="ox,oy,oz,dx,dy,dz", comments="")
    (tmp_path / "p.json").write_text(json.dumps(at.files.pose_to_dict(INITIAL)))
    base = ["estimate", "--mesh", "potato", "--contacts", str(tmp_path / "c.csv")]
    base += ["--initial-pose", str(tmp_path / "p.json"), "--prior-rotation-deg", "11.46"]
    assert main([*base, "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)["estimate"]
    assert alone["fit"]["ok"] and alone["fit"]["misses_inside"] == 0
    assert main([*base, "--misses", str(tmp_path / "m.csv")]) == 3
    out = capsys.readouterr().out
    assert "confidence     0.00" in out and "10 missed rays of 10 pass through the estimated object" in out
    # Leaving the misses out again is the file without them.
    assert main([*base, "--misses", str(tmp_path / "m.csv"), "--exclude-misses", "1-10", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["estimate"] == alone


def _replay(model: at.ObjectModel, events: list, skip: int | None = None) -> at.TouchSession:
    """A session fed the events one by one, all but event number ``skip``."""
    session = _session(model)
    for k, (kind, values) in enumerate(events):
        if k == skip:
            continue
        if kind == "c":
            session.add_contact(values[0], values[1], origin=values[2], direction=values[3])
        else:
            session.add_miss(*values)
    return session


def test_a_retracted_contact_or_miss_is_as_if_it_never_came(potato: at.ObjectModel, tmp_path: Path) -> None:
    sensor = SimulatedSensor(potato, TRUTH, 0.002, np.random.default_rng(4))
    clean = touch_until(_session(potato), sensor, 12, 0.002)
    events = list(EvidenceLog.from_dict(clean.to_dict(), "the session").events())
    where = [k for k, (kind, _) in enumerate(events) if kind == "c"][6]
    origin, direction = events[where][1][2], events[where][1][3]
    # A finger stopped 10 cm early, on something else, before the seventh contact.
    bad = ("c", (origin + 0.1 * direction, 0.002, origin, direction))
    planted = _replay(potato, [*events[:where], bad, *events[where:]])
    assert planted.estimate.confidence < clean.estimate.confidence
    assert planted.retract(6).to_dict() == clean.estimate.to_dict()  # bit for bit
    assert planted.propose().to_dict() == clean.propose().to_dict()
    # It stays retracted in the saved session.
    planted.save(tmp_path / "s.json")
    assert at.TouchSession.load(tmp_path / "s.json", potato).estimate.to_dict() == clean.estimate.to_dict()
    # A missed ray.
    first_miss = next(k for k, (kind, _) in enumerate(events) if kind == "m")
    again = _replay(potato, events)
    assert again.retract(0, kind="miss").to_dict() == _replay(potato, events, first_miss).estimate.to_dict()
    # A contact out of a batch: the batch without it.
    rays = _rays(clean)
    batch = _session(potato)
    batch.add_contacts(clean.contacts, 0.002, **rays)
    keep = np.arange(len(clean.contacts)) != 4
    expected = _session(potato)
    expected.add_contacts(
        clean.contacts[keep], 0.002, origins=rays["origins"][keep], directions=rays["directions"][keep]
    )
    assert batch.retract(4).to_dict() == expected.estimate.to_dict()
    with pytest.raises(at.InputError, match=r"no contact 11 to retract: the session holds 11 contacts"):
        batch.retract(11)
    with pytest.raises(at.InputError, match="kind must be"):
        batch.retract(0, kind="contacts")


# --- a table -------------------------------------------------------------------------------

TABLE = at.SupportPlane([0.0, 0.0, 2.0], 1.4)  # z = 0.7, given with a normal of length 2


def test_a_support_plane_is_checked_and_its_distances_are_the_closed_form() -> None:
    assert np.allclose(TABLE.normal, [0, 0, 1]) and TABLE.offset == pytest.approx(0.7)
    assert at.SupportPlane.from_dict(TABLE.to_dict()).to_dict() == TABLE.to_dict()
    for bad, match in (([0, 0, 0], "non-zero"), ([0, 0], "shape"), ([0, 0, float("nan")], "finite")):
        with pytest.raises(at.InputError, match=match):
            at.SupportPlane(bad, 0.0)
    with pytest.raises(at.InputError, match="normal, offset"):
        at.SupportPlane.from_dict({"normal": [0, 0, 1]})
    rng = np.random.default_rng(0)
    o = rng.uniform(-1, 1, (50, 3)) + np.array([0, 0, 1.5])
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    travel = TABLE.ray_distance(o, d, clearance=0.01)
    down = (d[:, 2] < 0) & (o[:, 2] > 0.71)
    assert np.all(np.isinf(travel[~down & (o[:, 2] > 0.71)]))
    np.testing.assert_allclose((o + travel[:, None] * d)[down, 2], 0.71, atol=1e-12)
    frame = TABLE.frame()
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(frame, np.eye(3), atol=1e-12)  # a horizontal plane's axes are the world's


def test_a_boxs_stable_poses_are_its_faces_with_their_heights() -> None:
    from activetouch.objects.stable import stable_poses

    sides = np.array([0.12, 0.08, 0.04])
    model = at.ObjectModel.from_trimesh(trimesh.creation.box(extents=sides), name="box")
    stable = stable_poses(model)
    assert len(stable) == 6 and stable.probabilities.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(np.sort(stable.heights), np.repeat(np.sort(sides) / 2, 2), atol=1e-9)
    # Down is a face normal; the broadest faces (smallest height) are the likeliest.
    assert np.allclose(np.sort(np.abs(stable.down), axis=1), [0, 0, 1])
    assert stable.heights[0] == pytest.approx(0.02)


def test_resting_draws_rest_and_the_support_terms_match_their_derivatives(potato: at.ObjectModel) -> None:
    from activetouch.geometry import so3

    prior = at.PosePrior.resting_on(TABLE, [0.3, -0.2, 0.9], [0.1, 0.05], model=potato)
    rot, u = prior.sample(np.random.default_rng(1), 200, potato.centroid)
    hull = potato.mesh.convex_hull.vertices
    lowest = np.min(np.einsum("hij,vj->hvi", rot, hull - potato.centroid)[..., 2] + u[:, None, 2], axis=1)
    # On the table but for the tilt: 2° over the part's half size moves the lowest point by < 3 mm.
    assert np.all(np.abs(lowest - 0.7) < 0.003) and np.median(np.abs(lowest - 0.7)) < 5e-4
    offset = u[:, :2] - [0.3, -0.2]
    assert np.all(np.abs(offset) <= [0.1, 0.05])
    moved = u[:5] + np.random.default_rng(2).normal(0, 0.003, (5, 3))
    _, a, b = prior.support_terms(rot[:5], moved)
    eps = 1e-6
    for h in range(5):
        numeric = np.zeros(6)
        for i in range(6):
            step = np.zeros(6)
            step[i] = eps
            up = prior.support_terms(so3.exp(step[None, :3]) @ rot[h : h + 1], moved[h : h + 1] + step[3:])
            down = prior.support_terms(so3.exp(-step[None, :3]) @ rot[h : h + 1], moved[h : h + 1] - step[3:])
            numeric[i] = (up[0][0] - down[0][0]) / (2 * eps)
        np.testing.assert_allclose(b[h], numeric, rtol=1e-5, atol=1e-4)
        assert np.all(np.linalg.eigvalsh(a[h]) > -1e-9)
    # Its JSON names what it is and comes back unbound, to be bound to the session's model.
    back = at.PosePrior.from_dict(prior.to_dict())
    assert isinstance(back, at.RestingPrior) and not back.is_bound
    assert back.bound(potato).to_dict() == prior.to_dict()
    with pytest.raises(at.InputError, match="needs its model"):
        back.sample(np.random.default_rng(0), 3, potato.centroid)


def _resting_truth(model: at.ObjectModel, k: int, turn: float, where: list[float]) -> at.Pose:
    from activetouch.geometry import so3
    from activetouch.objects.stable import stable_poses

    stable = stable_poses(model)
    rot = so3.exp(np.array([[0.0, 0.0, turn]]))[0] @ stable.rotations[k]
    u = np.array([*where, 0.7 + stable.heights[k]])
    return at.Pose.from_matrix(np.block([[rot, (u - rot @ model.centroid)[:, None]], [np.zeros(3), 1.0]]))


def test_a_session_on_a_table_finds_the_pose_and_never_proposes_a_ray_through_it(
    potato: at.ObjectModel,
) -> None:
    truth = _resting_truth(potato, 1, 2.0, [0.28, -0.17])
    spec = {
        "mesh": "potato",
        "prior": {
            "orientation": "resting",
            "plane": TABLE.to_dict(),
            "centre": [0.3, -0.2, 0.7],
            "half_extent": 0.1,
        },
        "seed": 5,
    }
    session = at.TouchSession.from_spec(at.SessionSpec.from_dict(spec), potato)
    sensor = SimulatedSensor(potato, truth, 0.001, np.random.default_rng(3), support_plane=TABLE)
    for _ in range(60):
        if len(session.contacts) >= 10:
            break
        proposal = session.propose()
        for point in (proposal.origin, proposal.predicted_contact):
            assert TABLE.height(point[None])[0] > 0.001  # above the table: no ray through it
        contact = sensor.touch(proposal.origin, proposal.direction)
        assert not sensor.last_table or contact is not None
        if contact is None:
            session.add_miss(proposal.origin, proposal.direction)
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", at.TableContactWarning)
                session.add_contact(contact, 0.001, origin=proposal.origin, direction=proposal.direction)
    estimate = session.estimate
    assert rotation_error_deg(estimate.pose, truth) < 3
    assert np.linalg.norm(estimate.translation - truth.translation) < 0.005
    assert session.planner.sampler.support_plane is session.prior.plane
    # A contact on the table is a miss of the object, said once.
    down = np.array([0.0, 0.0, -1.0])
    beside = np.array([0.6, 0.4, 1.0])
    with pytest.warns(at.TableContactWarning, match="on the table"):
        session.add_contact(beside + 0.3 * down, 0.001, origin=beside, direction=down)
    assert session.misses >= 1 and len(session.contacts) == 10
    with pytest.raises(at.InputError, match="on the table"):
        session.add_contact(beside + 0.3 * down, 0.001)


@pytest.mark.skipif(
    not __import__("activetouch.sensors.bullet").sensors.bullet.bullet_available(), reason="no pybullet"
)
def test_bullets_table_stops_the_ball_where_the_simulation_does(potato: at.ObjectModel) -> None:
    from activetouch.sensors.bullet import BulletSensor

    truth = _resting_truth(potato, 0, 0.5, [0.0, 0.0])
    rng = np.random.default_rng(4)
    ours = SimulatedSensor(potato, truth, 0.0, rng, probe_radius=0.005, support_plane=TABLE)
    bullet = BulletSensor(potato, truth, 0.0, rng, probe_radius=0.005, support_plane=TABLE)
    tables = 0
    for _ in range(40):
        d = rng.normal(size=3)
        d[2] = -abs(d[2]) - 0.3
        d /= np.linalg.norm(d)
        o = truth.translation + rng.uniform(-0.12, 0.12, 3) - 0.25 * d
        o[2] = max(o[2], 0.8)
        a, b = ours.touch(o, d), bullet.touch(o, d)
        assert (a is None) == (b is None) and ours.last_table == bullet.last_table
        if a is not None:
            # Bullet stops within its 0.01 mm of a body, so up to that over the cosine early.
            np.testing.assert_allclose(a, b, atol=3e-4)
            if ours.last_table:
                assert 0 <= b[2] - a[2] <= 1.1e-5
        tables += ours.last_table
    assert tables >= 5  # the rays did reach the table
    bullet.close()


def test_false_contacts_stop_early_on_their_own_stream(potato: at.ObjectModel) -> None:
    from activetouch.sensors import FalseContacts

    base = SimulatedSensor(potato, TRUTH, 0.0, np.random.default_rng(0), normal_noise=0.1)
    sensor = FalseContacts(base, 0.5, np.random.default_rng(1))
    o = TRUTH.apply(potato.centroid[None])[0] + np.array([0.0, 0.0, 0.3])
    d = np.array([0.0, 0.0, -1.0])
    truth = base.touch(o, d)
    assert sensor.touch(o, d) is not None and not sensor.last_false  # not active yet: clean
    sensor.active = True
    seen = [sensor.touch(o, d) for _ in range(200)]
    false = [p for p in seen if not np.allclose(p, truth)]
    assert 70 < len(false) < 130  # half of them
    depth = np.array([(p - o) @ d for p in false]) / ((truth - o) @ d)
    assert np.all((depth >= 0) & (depth <= 1)) and 0.35 < depth.mean() < 0.65  # uniform before it
    sensor.touch(o, d)
    if sensor.last_false:
        assert sensor.last_normal @ d < 0  # a normal that faces the probe
    with pytest.raises(at.InputError, match="share of false contacts"):
        FalseContacts(base, 1.0, np.random.default_rng(0))


def test_episodes_with_false_contacts_and_on_a_table_are_deterministic(potato: at.ObjectModel) -> None:
    from activetouch.experiment.config import ExperimentConfig
    from activetouch.experiment.episode import run_episode

    false = ExperimentConfig(
        object="potato",
        runs=1,
        touches=12,
        noise=0.002,
        policies=("dopt",),
        estimators=("hypotheses",),
        false_contacts=0.45,
    )
    rows = run_episode(potato, false, "dopt", 0, "hypotheses")
    again = run_episode(potato, false, "dopt", 0, "hypotheses")
    for row in (*rows, *again):
        row.pop("decision_time_s")
    assert rows == again and rows[-1]["false_contacts"] >= 1
    assert rows[-1]["outliers_caught"] <= min(rows[-1]["outliers"], rows[-1]["false_contacts"])
    table = ExperimentConfig(
        object="potato",
        runs=1,
        touches=8,
        noise=0.001,
        policies=("dopt",),
        estimators=("hypotheses",),
        table=True,
    )
    rows = run_episode(potato, table, "dopt", 1, "hypotheses")
    assert rows[-1]["rotation_error_deg"] < 5 and rows[-1]["position_error_m"] < 0.005
    with pytest.raises(at.InputError, match="hypotheses estimator"):
        ExperimentConfig(object="potato", table=True, estimators=("tiqf",), policies=("kl",))


def test_the_cli_on_a_table_and_naming_false_contacts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model = at.ObjectModel.load("potato")
    truth = _resting_truth(model, 0, 1.0, [0.31, -0.18])
    rng = np.random.default_rng(8)
    sensor = SimulatedSensor(model, truth, 0.001, rng, support_plane=TABLE)
    rows = []
    while len(rows) < 14:
        d = rng.normal(size=3)
        d[2] = -abs(d[2])
        d /= np.linalg.norm(d)
        o = truth.apply(model.centroid[None])[0] + rng.uniform(-0.03, 0.03, 3) - 0.25 * d
        contact = sensor.touch(o, d)
        if contact is not None and not sensor.last_table and TABLE.height(o[None])[0] > 0.01:
            rows.append([*contact, *o, *d])
    rows = np.array(rows)
    rows[5, :3] = rows[5, 3:6] + 0.5 * (rows[5, :3] - rows[5, 3:6])  # stopped half way: false
    header = "x,y,z,ox,oy,oz,dx,dy,dz"
    np.savetxt(tmp_path / "c.csv", rows, delimiter=",", header=header, comments="")
    base = ["estimate", "--mesh", "potato", "--contacts", str(tmp_path / "c.csv"), "--noise", "0.001"]
    base += ["--table", "0,0,1,0.7", "--box", "0.3,-0.2,0.7,0.1"]
    assert main(base) == 0
    out = capsys.readouterr().out
    assert "outliers       1 contact read as false (stopped before the object): row 6" in out
    assert main([*base, "--json"]) == 0
    estimate = json.loads(capsys.readouterr().out)["estimate"]
    assert estimate["outliers"]["likely"] == [5]
    assert rotation_error_deg(at.Pose.from_dict(estimate["pose"]), truth) < 3
    assert main([*base, "--exclude-contacts", "6", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["estimate"]["outliers"]["likely"] == []
    assert (
        main(["estimate", "--mesh", "potato", "--contacts", str(tmp_path / "c.csv"), "--table", "0,0,1,0.7"])
        == 2
    )
    assert "--table needs --box" in capsys.readouterr().err


def test_a_missed_ray_on_a_table_ends_at_the_table() -> None:
    """A ball that comes down to the table just before a box: its ray, continued under the
    table, would sweep the box's foot; on a table it ends there, and the truth pays nothing."""
    from activetouch.estimation.fit import fit_test
    from activetouch.estimation.likelihood import Likelihood

    box = at.ObjectModel.from_trimesh(trimesh.creation.box(extents=(0.1, 0.08, 0.06)), name="box")
    truth = at.Pose.from_rotvec([0.0, 0.0, 0.0], [0.3, -0.2, 0.73])  # its bottom on the table
    radius = 0.005
    d = np.array([np.cos(np.radians(10)), 0.0, -np.sin(np.radians(10))])
    # The ball's centre comes down to its radius above the table 1 mm short of touching the box.
    touch = np.array([0.3 - 0.05 - radius - 0.001, -0.2, 0.7 + radius])
    origin = touch - 0.2 * d
    table = at.SupportPlane([0, 0, 1], 0.7)
    sensor = SimulatedSensor(
        box, truth, 0.0, np.random.default_rng(0), probe_radius=radius, support_plane=table
    )
    assert sensor.touch(origin, d) is not None and sensor.last_table  # the table, first
    # Continued past the table, the swept ball would touch the box's foot.
    assert box.intersect(origin[None], d[None], truth, radius=radius).hit[0]
    top = truth.translation + np.array([[0.01, 0.02, 0.03], [-0.02, 0.01, 0.03], [0.03, -0.03, 0.03]])
    side = truth.translation + np.array([[0.05, 0.01, 0.0], [0.02, 0.04, 0.01], [-0.01, -0.04, -0.01]])
    points = np.concatenate([top, side])
    normals = np.array([[0, 0, 1]] * 3 + [[1, 0, 0], [0, 1, 0], [0, -1, 0]], dtype=float)
    centres = points + radius * normals
    origins = centres + 0.1 * normals
    touches = at.make_touches(
        centres, origins, -normals, noise=0.0005, miss_origins=origin[None], miss_directions=d[None]
    )
    without = at.make_touches(centres, origins, -normals, noise=0.0005)
    rot, u = truth.rotation[None], (truth.translation + truth.rotation @ box.centroid)[None]
    options = at.HypothesesOptions()
    resting = at.PosePrior.resting_on(table, [0.3, -0.2, 0.7], 0.1, model=box)
    floating = at.PosePrior.unknown_orientation([0.3, -0.2, 0.73], 0.1)
    on_table = Likelihood(box, resting, touches, options, radius).system(rot, u, True).cost[0]
    assert on_table == pytest.approx(
        Likelihood(box, resting, without, options, radius).system(rot, u, True).cost[0]
    )
    in_air = Likelihood(box, floating, touches, options, radius).system(rot, u, True).cost[0]
    bare = Likelihood(box, floating, without, options, radius).system(rot, u, True).cost[0]
    assert in_air == pytest.approx(bare + options.miss_penalty)
    cut = fit_test(box, touches, truth, probe_radius=radius, support_plane=table)
    assert cut.misses_inside == 0 and cut.max_miss_depth == 0.0
    assert fit_test(box, touches, truth, probe_radius=radius).max_miss_depth > 0
