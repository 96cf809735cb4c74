"""Several objects: the posterior over a library, its planner, its session, the CLI and the service."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp

import activetouch as at
from activetouch.cli import main
from activetouch.errors import InputError
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.hypotheses import HypothesisFilter
from activetouch.estimation.library import library_belief
from activetouch.estimation.likelihood import Likelihood
from activetouch.geometry import so3
from activetouch.objects.shapes import clipped
from activetouch.planning.library import LibraryPlanner
from activetouch.planning.planner import make_planner
from activetouch.sensors import SimulatedSensor
from tests.loop import touch_until

TRUTH = at.Pose.from_rotvec([0.35, -0.15, 0.12], [0.01, -0.005, 0.104])
INITIAL = at.Pose.from_rotvec([0.3, -0.2, 0.1], [0.0, 0.0, 0.1])
NOISE = 0.002


def _touches(model: at.ObjectModel, count: int, seed: int = 0, below: float | None = None) -> object:
    """Noisy contacts of rays at the model posed at TRUTH; only below object-frame z ``below`` if given."""
    rng = np.random.default_rng(seed)
    contacts, origins, dirs = [], [], []
    centre = TRUTH.apply(model.centroid[None])[0]
    while len(contacts) < count:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        o = centre - 0.3 * d + rng.normal(0.0, 0.02, 3)
        hit = model.cast(o[None], d[None], TRUTH)
        if not hit.hit[0]:
            continue
        if below is not None and TRUTH.inverse_apply(hit.locations)[0, 2] > below:
            continue
        contacts.append(hit.locations[0] + d * rng.normal(0.0, NOISE))
        origins.append(o)
        dirs.append(d)
    return make_touches(np.array(contacts), np.array(origins), np.array(dirs), noise=NOISE)


def test_the_laplace_evidence_matches_importance_sampling(potato: at.ObjectModel) -> None:
    """The object posterior rests on each mode's Laplace evidence: check it against an
    independent Monte Carlo integral of exp(-E) over the pose."""
    touches = _touches(potato, 20)
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    bank = HypothesisFilter(potato, prior, seed=0)
    belief = bank.update(touches)
    mode = belief.modes[0]
    like = Likelihood(potato, bank.prior, touches, bank.options)
    rng = np.random.default_rng(1)
    n = 4000
    cov = mode.covariance
    draws = rng.multivariate_normal(np.zeros(6), cov, n)
    rot0 = mode.pose.rotation
    u0 = mode.translation + rot0 @ potato.centroid
    rot = so3.exp(draws[:, :3]) @ rot0
    u = u0 + draws[:, 3:]
    cost = like.system(rot, u, use_rays=True).cost
    _, logdet = np.linalg.slogdet(cov)
    log_q = -0.5 * np.einsum("ni,ij,nj->n", draws, np.linalg.inv(cov), draws) - 0.5 * (
        6 * math.log(2 * math.pi) + logdet
    )
    log_z = float(logsumexp(-cost - log_q) - math.log(n))
    assert abs(log_z - mode.log_evidence) < 0.5, (log_z, mode.log_evidence)


def test_the_posterior_of_identical_objects_is_the_prior(potato: at.ObjectModel) -> None:
    twin = at.ObjectModel(potato.vertices, potato.faces, name="potato-2")
    touches = _touches(potato, 12)
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    beliefs = tuple(HypothesisFilter(m, prior, seed=0).update(touches) for m in (potato, twin))
    even = library_belief(("potato", "potato-2"), beliefs)
    np.testing.assert_allclose(even.probabilities, [0.5, 0.5], atol=1e-12)
    weighted = library_belief(("potato", "potato-2"), beliefs, prior=[3.0, 1.0])
    np.testing.assert_allclose(weighted.probabilities, [0.75, 0.25], atol=1e-12)
    assert weighted.confidence == pytest.approx(0.75 * beliefs[0].confidence)
    with pytest.raises(InputError, match="numbers >= 0"):
        library_belief(("potato", "potato-2"), beliefs, prior=[1.0, -1.0])
    # The posterior is Bayes' rule on the modes' evidence.
    log_z = [logsumexp([m.log_evidence for m in b.modes]) for b in beliefs]
    np.testing.assert_allclose(even.log_evidence, log_z)


def test_the_library_evidence_shares_every_banks_basins(potato: at.ObjectModel) -> None:
    """Two banks of one mesh that searched apart (other seeds) get one evidence: each is scored
    on both banks' modes, so only the touches, not the search's luck, set the posterior."""
    from activetouch.estimation.hypotheses import library_evidence

    twin = at.ObjectModel(potato.vertices, potato.faces, name="potato-2")
    touches = _touches(potato, 10, seed=4)
    prior = at.PosePrior.unknown_orientation(TRUTH.apply(potato.centroid[None])[0], 0.03)
    beliefs = [HypothesisFilter(m, prior, seed=s).update(touches) for m, s in ((potato, 0), (twin, 5))]
    shared = library_evidence([potato, twin], beliefs, prior, touches)
    np.testing.assert_allclose(shared[0], shared[1], rtol=0, atol=1e-9)
    both = library_belief(("potato", "potato-2"), tuple(beliefs), log_evidence=shared)
    np.testing.assert_allclose(both.probabilities, [0.5, 0.5], atol=1e-9)
    # Its own modes' evidence never exceeds the shared one by more than rounding: more basins, more mass.
    own = library_belief(("potato", "potato-2"), tuple(beliefs)).log_evidence
    assert np.all(shared >= own - 0.5)


def test_a_session_tells_the_potato_from_the_others(potato: at.ObjectModel, crystal: at.ObjectModel) -> None:
    box = at.ObjectModel.load("notched-box", scale_to=0.12)
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    library = at.LibrarySession([potato, crystal, box], INITIAL, prior=prior, criterion="dopt", seed=3)
    sensor = SimulatedSensor(potato, TRUTH, NOISE, np.random.default_rng(0))
    touch_until(library, sensor, 12, NOISE)
    belief = library.estimate
    assert belief is not None and belief.name == "potato" and belief.probability > 0.99
    assert belief.names == ("potato", "crystal", "notched-box")
    assert so3.angle(belief.pose.rotation.T @ TRUTH.rotation) < math.radians(5.0)
    assert belief.confidence == pytest.approx(belief.probability * belief.estimate.confidence)
    summary = library.summary()
    assert summary["estimate"]["object"] == "potato" and len(summary["estimate"]["objects"]) == 3
    # The others are ruled out: their banks renew their search only as the contacts grow.
    assert [s.tracker.ruled_out for s in library.sessions][:2] == [False, True]
    # The object never ruled out has the bank it would have alone: the same touches, the same estimate.
    alone = at.TouchSession(potato, INITIAL, prior=prior, criterion="dopt", seed=3)
    log = library.sessions[0].evidence  # replayed into a lone session
    for kind, values in log.events():
        if kind == "c":
            alone.add_contact(values[0], values[1], origin=values[2], direction=values[3])
        else:
            alone.add_miss(*values)
    assert alone.estimate.to_dict() == library.sessions[0].estimate.to_dict()


def test_an_object_ruled_out_renews_its_search_only_as_the_contacts_grow(
    potato: at.ObjectModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The notched box touched where the potato is fits badly, so its bank's renewed search is
    due whenever its best pose moves; ruled out, only once the contacts have grown 1.5-fold."""
    box = at.ObjectModel.load("notched-box", scale_to=0.12)
    touches = _touches(potato, 16)
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    searched: list[int] = []
    original = HypothesisFilter._renewed_draws

    def counted(self: HypothesisFilter, like: object, coarse: object, seen: object, *rest: object) -> object:
        searched.append(len(seen))  # type: ignore[arg-type]
        return original(self, like, coarse, seen, *rest)  # type: ignore[arg-type]

    monkeypatch.setattr(HypothesisFilter, "_renewed_draws", counted)
    at_counts = {}
    for ruled_out in (False, True):
        searched.clear()
        bank = HypothesisFilter(box, prior, seed=0)
        for n in range(3, 17):
            bank.update(touches.subset(np.arange(n)), ruled_out=ruled_out)
        at_counts[ruled_out] = list(searched)
    free, held = at_counts[False], at_counts[True]
    assert len(free) > len(held) >= 2, (free, held)
    assert all(b >= 1.5 * a for a, b in itertools.pairwise(held)), held


