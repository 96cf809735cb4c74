"""The session contract: one spec, one JSON shape for an estimate and a proposal, old files still read."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import activetouch as at
from activetouch.cli import main
from activetouch.estimation.log import EvidenceLog
from activetouch.geometry.quaternion import multiply
from activetouch.sensors import SimulatedSensor
from activetouch.session.file import VERSION
from activetouch.spec import SPEC_FIELDS, SessionSpec
from tests.helpers import saved_data
from tests.loop import touch_once, touch_until

DATA = Path(__file__).resolve().parents[2] / "data"
INITIAL = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
TRUTH = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])


def _session(potato: at.ObjectModel, **kwargs: object) -> at.TouchSession:
    prior = at.PosePrior(INITIAL, math.radians(10.0), 0.02)
    session = at.TouchSession(potato, INITIAL, prior=prior, seed=3, **kwargs)  # type: ignore[arg-type]
    return touch_until(session, SimulatedSensor(potato, TRUTH, 0.002, np.random.default_rng(0)), 8, 0.002)


def test_the_spec_round_trips_and_names_what_it_refuses(potato: at.ObjectModel) -> None:
    session = _session(potato, hypotheses_options=at.HypothesesOptions(keep=12), tolerance=(0.05, 0.004))
    spec = session.spec
    assert spec.criterion == "dopt" and spec.hypotheses_options.keep == 12 and spec.tolerance == (0.05, 0.004)
    data = json.loads(json.dumps(spec.to_dict()))
    assert tuple(data) == SPEC_FIELDS
    again = SessionSpec.from_dict(data)
    assert again.to_dict() == spec.to_dict()
    # A session built from the spec is the same session: same estimate after the same evidence.
    evidence = EvidenceLog.from_dict(session.to_dict(), "the session")
    rebuilt = at.TouchSession.from_spec(again, potato, evidence=evidence)
    assert rebuilt.summary() == session.summary()
    refusals = [
        ({"initial_pose": data["initial_pose"]}, "needs mesh"),
        ({**data, "colour": "red"}, "unknown session field"),
        ({**data, "criterion": "entropy"}, "unknown criterion"),
        ({**data, "hypotheses_options": {"kep": 3}}, "unknown hypotheses option"),
        ({**data, "default_noise": -1}, "default_noise"),
        ({**data, "initial_pose": None}, "initial_pose is needed"),
        ({**data, "n_candidates": 0}, "n_candidates"),
    ]
    for body, words in refusals:
        with pytest.raises(at.InputError, match=words):
            SessionSpec.from_dict(body)


def test_the_estimate_and_the_proposal_round_trip(potato: at.ObjectModel) -> None:
    session = _session(potato)
    belief = session.estimate
    data = json.loads(json.dumps(belief.to_dict(), allow_nan=False))
    again = at.PoseBelief.from_dict(data)
    assert again.to_dict() == belief.to_dict()
    np.testing.assert_array_equal(again.covariance, belief.covariance)
    assert again.confident == (belief.confidence >= 0.9) and again.hypotheses == belief.hypotheses
    # ambiguous and the modes never contradict each other.
    assert belief.ambiguous == (len(belief.modes) > 1 and belief.ambiguity > 0.1)
    tiqf = _session(potato, estimator="tiqf").estimate
    tiqf_again = at.RegistrationResult.from_dict(json.loads(json.dumps(tiqf.to_dict())))
    assert tiqf_again.to_dict() == tiqf.to_dict()
    proposal = session.propose().to_dict()
    assert set(proposal) == {
        "origin",
        "direction",
        "predicted_contact",
        "score",
        "criterion",
        "hit_probability",
        "candidates",
    }
    assert proposal["criterion"] == "dopt" and math.isclose(np.linalg.norm(proposal["direction"]), 1.0)


def test_the_cli_prints_the_librarys_json(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    session = _session(potato)
    rays = np.array(session.to_dict()["rays"])
    table = np.hstack([session.contacts, np.full((len(rays), 1), 0.002), rays])
    contacts = tmp_path / "contacts.csv"
    np.savetxt(
        contacts, table, delimiter=",", header="x,y,z,noise,ox,oy,oz,dx,dy,dz", comments="", fmt="%.17g"
    )
    misses = tmp_path / "misses.csv"
    # The missed rays as the session gives them, and as its file holds them.
    np.testing.assert_array_equal(session.missed_rays, np.array(session.to_dict()["misses"]).reshape(-1, 6))
    assert len(session.missed_rays) == session.misses
    np.savetxt(
        misses,
        session.missed_rays,
        delimiter=",",
        header="ox,oy,oz,dx,dy,dz",
        comments="",
        fmt="%.17g",
    )
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(INITIAL.to_dict()))
    argv = ["--mesh", "potato", "--contacts", str(contacts), "--initial-pose", str(pose), "--seed", "3"]
    argv += ["--prior-rotation-deg", "10", "--prior-translation-m", "0.02", "--json"]
    if session.misses:
        argv += ["--misses", str(misses)]
    assert main(["estimate", *argv]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["contacts"] == len(session.contacts) and printed["misses"] == session.misses
    # The command adds the file's contacts in one batch, then its misses in another.
    fed = at.TouchSession(potato, INITIAL, prior=at.PosePrior(INITIAL, math.radians(10.0), 0.02), seed=3)
    fed.add_contacts(session.contacts, 0.002, origins=rays[:, :3], directions=rays[:, 3:])
    miss_rays = session.missed_rays
    if len(miss_rays):
        fed.add_misses(miss_rays[:, :3], miss_rays[:, 3:])
    assert printed == json.loads(json.dumps(fed.summary()))


def test_a_version_1_session_file_still_loads(potato: at.ObjectModel, tmp_path: Path) -> None:
    # Written by activetouch 0.1.0 (flat fields, TIQF options under "options"), with its estimate then.
    expected = json.loads(saved_data("session_v1_expected.json").read_text())
    session = at.TouchSession.load(DATA / "session_v1.json", potato)
    assert session.estimate.quaternion.tolist() == expected["quaternion"]
    assert session.estimate.covariance.tolist() == expected["covariance"]
    assert session.propose().origin.tolist() == expected["next_origin"]
    # Saved again, it is a version-6 file with the same state: the options it was saved with
    # (the outlier model, the anneal, the twins, the objective's test, the renewed search, the
    # soft miss, the symmetry group and the slice check off) are written out.
    again = at.TouchSession.load(session.save(tmp_path / "v6.json"), potato)
    saved = json.loads((tmp_path / "v6.json").read_text())
    options = saved["spec"]["hypotheses_options"]
    assert saved["version"] == VERSION and options["outlier_rate"] == 0.0 and options["max_twins"] == 0
    assert not options["objective_test"] and not options["soft_miss"] and not options["symmetry"]
    assert options["recheck_draws"] == 0
    assert not options["slice_search"] and not options["slice_confidence"] and options["recheck_surer"] == 0
    assert again.summary() == session.summary()


def test_tiqf_rotation_sd_against_sampled_quaternions() -> None:
    # The closed-form map from the quaternion covariance to the rotation vector's, against a
    # covariance estimated from quaternions perturbed by known rotation vectors.
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    q = np.array([0.8, 0.2, -0.4, 0.4]) / np.linalg.norm([0.8, 0.2, -0.4, 0.4])
    sd = np.array([0.01, 0.02, 0.005])
    phi = rng.normal(size=(20000, 3)) * sd
    dq = Rotation.from_rotvec(phi).as_quat()[:, [3, 0, 1, 2]]
    samples = np.array([multiply(d, q) for d in dq])
    result = at.RegistrationResult(q, np.zeros(3), np.cov(samples.T), 1, True, 0.0, np.zeros((0, 3)))
    np.testing.assert_allclose(result.rotation_sd, sd, rtol=0.03)


def test_dir_of_the_package_and_the_default_criterion() -> None:
    from activetouch.planning.planner import DEFAULT_CRITERION

    assert SessionSpec(mesh="potato", initial_pose=INITIAL).criterion == DEFAULT_CRITERION
    assert "SessionSpec" in dir(at) and "annotations" not in dir(at) and "_jit" not in dir(at)


def test_two_prior_kinds_behind_one_interface() -> None:
    gaussian = at.PosePrior(INITIAL, 0.2, 0.02)
    box = at.PosePrior.unknown_orientation([0.4, 0.0, 0.1], 0.05)
    point = at.PosePrior.unknown_orientation([0.4, 0.0, 0.1], translation_sd=0.01)
    assert type(gaussian) is at.PosePrior and isinstance(box, at.UnknownOrientationPrior)
    assert gaussian.orientation_known and not box.orientation_known and box.is_box and not point.is_box
    assert not hasattr(gaussian, "centre")  # the box's terms live on its own kind only
    for prior in (gaussian, box, point):
        again = at.PosePrior.from_dict(json.loads(json.dumps(prior.to_dict())))
        assert type(again) is type(prior) and again.to_dict() == prior.to_dict()
        rot, u = prior.sample(np.random.default_rng(1), 5, np.zeros(3))
        assert rot.shape == (5, 3, 3) and u.shape == (5, 3)
        w, jac = prior.residual(rot, u, np.zeros(3))
        assert w.shape == (5, 6) and jac.shape == (5, 6, 6)
        np.testing.assert_allclose(prior.cost(rot, u, np.zeros(3)), 0.5 * np.sum(w * w, axis=1))
    # Inside the box the cost is flat; outside it rises.
    rot = np.eye(3)[None].repeat(2, 0)
    inside, outside = np.array([[0.41, 0.0, 0.1]]), np.array([[0.5, 0.0, 0.1]])
    costs = box.cost(rot, np.concatenate([inside, outside]), np.zeros(3))
    assert costs[0] == 0.0 and costs[1] > 100.0


def test_every_session_option_reaches_the_command_line(
    potato: at.ObjectModel, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    session = _session(potato)
    contacts = tmp_path / "contacts.csv"
    np.savetxt(contacts, session.contacts, delimiter=",", header="x,y,z", comments="", fmt="%.17g")
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(INITIAL.to_dict()))
    base = [
        "next-touch",
        "--mesh",
        "potato",
        "--contacts",
        str(contacts),
        "--initial-pose",
        str(pose),
        "--json",
    ]
    upward = "forbidden_directions=[[[0, 0, 1], 1.5707963267948966]]"
    argv = [*base, "--noise", "0.002", "--hypotheses-option", "keep=8", "--planner-option", upward]
    assert main([*argv, "--tiqf-option", "max_iterations=20", "--candidates", "30"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["proposal"]["direction"][2] <= 1e-12 and out["proposal"]["candidates"] == 30
    assert len(out["estimate"]["hypotheses"]["scores"]) <= 8
    for option, words in (("--planner-option", "unknown planner option"), ("--hypotheses-option", "kep")):
        assert main([*base, option, "kep=3"]) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err


def test_a_batch_is_one_update_and_a_saved_batch_replays_as_one(
    potato: at.ObjectModel, tmp_path: Path
) -> None:
    one_by_one = _session(potato)
    rays = np.array(one_by_one.to_dict()["rays"])
    batch = at.TouchSession(potato, INITIAL, prior=at.PosePrior(INITIAL, math.radians(10.0), 0.02), seed=3)
    batch.add_contacts(one_by_one.contacts, 0.002, origins=rays[:, :3], directions=rays[:, 3:])
    assert batch.to_dict()["updates"] == [len(one_by_one.contacts)]
    # The same evidence: both estimates are near the truth and near each other.
    from activetouch.report.metrics import rotation_error_deg

    assert rotation_error_deg(batch.estimate.pose, TRUTH) < 5.0
    assert rotation_error_deg(batch.estimate.pose, one_by_one.estimate.pose) < 2.0
    # A saved batch replays as one update: the same estimate, bit for bit.
    again = at.TouchSession.load(batch.save(tmp_path / "batch.json"), potato)
    assert again.summary() == batch.summary() and again.to_dict()["updates"] == batch.to_dict()["updates"]
    # Bad rows are named by their place in the batch, and nothing is added.
    bad = one_by_one.contacts.copy()
    bad[2, 0] = np.nan
    with pytest.raises(at.InputError, match="contact 3 of"):
        batch.add_contacts(bad)
    assert len(batch.contacts) == len(one_by_one.contacts)
    with pytest.raises(at.InputError, match="miss 1 of 1"):
        batch.add_misses([[0.0, 0.0, 1.0]], [[0.0, 0.0, 2.0]])


def test_a_version_2_session_file_reloads_with_the_estimate_it_was_saved_with(
    potato: at.ObjectModel, tmp_path: Path
) -> None:
    """Files from 0.2.0 and 0.3.0 know no outlier model and no anneal: both stay off for them."""
    from activetouch.sensors import SimulatedSensor
    from tests.loop import touch_until

    truth = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
    initial = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
    old = at.HypothesesOptions(outlier_rate=0.0, anneal_iterations=0)
    session = at.TouchSession(model=potato, initial_pose=initial, hypotheses_options=old, seed=2)
    touch_until(session, SimulatedSensor(potato, truth, 0.001, np.random.default_rng(0)), 8, 0.001)
    data = session.to_dict()
    data["version"] = 2
    for name in ("outlier_rate", "anneal_iterations"):
        del data["spec"]["hypotheses_options"][name]
    (tmp_path / "v2.json").write_text(json.dumps(data))
    assert at.TouchSession.load(tmp_path / "v2.json", potato).estimate.to_dict() == session.estimate.to_dict()
    # The same file as version 4 takes today's defaults for what it does not say.
    data["version"] = 4
    (tmp_path / "v3.json").write_text(json.dumps(data))
    now = at.TouchSession.load(tmp_path / "v3.json", potato)
    assert now.hypotheses_options.outlier_rate == at.HypothesesOptions().outlier_rate


def test_a_version_3_session_file_reloads_without_twins(tmp_path: Path) -> None:
    """Files from 0.4.0 know no twins and no candidates at other modes: both stay off for them."""
    box = at.ObjectModel.load("notched-box")
    truth = at.Pose.from_rotvec([0.3, -0.2, 0.5], [0.4, 0.1, 0.2])
    prior = at.PosePrior.unknown_orientation(truth.apply(box.centroid[None])[0], 0.03)
    old = at.HypothesesOptions(max_twins=0)
    session = at.TouchSession(
        box, None, prior=prior, hypotheses_options=old, criterion="mi", planner_options={"mode_candidates": 0}
    )
    rng = np.random.default_rng(0)
    points = box.surface_points[rng.choice(len(box.surface_points), 12)]
    session.add_contacts(truth.apply(points), 0.002)
    data = session.to_dict()
    data["version"] = 3
    for name in ("max_twins", "twin_tolerance"):
        del data["spec"]["hypotheses_options"][name]
    data["spec"]["planner_options"] = {}
    (tmp_path / "v3.json").write_text(json.dumps(data))
    back = at.TouchSession.load(tmp_path / "v3.json", box)
    assert back.estimate.to_dict() == session.estimate.to_dict()
    assert back.propose().origin.tolist() == session.propose().origin.tolist()
    data["version"] = 4
    (tmp_path / "v4.json").write_text(json.dumps(data))
    now = at.TouchSession.load(tmp_path / "v4.json", box)
    assert now.hypotheses_options.max_twins == at.HypothesesOptions().max_twins


def test_the_planner_options_are_typed_and_old_files_flat_form_still_reads(
    potato: at.ObjectModel, tmp_path: Path
) -> None:
    pose = at.Pose.identity()
    box = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
    flat = {
        "mesh": "potato",
        "initial_pose": pose.to_dict(),
        "planner_options": {"workspace": box, "alpha": 0.5},
    }
    spec = at.SessionSpec.from_dict(flat)
    assert isinstance(spec.planner_options, at.PlannerOptions)
    assert spec.planner_options.sampler.workspace == ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    # The JSON form nests the sampler's fields, and reads back to the same spec.
    data = spec.to_dict()
    assert data["planner_options"]["sampler"]["workspace"] == box
    assert at.SessionSpec.from_dict(json.loads(json.dumps(data))).to_dict() == data
    # A session saved with them plans inside the workspace after a reload.
    session = at.TouchSession.from_spec(spec, potato)
    session.save(tmp_path / "s.json")
    back = at.TouchSession.load(tmp_path / "s.json", potato)
    assert back.planner_options == spec.planner_options and back.planner.sampler.workspace is not None
    # What the session gives the planner is refused there, with where it goes.
    with pytest.raises(
        at.InputError, match="noise is not a planner option: the contact noise is the session's"
    ):
        at.SessionSpec.from_dict({**flat, "planner_options": {"noise": 0.002}})
    # A file from a newer release says so.
    saved = json.loads((tmp_path / "s.json").read_text())
    saved["version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(saved))
    with pytest.raises(at.InputError, match="version 99, from a newer activetouch"):
        at.TouchSession.load(tmp_path / "new.json", potato)


def test_a_version_7_file_reloads_without_the_slice_check(
    potato: at.ObjectModel, crystal: at.ObjectModel, tmp_path: Path
) -> None:
    """Files from 0.9 know no slice check and no fivefold renewed search: both stay off for
    them, a library's as a single object's."""
    truth = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
    initial = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
    prior = at.PosePrior(initial, 0.2, 0.02)
    old = at.HypothesesOptions(
        slice_search=False, slice_confidence=False, recheck_surer=0.0, hold_ruled_out=False
    )
    sensor = SimulatedSensor(potato, truth, 0.002, np.random.default_rng(4))
    single = at.TouchSession(potato, initial, prior=prior, hypotheses_options=old, seed=1)
    library = at.LibrarySession([potato, crystal], initial, prior=prior, hypotheses_options=old, seed=1)
    for session in (single, library):
        for _ in range(10):
            touch_once(session, sensor, 0.002)
        data = session.to_dict()
        assert data["version"] == VERSION == 9
        data["version"] = 7
        for name in ("slice_search", "slice_confidence", "recheck_surer", "hold_ruled_out"):
            del data["spec"]["hypotheses_options"][name]
        file = tmp_path / f"{type(session).__name__}.json"
        file.write_text(json.dumps(data))
        loader = at.LibrarySession if session is library else at.TouchSession
        back = loader.load(file, [potato, crystal] if session is library else potato)
        assert back.summary() == session.summary()
        data["version"] = 8
        file.write_text(json.dumps(data))
        now = loader.load(file, [potato, crystal] if session is library else potato)
        assert now.spec.hypotheses_options.slice_search and now.spec.hypotheses_options.recheck_surer == 5.0
        assert not now.spec.hypotheses_options.hold_ruled_out


def test_a_version_8_library_file_reloads_with_every_bank_updated(
    potato: at.ObjectModel, crystal: at.ObjectModel, tmp_path: Path
) -> None:
    """A library saved by 0.10.0 updated the bank of an object all but ruled out at every
    contact: it reloads so; the same file as version 9 holds that bank, and its estimate moves."""
    truth = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
    initial = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
    prior = at.PosePrior(initial, 0.2, 0.02)
    old = at.HypothesesOptions(hold_ruled_out=False)
    library = at.LibrarySession(
        [potato, crystal], initial, prior=prior, criterion="dopt", hypotheses_options=old, seed=3
    )
    sensor = SimulatedSensor(potato, truth, 0.002, np.random.default_rng(0))
    touch_until(library, sensor, 14, 0.002)
    assert library.sessions[1].tracker.ruled_out  # the crystal, touched where the potato is
    data = library.to_dict()
    data["version"] = 8
    del data["spec"]["hypotheses_options"]["hold_ruled_out"]
    file = tmp_path / "library.json"
    file.write_text(json.dumps(data))
    back = at.LibrarySession.load(file, [potato, crystal])
    assert back.summary() == library.summary()
    data["version"] = 9
    file.write_text(json.dumps(data))
    now = at.LibrarySession.load(file, [potato, crystal])
    assert now.spec.hypotheses_options.hold_ruled_out
    assert now.sessions[1].estimate.to_dict() != library.sessions[1].estimate.to_dict()
