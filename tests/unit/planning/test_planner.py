from __future__ import annotations

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.estimation import quaternion_filter as _filter
from activetouch.estimation.quaternion_filter import pseudo_measurement_matrix
from activetouch.planning import criteria
from activetouch.planning.candidates import box_rays
from activetouch.planning.options import PlannerOptions
from activetouch.planning.planner import NextBestTouch, RandomTouch, make_planner
from tests.helpers import paper_case

CRITERIA = ["kl", "renyi", "fisher", "bhattacharyya", "wasserstein"]


@pytest.fixture(scope="module")
def situation(potato: at.ObjectModel) -> tuple[at.RegistrationResult, np.ndarray]:
    rng = np.random.default_rng(3)
    _, contacts, initial = paper_case(potato, rng, 6, noise=0.002)
    return at.register_to_model(potato, contacts, initial), contacts


def test_box_rays_start_on_the_faces_and_point_inwards(rng: np.random.Generator) -> None:
    bounds = np.array([[-0.1, -0.05, -0.02], [0.1, 0.05, 0.02]])
    pose = at.Pose(np.array([0.9, 0.1, -0.3, 0.2]), np.array([0.5, 0.2, -0.1]))
    origins, directions = box_rays(bounds, 0.005, pose, 60_000, rng)
    local_o, local_d = pose.inverse_apply(origins), directions @ pose.rotation
    lo, hi = bounds[0] - 0.005, bounds[1] + 0.005
    assert np.allclose(np.linalg.norm(directions, axis=1), 1)
    axis = np.argmax(np.abs(local_d), axis=1)
    on_lo = np.isclose(local_o[np.arange(len(axis)), axis], lo[axis])
    on_hi = np.isclose(local_o[np.arange(len(axis)), axis], hi[axis])
    assert np.all(on_lo ^ on_hi)
    # Inward: from the low face the ray travels +axis, from the high face -axis.
    assert np.all(np.sign(local_d[np.arange(len(axis)), axis]) == np.where(on_lo, 1, -1))
    assert np.all((local_o >= lo - 1e-12) & (local_o <= hi + 1e-12))
    size = hi - lo
    area = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    freq = np.bincount(axis, minlength=3) / len(axis)
    expected = area / area.sum()
    assert np.allclose(freq, expected, atol=4 * np.sqrt(expected * (1 - expected) / len(axis)))


def test_box_faces_are_numpys_choice_from_the_same_stream() -> None:
    # box_rays spells out Generator.choice with face areas as p: the same faces and
    # the same stream afterwards, so candidates (and rows) do not depend on it.
    bounds = np.array([[-0.1, -0.05, -0.02], [0.1, 0.05, 0.02]])
    lo, hi = bounds[0] - 0.005, bounds[1] + 0.005
    size = hi - lo
    areas = np.repeat([size[1] * size[2], size[0] * size[2], size[0] * size[1]], 2)
    for count in (1, 5, 2200):
        ours, theirs = np.random.default_rng(count), np.random.default_rng(count)
        _, directions = box_rays(bounds, 0.005, at.Pose.identity(), count, ours)
        face = theirs.choice(6, size=count, p=areas / areas.sum())
        theirs.random((count, 3))
        axis = np.argmax(np.abs(directions), axis=1)
        positive = directions[np.arange(count), axis] < 0
        assert np.array_equal(2 * axis + positive, face)
        assert ours.random() == theirs.random()


def test_box_rays_are_the_numpy_expressions_bit_for_bit() -> None:
    from tests import reference

    flat = np.array([[-0.1, -0.05, 0.0], [0.1, 0.05, 0.0]])  # a face of zero area without margin
    for trial, bounds in enumerate([np.array([[-0.1, -0.05, -0.02], [0.1, 0.05, 0.02]]), flat] * 3):
        pose = at.Pose.from_rotvec([0.3 * trial, -0.2, 0.1], [0.01, -0.02, 0.3])
        margin = 0.0 if trial < 2 else 0.005
        for count in (1, 7, 2200):
            ours, theirs = np.random.default_rng([trial, count]), np.random.default_rng([trial, count])
            o, d = box_rays(bounds, margin, pose, count, ours)
            o_ref, d_ref = reference.box_rays(bounds, margin, pose.rotation, pose.translation, count, theirs)
            assert np.array_equal(o, o_ref) and np.array_equal(d, d_ref)
            assert ours.random() == theirs.random()