def test_an_object_ruled_out_keeps_its_bank_until_the_contacts_grow(
    potato: at.ObjectModel, crystal: at.ObjectModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Touched where the potato is, the crystal is ruled out: its bank (and its estimate) is left
    as it is until the contacts have grown 1.5-fold since it last updated (at 12 and 18 of
    20), while the potato's
    updates at every contact and the crystal's evidence is still counted at every update."""
    updates: dict[str, list[tuple[int, bool]]] = {"potato": [], "crystal": []}
    original = HypothesisFilter.update

    def counted(self: HypothesisFilter, touches: object, *, ruled_out: bool = False) -> object:
        updates[self.model.name].append((len(touches), ruled_out))  # type: ignore[arg-type]
        return original(self, touches, ruled_out=ruled_out)  # type: ignore[arg-type]

    monkeypatch.setattr(HypothesisFilter, "update", counted)
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    library = at.LibrarySession([potato, crystal], INITIAL, prior=prior, criterion="dopt", seed=3)
    sensor = SimulatedSensor(potato, TRUTH, NOISE, np.random.default_rng(0))
    seen: list[tuple[int, object, float]] = []
    for n in range(4, 21):
        touch_until(library, sensor, n, NOISE)
        belief = library.estimate
        assert belief is not None
        seen.append((n, library.sessions[1].estimate, float(belief.probabilities[1])))
    assert [n for n, _ in updates["potato"]] == list(range(3, 21))
    held = [n for n, ruled_out in updates["crystal"] if ruled_out]
    assert len(held) >= 2 and len(updates["crystal"]) < len(updates["potato"]), updates["crystal"]
    last = [n for n, _ in updates["crystal"]]
    assert all(b >= 1.5 * a for a, b in itertools.pairwise(last[last.index(held[0]) - 1 :])), last
    # Between its updates the crystal's estimate is the same object; its probability moves.
    frozen = [(a, b) for a, b in itertools.pairwise(seen) if b[0] not in last]
    assert frozen and all(b[1] is a[1] for a, b in frozen)
    assert len({p for _, _, p in seen}) > len(last), seen
    assert all(p < 1e-6 for n, _, p in seen if n >= held[0])


def test_mi_aims_at_the_feature_that_tells_near_twins_apart(potato: at.ObjectModel) -> None:
    top = float(potato.vertices[:, 2].max())
    v, f = clipped(potato.vertices, potato.faces, 0.012)
    cut = at.ObjectModel(v, f, name="potato-clipped")
    # Touches below the cut: nothing they measure differs between the two.
    touches = _touches(potato, 16, seed=2, below=top - 0.025)
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    beliefs = tuple(HypothesisFilter(m, prior, seed=0).update(touches) for m in (potato, cut))
    tie = library_belief(("potato", "potato-clipped"), beliefs)
    assert np.all(tie.probabilities > 0.2), tie.probabilities
    planners = [make_planner(m, "mi", 80, belief="6d", noise=NOISE) for m in (potato, cut)]
    proposal = LibraryPlanner(planners).propose(tie, touches.contacts, np.random.default_rng(0), prior=prior)
    ray = (proposal.origin[None], proposal.direction[None])
    depth = []
    for model, belief in zip((potato, cut), beliefs, strict=True):
        hit = model.cast(*ray, belief.pose)
        depth.append(
            float(np.dot(hit.locations[0] - proposal.origin, proposal.direction)) if hit.hit[0] else 1.0
        )
    # The chosen ray's outcome differs between the objects by more than the noise.
    assert abs(depth[0] - depth[1]) > 3 * NOISE, depth


def test_a_library_session_saves_retracts_and_refuses_as_one(
    tmp_path: Path, potato: at.ObjectModel, crystal: at.ObjectModel
) -> None:
    prior = at.PosePrior(INITIAL, 0.2, 0.02)
    library = at.LibrarySession([potato, crystal], INITIAL, prior=prior, criterion="mi", seed=1)
    sensor = SimulatedSensor(potato, TRUTH, NOISE, np.random.default_rng(4))
    touch_until(library, sensor, 8, NOISE)
    path = library.save(tmp_path / "library.json")
    again = at.LibrarySession.load(path, [potato, crystal])
    assert again.summary() == library.summary()
    assert again.propose().origin.tolist() == library.propose().origin.tolist()
    with pytest.raises(InputError, match=r"LibrarySession\.load"):
        at.TouchSession.load(path)
    # A retraction is every object's.
    before = library.summary()
    library.add_contact(TRUTH.apply(potato.centroid[None])[0] + [0.0, 0.0, 0.05], NOISE)
    library.retract(len(library.contacts) - 1)
    assert library.summary() == before
    assert all(len(s.contacts) == len(library.contacts) for s in library.sessions)
    # A contact the first object takes but the second refuses (too far from its mesh) changes none.
    big = at.ObjectModel(potato.vertices * 4.0, potato.faces, name="big")
    mixed = at.LibrarySession([big, crystal], INITIAL, prior=prior, seed=1)
    for point in crystal.surface_points[:4] @ INITIAL.rotation.T + INITIAL.translation:
        mixed.add_contact(point, NOISE)
    held = mixed.summary()
    far = INITIAL.apply(big.centroid[None])[0] + [0.0, 0.0, 0.3]
    with pytest.raises(InputError, match="from the mesh"):
        mixed.add_contact(far, NOISE)
    assert mixed.summary() == held
    assert [len(s.contacts) for s in mixed.sessions] == [4, 4]
    spec = library.spec
    assert spec.meshes == ("potato", "crystal")
    with pytest.raises(InputError, match="library session"):
        at.TouchSession.from_spec(spec)
    with pytest.raises(InputError, match="distinct names"):
        at.LibrarySession([potato, potato], INITIAL, prior=prior)
    with pytest.raises(InputError, match="twice"):
        at.SessionSpec(mesh="potato,potato", initial_pose=INITIAL)
    assert at.SessionSpec(mesh=["potato", "crystal"], initial_pose=INITIAL).mesh == "potato,crystal"  # type: ignore[arg-type]


def test_the_cli_names_the_object(
    tmp_path: Path, potato: at.ObjectModel, capsys: pytest.CaptureFixture[str]
) -> None:
    touches = _touches(potato, 15, seed=5)
    rows = np.column_stack([touches.contacts, touches.origins, touches.directions])
    csv = tmp_path / "c.csv"
    csv.write_text(
        "x,y,z,ox,oy,oz,dx,dy,dz\n" + "".join(",".join(f"{v:.7f}" for v in r) + "\n" for r in rows)
    )
    pose = tmp_path / "p.json"
    pose.write_text(
        json.dumps({"translation": INITIAL.translation.tolist(), "quaternion": INITIAL.quaternion.tolist()})
    )
    argv = ["estimate", "--mesh", "potato,crystal", "--contacts", str(csv), "--initial-pose", str(pose)]
    assert main([*argv, "--noise", "0.002"]) in (0, 3)
    out = capsys.readouterr().out
    assert out.startswith("object         potato, probability 1.00 (others: crystal 0.00)")
    assert "that the object is right and its pose is within" in out


def test_reproduce_identify_writes_its_rows_and_tables(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "identify"
    argv = ["reproduce", "--identify", "--objects", "potato,crystal", "--runs", "2", "--touches", "6"]
    assert main([*argv, "--out", str(out), "--noise", "0.002"]) == 0
    assert "4 episodes over 2 objects" in capsys.readouterr().out
    import csv

    rows = list(csv.DictReader((out / "identify.csv").open()))
    assert {r["policy"] for r in rows} == {"mi", "random"}
    # Run r touches object r mod 2; every touch from the third has its row.
    assert {(r["run"], r["truth"]) for r in rows} == {("0", "potato"), ("1", "crystal")}
    assert sorted({int(r["touch"]) for r in rows}) == [3, 4, 5, 6]
    for r in rows:
        right = r["object"] == r["truth"]
        assert r["right"] == str(right).lower()
        within = float(r["rotation_error_deg"]) < 5.0 and float(r["position_error_m"]) < 0.005
        assert r["success"] == str(right and within).lower()
        assert 0.0 <= float(r["probability"]) <= 1.0 and float(r["truth_probability"]) <= 1.0
    summary = (out / "identify.md").read_text()
    assert "| mi | 6 | 2 |" in summary and "Reliability of the object probability" in summary
    # The stop rule, against the rows by hand: each run's first row at confidence >= 0.9.
    for policy in ("mi", "random"):
        firsts = []
        for run in ("0", "1"):
            mine = sorted(
                (r for r in rows if (r["policy"], r["run"]) == (policy, run)), key=lambda r: int(r["touch"])
            )
            firsts += [next((r for r in mine if float(r["confidence"]) >= 0.9), None)]
        stopped = [r for r in firsts if r is not None]
        wins = sum(r["success"] == "true" for r in stopped)
        line = next(x for x in summary.splitlines() if x.startswith(f"| {policy} | 0.9 |"))
        assert f"| {len(stopped)}/2 |" in line and (f"| {wins}/{len(stopped)} (" in line or not stopped)
    config = json.loads((out / "config.json").read_text())["identify"]
    assert config["objects"] == ["potato", "crystal"] and config["touches"] == 6
