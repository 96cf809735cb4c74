"""The compiled kernels against NumPy: the k-d tree search, the 4x4 inverse, the TIQF loop."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import activetouch as at
from activetouch.estimation import bank_kernels, tiqf, tiqf_kernels
from activetouch.geometry.quaternion import matrix_from_quaternion
from activetouch.objects import kdtree
from tests.helpers import paper_case
from tests.reference import scipy_tree


def test_tree_search_is_exact(bunny: at.ObjectModel, rng: np.random.Generator) -> None:
    tree = bunny.point_tree
    queries = bunny.surface_points[rng.choice(len(bunny.surface_points), 500)]
    queries = queries + rng.normal(scale=0.02, size=queries.shape)
    queries[:50] = rng.uniform(-1, 1, size=(50, 3))  # far outside the object
    index, dist2 = kdtree.nearest(queries, tree, np.full(500, -1))
    expected, nearest = scipy_tree(bunny).query(queries)
    assert np.allclose(np.sqrt(dist2), expected, rtol=0, atol=1e-15)
    assert np.array_equal(tree.order[index], nearest)
    # A guess (here: a wrong one) changes nothing but the search time.
    index2, _ = kdtree.nearest(queries, tree, np.zeros(500, dtype=np.int64))
    assert np.array_equal(index2, index)


@pytest.mark.parametrize("links", [False, True])
def test_tree_ties_go_to_the_lowest_index_with_any_guess(links: bool) -> None:
    rng = np.random.default_rng(3)
    # A grid queried at cell centres: every query is equidistant from 8 points.
    grid = np.stack(np.meshgrid(*[np.arange(12.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    tree = kdtree.build_tree(grid, np.zeros_like(grid), leaf_size=8)
    if links:
        tree = kdtree.with_links(tree)
        assert len(tree.link_start) == len(grid) + 1
    queries = grid[rng.choice(len(grid), 500)] + 0.5
    full, _ = kdtree.nearest(queries, tree, np.full(len(queries), -1))
    for guess in (full, np.zeros(len(queries), dtype=np.int64), rng.integers(0, len(grid), len(queries))):
        assert np.array_equal(kdtree.nearest(queries, tree, guess)[0], full)
    ties = np.sum((tree.points[None] - queries[:20, None]) ** 2, axis=-1)
    assert np.array_equal(full[:20], [int(np.flatnonzero(t == t.min()).min()) for t in ties])


@pytest.mark.parametrize("shape", ["bunny", "box", "cylinder", "holed-plate"])
def test_the_walk_on_the_delaunay_graph_answers_as_the_tree(shape: str, rng: np.random.Generator) -> None:
    model = at.ObjectModel.load(shape)
    plain = kdtree.build_tree(model.surface_points, model.surface_normals)
    linked = kdtree.with_links(plain)
    assert len(linked.link_start) == len(plain.points) + 1  # flat faces and circles triangulate too
    # Queries on the surface, near it and far off; guesses none, a nearby match, and anywhere.
    n = 20_000
    scale = rng.choice([0.0, 0.0005, 0.005, 0.02, 0.2], size=(n, 1))
    queries = plain.points[rng.integers(0, len(plain.points), n)] + rng.normal(size=(n, 3)) * scale
    near = kdtree.nearest(queries + rng.normal(scale=0.002, size=queries.shape), plain, np.full(n, -1))[0]
    for guess in (np.full(n, -1), near, rng.integers(0, len(plain.points), n)):
        index, dist2 = kdtree.nearest(queries, linked, guess)
        expected_index, expected_dist2 = kdtree.nearest(queries, plain, guess)
        assert np.array_equal(index, expected_index)
        assert np.array_equal(dist2, expected_dist2)


def test_a_model_links_its_tree_after_its_uses_and_a_copy_starts_over() -> None:
    from activetouch.objects import model as model_module

    model = at.ObjectModel.load("potato")
    for _ in range(model_module.LINK_AFTER - 1):
        assert len(model.point_tree.link_start) == 0
    assert len(model.point_tree.link_start) == len(model.surface_points) + 1
    again = pickle.loads(pickle.dumps(model))
    assert len(again.point_tree.link_start) == 0
    again.prepare_search()
    assert np.array_equal(again.point_tree.links, model.point_tree.links)


def test_inv4_matches_numpy(rng: np.random.Generator) -> None:
    for _ in range(50):
        a = rng.normal(size=(4, 4))
        a = a @ a.T + 1e-3 * np.eye(4)
        assert np.allclose(tiqf_kernels._inv4(a) @ a, np.eye(4), atol=1e-9)


@pytest.mark.filterwarnings("ignore::activetouch.CovarianceWarning")
@pytest.mark.parametrize("correspondence", ["plane", "sample"])
@pytest.mark.parametrize("covariance", ["iterated", "carried"])
def test_compiled_loop_equals_numpy_loop(
    potato: at.ObjectModel, correspondence: str, covariance: str
) -> None:
    rng = np.random.default_rng(99)
    # Easy and hard inputs: few noisy contacts stall, many clean ones converge by the steps.
    cases = [paper_case(potato, rng, 20, noise=0.001) for _ in range(8)]
    cases += [paper_case(potato, rng, 6, noise=0.01) for _ in range(8)]
    options = at.TIQFOptions(correspondence=correspondence, covariance_mode=covariance, rho=0.01)
    compiled = [at.register_to_model(potato, c, p, options=options) for _, c, p in cases]
    plain = [_numpy_registration(potato, c, p, options) for _, c, p in cases]
    assert any(r.iterations < options.max_iterations and r.converged for r in compiled)
    for a, b in zip(compiled, plain, strict=True):
        assert a.iterations == b.iterations and a.converged == b.converged
        assert np.allclose(a.quaternion, b.quaternion, atol=1e-9)
        assert np.allclose(a.translation, b.translation, atol=1e-9)
        assert np.allclose(a.quaternion_covariance, b.quaternion_covariance, rtol=1e-6, atol=1e-9)
        assert np.allclose(a.model_points, b.model_points, atol=1e-9)
        assert a.residual == pytest.approx(b.residual, rel=1e-9, abs=1e-12)


def test_both_paths_fail_loudly_on_a_collapsed_update(
    potato: at.ObjectModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    contacts = potato.surface_points[:10] * 1e160  # beyond any workspace
    with pytest.raises(at.InputError, match="beyond any workspace"):
        at.register_to_model(potato, contacts, at.Pose.identity())
    # Inside the loop: a NaN state must raise, not return the previous state as a result.
    scene = potato.surface_points[:10] + 0.01
    tree = potato.point_tree
    i = np.arange(9, dtype=np.int64)
    out = tiqf_kernels.tiqf_loop(
        scene,
        i,
        i + 1,
        np.array([1.0, 0, 0, 0]),
        np.zeros(3),
        np.eye(4) * 1e4,
        np.nan,
        False,
        100,
        1e-4,
        1e-5,
        True,
        tree,
        np.ones(9),
        1e-3,
        5,
    )
    assert not np.isfinite(out[-1]) and out[6] is False
    with pytest.raises(at.NumericalError, match="non-finite"):
        tiqf._check_state(np.asarray(out[-1]), out[2], at.TIQFOptions(), out[5])
    monkeypatch.setattr(
        tiqf.quaternion_filter,
        "update_information",
        lambda *a: (np.full(4, np.nan), np.full((4, 4), np.nan), np.array(np.nan)),
    )
    with pytest.raises(at.NumericalError, match="non-finite"):
        _numpy_registration(potato, scene, at.Pose.identity(), at.TIQFOptions())


def _numpy_registration(
    model: at.ObjectModel, scene: np.ndarray, initial: at.Pose, options: at.TIQFOptions
) -> at.RegistrationResult:
    """The registration loop in NumPy (``tiqf._run`` with SciPy's closest points): the reference."""

    def correspond(x: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return model.closest_points((scene - t) @ matrix_from_quaternion(x), method=options.correspondence)

    x, t, cov, matched, iterations, converged = tiqf._run(scene, initial, correspond, options)
    residual = float(np.mean(correspond(x, t)[1]))
    return at.RegistrationResult(x, t, cov, iterations, converged, residual, matched)


@pytest.mark.parametrize("patience", [0, 2])
def test_refinement_bookkeeping_matches_numpy(patience: int, rng: np.random.Generator) -> None:
    from tests.reference import lm_accept

    count, n = 40, 7

    def bank(size: int) -> dict[str, np.ndarray]:
        return {
            "rot": rng.normal(size=(size, 3, 3)),
            "u": rng.normal(size=(size, 3)),
            "cost": rng.uniform(0.0, 60.0, size),
            "a": rng.normal(size=(size, 6, 6)),
            "b": rng.normal(size=(size, 6)),
            "matches": rng.integers(0, 100, (size, n)),
        }

    ours = bank(count) | {
        "damping": 10.0 ** rng.uniform(-10, 10, count),
        "rejected": rng.integers(0, 4, count),
        "last_step": rng.uniform(size=count),
    }
    schedule = bank_kernels.DampingSchedule(3.0, 4.0, 1e-9, 1e9, patience, 20.0)
    active = np.sort(rng.choice(count, 25, replace=False))
    trial = bank(len(active)) | {"size": rng.uniform(size=len(active))}
    theirs = {key: value.copy() for key, value in ours.items()}
    state = bank_kernels.LMState(*(ours[key] for key in bank_kernels.LMState._fields))
    got, finite = bank_kernels.lm_accept(
        active,
        *(trial[key] for key in ("rot", "u", "cost", "a", "b", "matches", "size")),
        state,
        schedule,
    )
    expected = lm_accept(active, trial, theirs, tuple(schedule))
    assert finite and np.array_equal(got, expected)
    assert 0 < len(expected) < count if patience else len(expected) == count
    for key in bank_kernels.LMState._fields:
        assert np.array_equal(ours[key], theirs[key]), key
    ours["cost"][3] = np.nan
    assert not bank_kernels.lm_accept(active[:0], *(trial[key][:0] for key in trial), state, schedule)[1]