def test_the_shortlist_is_the_head_of_a_stable_sort() -> None:
    from activetouch.planning.hits import HitRule

    rng = np.random.default_rng(3)
    for trial in range(400):
        rule = HitRule(shortlist=int(rng.integers(1, 40)))
        n = int(rng.integers(1, 120))
        # Heavy ties (a few distinct values) in half the trials, -inf scores in some.
        scores = rng.integers(0, 4, n).astype(float) if trial % 2 else rng.normal(size=n)
        if trial % 3 == 0:
            scores[rng.random(n) < 0.3] = -np.inf
        expected = np.argsort(-scores, kind="stable")[: rule.shortlist]
        np.testing.assert_array_equal(rule.shortlisted(scores), expected)


def test_the_hit_test_casts_the_rays_numpy_moves_and_gets_their_hits(potato: at.ObjectModel) -> None:
    from activetouch.geometry.linalg import symmetrize
    from activetouch.planning import hits
    from tests import reference

    rng = np.random.default_rng(5)
    pose = at.Pose(np.array([0.8, -0.2, 0.5, 0.1]), np.array([0.3, -0.1, 0.2]))
    origins, directions = box_rays(potato.bounds, 0.01, pose, 40, rng)
    args = (pose.rotation, pose.translation, potato.centroid, origins, directions)
    partial = 0
    for _ in range(60):
        # Rotation s.d. up to 30 deg, position up to 30 mm, correlated.
        scale = np.repeat([rng.uniform(0.01, 0.5), rng.uniform(1e-4, 0.03)], 3)[:, None]
        root = rng.normal(size=(6, 6)) * scale
        cov = root @ root.T
        samples = int(rng.integers(1, 24))
        e = rng.normal(size=(samples, 6)) @ np.linalg.cholesky(cov).T
        expected = reference.rays_at_draws(e, *args)
        for ours, theirs in zip(hits._rays_at_draws(e, *args), expected, strict=True):
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-14)
        # The whole test against the NumPy chain from the same draws: the same share of hits.
        key = np.concatenate([pose.quaternion, pose.translation, cov.ravel()]).tobytes()
        chol = np.linalg.cholesky(symmetrize(cov) + hits.CHOLESKY_JITTER * np.eye(6))
        drawn = np.random.default_rng(np.frombuffer(key, np.uint32)).standard_normal((samples, 6)) @ chol.T
        hit = potato.first_triangles(*reference.rays_at_draws(drawn, *args)) >= 0
        q = hits.hit_probability(potato, pose, cov, origins, directions, samples)
        np.testing.assert_array_equal(q, hit.reshape(samples, -1).mean(axis=0))
        partial += int(np.count_nonzero((q > 0) & (q < 1)))
    assert partial > 100  # many rays hit at some draws and miss at others


def test_candidates_hit_the_mesh_at_the_estimate(potato: at.ObjectModel, situation: tuple) -> None:
    estimate, _ = situation
    planner = NextBestTouch(potato, n_candidates=300)
    a = planner.candidates(estimate.pose, np.random.default_rng(0))
    b = planner.candidates(estimate.pose, np.random.default_rng(0))
    assert len(a) == 300 and a.drawn >= 300
    assert np.array_equal(a.origins, b.origins)
    hits = potato.intersect(a.origins, a.directions, pose=estimate.pose)
    assert hits.hit.all()
    assert np.allclose(hits.locations, a.contacts, atol=1e-9)
    assert np.allclose(potato.distance_to_surface(a.contacts, estimate.pose, method="exact"), 0, atol=1e-9)
    assert np.allclose(estimate.pose.apply(a.model_points), a.contacts)


@pytest.mark.parametrize("criterion", CRITERIA)
@pytest.mark.parametrize("pairing", ["consecutive", "all"])
def test_batched_lookahead_equals_a_loop_of_plain_updates(
    potato: at.ObjectModel, situation: tuple, criterion: str, pairing: str
) -> None:
    estimate, contacts = situation
    options = at.TIQFOptions(pairing=pairing)
    planner = NextBestTouch(potato, criterion, n_candidates=60, tiqf_options=options)
    proposal = planner.propose(estimate, contacts, np.random.default_rng(1))
    cands = proposal.candidates
    partners = [len(contacts) - 1] if pairing == "consecutive" else list(range(len(contacts)))
    scores = []
    fn = criteria.get_criterion(criterion)
    for k in range(len(cands)):
        h = pseudo_measurement_matrix(
            cands.contacts[k] - contacts[partners], cands.model_points[k] - estimate.model_points[partners]
        )
        x, cov, _ = _filter.update_covariance(
            estimate.quaternion, estimate.quaternion_covariance, h, options.rho
        )
        x_info, cov_info, _ = _filter.update_information(
            estimate.quaternion, estimate.quaternion_covariance, h, options.rho
        )
        assert np.allclose(x, x_info, atol=1e-9) and np.allclose(cov, cov_info, atol=1e-9 * np.abs(cov).max())
        x = at.geometry.quaternion.align_sign(x, estimate.quaternion)
        scores.append(float(fn(x, cov, estimate.quaternion, estimate.quaternion_covariance)))
    assert np.allclose(proposal.scores, scores, rtol=1e-9, atol=1e-12)
    assert proposal.index == int(np.argmax(scores))
    assert proposal.score == pytest.approx(max(scores))
    assert np.array_equal(proposal.origin, cands.origins[proposal.index])
    assert set(proposal.timings) == {"sampling", "raycast", "lookahead", "scoring", "hits"}


def test_iterated_lookahead_equals_per_candidate_registration(
    potato: at.ObjectModel, situation: tuple
) -> None:
    estimate, contacts = situation
    planner = NextBestTouch(potato, "kl", n_candidates=12, options=PlannerOptions(lookahead_iterations=3))
    cands = planner.candidates(estimate.pose, np.random.default_rng(2))
    look = planner.scoring.lookahead(estimate, contacts, cands)
    means, covs = look.post_mean, look.post_cov
    for k in range(len(cands)):
        augmented = np.vstack([contacts, cands.contacts[k]])
        ref = at.register_to_model(
            potato, augmented, estimate.pose, max_iterations=3, rotation_tol=1e-300, translation_tol=1e-300
        )
        assert ref.iterations == 3
        assert np.allclose(at.geometry.quaternion.align_sign(ref.quaternion, means[k]), means[k], atol=1e-9)
        assert np.allclose(ref.quaternion_covariance, covs[k], rtol=1e-7, atol=1e-9)


def test_random_policy_is_uniform_and_seeded(potato: at.ObjectModel, situation: tuple) -> None:
    estimate, contacts = situation
    planner = RandomTouch(potato, n_candidates=5)
    picks = [planner.propose(estimate, contacts, np.random.default_rng(s)).index for s in range(2000)]
    counts = np.bincount(picks, minlength=5)
    assert counts.min() > 330 and counts.max() < 470
    again = planner.propose(estimate, contacts, np.random.default_rng(7))
    first = planner.propose(estimate, contacts, np.random.default_rng(7))
    assert again.index == first.index and np.array_equal(again.origin, first.origin)
    assert again.criterion == "random" and np.all(again.scores == 0)
    # A sibling of the planner, not a criterion: the planner refuses the name.
    assert not isinstance(planner, NextBestTouch)
    with pytest.raises(at.InputError, match="RandomTouch"):
        NextBestTouch(potato, "random")


def test_scores_finite_when_nearly_converged(bunny: at.ObjectModel) -> None:
    rng = np.random.default_rng(0)
    true = at.Pose.identity()
    contacts = bunny.surface_points[rng.choice(len(bunny.surface_points), 60, replace=False)]
    estimate = at.register_to_model(bunny, contacts, true)
    for criterion in CRITERIA:
        for tangent in (False, True):
            proposal = NextBestTouch(bunny, criterion, 200, options=PlannerOptions(tangent=tangent)).propose(
                estimate, contacts, rng
            )
            assert np.all(np.isfinite(proposal.scores)) and np.ptp(proposal.scores) > 0, (criterion, tangent)


def test_scores_finite_on_a_symmetric_object(rng: np.random.Generator) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    model = at.ObjectModel(sphere.vertices, sphere.faces, name="sphere")
    contacts = model.surface_points[rng.choice(len(model.surface_points), 8, replace=False)]
    estimate = at.register_to_model(model, contacts, at.Pose.identity())
    for criterion in CRITERIA:
        proposal = NextBestTouch(model, criterion, 100).propose(estimate, contacts, rng)
        assert np.all(np.isfinite(proposal.scores)), criterion


def test_constraints(potato: at.ObjectModel, situation: tuple) -> None:
    estimate, contacts = situation
    upward = [((0.0, 0.0, 1.0), np.pi / 2)]
    planner = make_planner(potato, "dopt", 100, forbidden_directions=upward)
    cands = planner.candidates(estimate.pose, np.random.default_rng(0))
    assert np.all(cands.directions[:, 2] <= 1e-12)
    centre = estimate.translation
    box = (centre - np.array([1, 1, 0.0]), centre + np.array([1, 1, 1.0]))
    cands = make_planner(potato, "dopt", 50, workspace=box).candidates(
        estimate.pose, np.random.default_rng(0)
    )
    assert np.all(cands.origins[:, 2] >= centre[2])
    everything = [((1.0, 0, 0), np.pi)]
    with pytest.raises(at.PlanningError, match="only 0 of 10 candidate rays hit"):
        make_planner(potato, "dopt", 10, forbidden_directions=everything).propose(
            estimate, contacts, np.random.default_rng(0)
        )


def test_bad_planner_input(potato: at.ObjectModel, situation: tuple) -> None:
    estimate, contacts = situation
    with pytest.raises(at.InputError, match="unknown criterion 'entropy'"):
        NextBestTouch(potato, "entropy")
    with pytest.raises(at.InputError, match="unknown policy"):
        make_planner(potato, "greedy")
    planner = NextBestTouch(potato, n_candidates=10)
    with pytest.raises(at.InputError, match=r"numpy\.random\.Generator"):
        planner.propose(estimate, contacts, 42)  # type: ignore[arg-type]
    with pytest.raises(at.InputError, match="must be the 6 points the estimate registered"):
        planner.propose(estimate, contacts[:4], np.random.default_rng(0))
    with pytest.raises(at.InputError, match="n_candidates must be an integer >= 1"):
        NextBestTouch(potato, n_candidates=0)
    with pytest.raises(at.InputError, match="workspace lo must be below hi"):
        make_planner(potato, "dopt", workspace=(np.ones(3), np.zeros(3)))
    with pytest.raises(at.InputError, match="half angle"):
        make_planner(potato, "dopt", forbidden_directions=[((0, 0, 1), 4.0)])


def test_the_planner_takes_its_sampler_and_options(potato: at.ObjectModel, situation: tuple) -> None:
    estimate, contacts = situation
    upward = [((0.0, 0.0, 1.0), np.pi / 2)]
    sampler = at.CandidateSampler(potato, 40, forbidden_directions=upward)
    planner = NextBestTouch(potato, "kl", 40, options=PlannerOptions(alpha=0.5), sampler=sampler)
    assert planner.sampler is sampler and planner.alpha == 0.5
    # make_planner's flat keywords build the same planner: the same proposal from the same stream.
    flat = make_planner(potato, "kl", 40, alpha=0.5, forbidden_directions=upward)
    a = planner.propose(estimate, contacts, np.random.default_rng(3))
    b = flat.propose(estimate, contacts, np.random.default_rng(3))
    assert np.array_equal(a.origin, b.origin) and a.score == b.score
    other = at.ObjectModel.load("crystal")
    with pytest.raises(at.InputError, match="sampler must be"):
        NextBestTouch(potato, sampler=at.CandidateSampler(other, 100))
    with pytest.raises(at.InputError, match="n_candidates is the sampler's"):
        NextBestTouch(potato, n_candidates=10, sampler=sampler)
    with pytest.raises(at.InputError, match="unknown planner option"):
        make_planner(potato, "dopt", nois=0.002)
    with pytest.raises(at.InputError, match="noise must be a positive"):
        NextBestTouch(potato, noise=-1.0)
    # What the caller gives is not among the options: the error says where it goes.
    with pytest.raises(
        at.InputError, match="noise is not a planner option: the contact noise is the session's"
    ):
        PlannerOptions.build(noise=0.002)
    with pytest.raises(at.InputError, match="give where candidates come from in one place"):
        NextBestTouch(
            potato, "kl", 40, sampler=sampler, options=PlannerOptions.build(workspace=((0, 0, 0), (1, 1, 1)))
        )


def test_an_edge_margin_keeps_the_candidates_away_from_edges(rng: np.random.Generator) -> None:
    from activetouch.planning.candidates import MIN_KEPT_SHARE, Candidates, CandidateSampler, away_from_edges

    box = at.ObjectModel.load("box", scale_to=0.15)
    sampler = CandidateSampler(box, 400)
    pose = at.Pose.identity()
    every = sampler.draw(pose, np.random.default_rng(1))
    kept = sampler.draw(pose, np.random.default_rng(1), edge_margin=0.004)
    distance = box.edge_distance(every.model_points)
    far = distance >= 0.004
    assert 0 < far.sum() < len(every)  # some were near an edge
    assert np.array_equal(kept.origins, every.origins[far])
    # A margin no candidate meets keeps the farthest fifth: the candidates within the
    # edge distances' reach, and a margin beyond the farthest of them.
    near = np.flatnonzero(np.isfinite(distance))
    within = Candidates(
        *(
            a[near]
            for a in (every.origins, every.directions, every.contacts, every.model_points, every.normals)
        ),
        every.drawn,
    )
    few = away_from_edges(box, within, float(distance[near].max()) + 1e-6)
    assert len(few) == int(np.ceil(MIN_KEPT_SHARE * len(within)))
    assert box.edge_distance(few.model_points).min() >= np.sort(distance[near])[-len(few)]
    # The planner's margin is in the contact noise's s.d., and only for the point probe.
    options = PlannerOptions(edge_margin=2.0)
    planner = NextBestTouch(box, "dopt", 50, options=options, noise=0.002)
    assert planner.edge_margin == pytest.approx(0.004)
    assert NextBestTouch(box, "dopt", 50, options=options, noise=0.002, probe_radius=0.005).edge_margin == 0.0
    contacts = box.surface_points[rng.choice(len(box.surface_points), 8, replace=False)]
    estimate = at.register_to_model(box, contacts, pose)
    proposal = planner.propose(estimate, contacts, np.random.default_rng(2))
    assert box.edge_distance(proposal.candidates.model_points).min() >= 0.004
    assert box.edge_distance(estimate.pose.inverse_apply(proposal.predicted_contact[None]))[0] >= 0.004


@pytest.mark.parametrize("bad", [-1.0, True, "2", 1000.0])
def test_an_edge_margin_is_a_number_of_noise_sds(bad: object) -> None:
    with pytest.raises(at.InputError, match="edge_margin"):
        PlannerOptions(edge_margin=bad)  # type: ignore[arg-type]
