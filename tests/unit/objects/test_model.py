from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.geometry.quaternion import quaternion_from_rotation
from activetouch.objects import grid, kdtree, raycast


def _box_model(**kwargs: object) -> at.ObjectModel:
    box = trimesh.creation.box(extents=(0.2, 0.1, 0.05))
    return at.ObjectModel(box.vertices, box.faces, name="box", **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("suffix", ["ply", "obj", "stl", "off", "glb"])
def test_loads_every_format_trimesh_reads(tmp_path: Path, potato: at.ObjectModel, suffix: str) -> None:
    path = tmp_path / f"potato.{suffix}"
    trimesh.Trimesh(potato.vertices, potato.faces).export(path)
    model = at.ObjectModel.from_file(path)
    assert model.name == "potato"
    assert np.allclose(model.extents, potato.extents, atol=1e-6)
    assert model.area == pytest.approx(potato.area, rel=1e-5)


def test_scale_to_sets_the_longest_side(tmp_path: Path) -> None:
    path = tmp_path / "big.stl"
    trimesh.creation.box(extents=(40.0, 20.0, 10.0)).export(path)
    model = at.ObjectModel.load(path, scale_to=0.15)
    assert np.allclose(model.extents, [0.15, 0.075, 0.0375])


def test_the_test_bunny_keeps_the_scans_size(bunny: at.ObjectModel) -> None:
    # The decimated copy keeps the original's bounding box (0.156 x 0.154 x 0.121 m).
    assert bunny.name == "bunny"
    assert np.allclose(bunny.extents, [0.156, 0.154, 0.121], atol=2e-3)
    assert len(bunny.faces) == 20_834


def test_surface_sample_is_seeded_and_on_the_surface(potato: at.ObjectModel) -> None:
    again = at.ObjectModel(potato.vertices, potato.faces)
    other = at.ObjectModel(potato.vertices, potato.faces, sample_seed=1)
    assert np.array_equal(again.surface_points, potato.surface_points)
    assert not np.array_equal(other.surface_points, potato.surface_points)
    _, exact, _ = trimesh.proximity.closest_point(potato.mesh, potato.surface_points[:500])
    assert np.max(exact) < 1e-9


def test_closest_points_methods_agree(potato: at.ObjectModel, rng: np.random.Generator) -> None:
    queries = potato.surface_points[:300] + rng.normal(scale=0.003, size=(300, 3))
    _, exact = potato.closest_points(queries, method="exact")
    _, plane = potato.closest_points(queries, method="plane")
    _, sample = potato.closest_points(queries, method="sample")
    spacing = np.sqrt(potato.area / potato.n_samples)
    assert np.all(sample >= exact - 1e-12)
    assert np.max(sample - exact) < 2 * spacing
    assert np.median(np.abs(plane - exact)) < 0.1 * np.median(sample - exact)


@pytest.mark.parametrize("error_m", [0.0002, 0.002, 0.01, 0.05])
def test_nearest_vertex_distance_is_scipys(
    bunny: at.ObjectModel, rng: np.random.Generator, error_m: float
) -> None:
    # ADI's search: vertices moved by small, large and absurd pose errors (the grid
    # answers most of the first, the tree the others), and points far outside.
    from scipy.spatial import cKDTree

    index = np.sort(rng.choice(len(bunny.vertices), 3000, replace=False))
    pose = at.Pose.from_rotvec(rng.normal(scale=error_m * 5, size=3), rng.normal(scale=error_m, size=3))
    moved = pose.apply(bunny.vertices[index])
    moved[:20] = rng.uniform(-1.0, 1.0, size=(20, 3))
    exact = cKDTree(bunny.vertices).query(moved)[0]
    found = bunny.nearest_vertex_distance(moved)
    assert np.allclose(found, exact, rtol=0, atol=1e-12)
    # Bit for bit the k-d tree's own answer, wherever the grid took it.
    tree = kdtree.build_tree(bunny.vertices, np.zeros_like(bunny.vertices))
    by_grid = grid.nearest_distance2(moved, grid.build_grid(bunny.vertices), tree)
    assert np.array_equal(by_grid, kdtree.nearest(moved, tree, np.full(len(moved), -1))[1])
    assert np.mean(exact > 0) > 0.9


@pytest.mark.parametrize("name", ["potato", "crystal"])
def test_compiled_hit_geometry_is_numpys_bit_for_bit(name: str, rng: np.random.Generator) -> None:
    # The estimators' rows depend on every bit of every predicted contact.
    from tests.reference import first_hits

    model = at.ObjectModel.load(name, n_samples=1000)
    intersector, triangles, normals = model._ray_data()
    origins = model.centroid + rng.normal(scale=0.3, size=(20_000, 3))
    directions = model.vertices[rng.integers(0, len(model.vertices), 20_000)] - origins
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    ours = model.cast(origins, directions)
    theirs = first_hits(intersector, triangles, normals, origins, directions)
    assert 0.5 < ours.hit.mean() < 1.0
    assert np.array_equal(ours.triangles, theirs.triangles)
    assert np.array_equal(ours.distances, theirs.distances)
    assert np.array_equal(ours.locations, theirs.locations, equal_nan=True)


def test_box_hits_are_exact_and_in_ray_order() -> None:
    model = _box_model()
    origins = np.array([[0.0, 0.0, 1.0], [0.5, 0.5, 1.0], [0.05, 0.02, -1.0], [1.0, 0.01, 0.0]])
    directions = np.array([[0, 0, -1.0], [0, 0, -1.0], [0, 0, 2.0], [-1.0, 0, 0]])
    hits = model.intersect(origins, directions)
    assert hits.hit.tolist() == [True, False, True, True]
    assert np.allclose(hits.locations[0], [0, 0, 0.025])
    assert np.allclose(hits.distances[[0, 2, 3]], [0.975, 0.975, 0.9])
    assert np.allclose(hits.locations[2], [0.05, 0.02, -0.025])
    assert np.allclose(hits.locations[3], [0.1, 0.01, 0.0])
    assert np.isnan(hits.locations[1]).all() and hits.triangles[1] == -1 and np.isinf(hits.distances[1])


def test_posed_rays_equal_a_transformed_mesh(potato: at.ObjectModel, rng: np.random.Generator) -> None:
    pose = at.Pose(quaternion_from_rotation(Rotation.random(random_state=3)), np.array([0.3, -0.2, 0.1]))
    moved = at.ObjectModel(pose.apply(potato.vertices), potato.faces)
    origins = pose.translation + rng.normal(size=(300, 3)) * 0.2
    directions = pose.translation - origins + rng.normal(scale=0.03, size=(300, 3))
    a = potato.intersect(origins, directions, pose=pose)
    b = moved.intersect(origins, directions)
    assert np.array_equal(a.hit, b.hit) and a.hit.mean() > 0.3
    assert np.allclose(a.locations[a.hit], b.locations[b.hit], atol=1e-6)


def test_rays_in_many_frames_are_numpys_products_and_hit_the_same_triangles(
    potato: at.ObjectModel, rng: np.random.Generator
) -> None:
    rot = Rotation.random(40, random_state=4).as_matrix()
    u = potato.centroid + rng.normal(scale=0.01, size=(40, 3))
    origins = potato.centroid + Rotation.random(250, random_state=6).apply([0.2, 0, 0])
    directions = potato.centroid + rng.normal(scale=0.02, size=(250, 3)) - origins
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    local_o, local_d = raycast.rays_in_frames(rot, u, potato.centroid, origins, directions)
    trans = u - rot @ potato.centroid
    expected_o = np.matmul(origins[None] - trans[:, None], rot).reshape(-1, 3)
    expected_d = np.matmul(np.broadcast_to(directions, (40, 250, 3)), rot).reshape(-1, 3)
    np.testing.assert_allclose(local_o, expected_o, rtol=0, atol=1e-15)
    np.testing.assert_allclose(local_d, expected_d, rtol=0, atol=1e-15)
    tri = potato.first_triangles(local_o, local_d)
    assert 0.3 < np.mean(tri >= 0) < 0.95
    np.testing.assert_array_equal(tri, potato.first_triangles(expected_o, expected_d))


@pytest.mark.skipif("embree" not in raycast.available_backends(), reason="embreex not installed here")
@pytest.mark.parametrize("name", ["potato", "crystal"])
def test_both_backends_give_the_same_hits(name: str, rng: np.random.Generator) -> None:
    # The pure-NumPy backend takes ~10 s for 2000 rays on the bunny: the small objects suffice.
    triangle = at.ObjectModel.load(name, ray_backend="triangle", n_samples=1000)
    embree = at.ObjectModel.load(name, ray_backend="embree", n_samples=1000)
    centre = triangle.vertices.mean(axis=0)
    origins = centre + Rotation.random(2000, random_state=5).apply([0.3, 0, 0])
    directions = centre + rng.normal(scale=0.03, size=(2000, 3)) - origins
    a = triangle.intersect(origins, directions)
    b = embree.intersect(origins, directions)
    assert 0.3 < a.hit.mean() < 0.95
    # Embree works in float32: a ray grazing an edge may pick the neighbour face.
    assert np.mean(a.hit == b.hit) > 0.998
    both = a.hit & b.hit
    close = np.linalg.norm(a.locations[both] - b.locations[both], axis=1) < 1e-6
    assert close.mean() > 0.995


@pytest.mark.skipif("embree" not in raycast.available_backends(), reason="embreex not installed here")
@pytest.mark.parametrize("name", ["potato", "crystal"])
def test_direct_embree_calls_pick_trimeshs_triangles(name: str, rng: np.random.Generator) -> None:
    # The caster calls embreex without trimesh's wrapper; trimesh's own Embree
    # intersector is the independent reference, bit for bit: the estimates' rows
    # depend on every triangle.
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    model = at.ObjectModel.load(name, ray_backend="embree", n_samples=1000)
    caster = raycast.make_intersector(model.mesh, "embree")
    assert isinstance(caster, raycast.EmbreeCaster)
    reference = RayMeshIntersector(model.mesh)
    centre = model.vertices.mean(axis=0)
    origins = centre + rng.normal(scale=0.2, size=(50_000, 3))
    aims = model.vertices[rng.integers(0, len(model.vertices), 50_000)]
    aims = aims + rng.normal(scale=0.003, size=aims.shape)
    directions = aims - origins
    directions[:10] *= 7.0  # not unit: both normalise
    ours = caster.intersects_first(origins, directions)
    theirs = reference.intersects_first(origins, directions)
    assert 0.5 < np.mean(theirs >= 0) < 0.99
    assert np.array_equal(ours, theirs)


def test_rays_reach_embree_as_trimesh_prepares_them(rng: np.random.Generator) -> None:
    # The compiled conversion, bit for bit NumPy's: unit, long, axis-aligned (with
    # rounding noise), tiny and zero directions.
    from tests.reference import embree_rays

    n = 50_000
    origins = rng.normal(scale=0.3, size=(n, 3))
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    directions[:1000] *= rng.uniform(0.0, 10.0, (1000, 1))
    axis = np.eye(3)[rng.integers(0, 3, 1000)] * rng.choice([-1.0, 1.0], (1000, 1))
    directions[1000:2000] = axis + rng.normal(scale=1e-17, size=(1000, 3))
    directions[2000:2100] = rng.normal(scale=1e-7, size=(100, 3))
    directions[2100:2110] = 0.0
    directions[2110:3000, 0] = rng.normal(scale=1e-20, size=890)
    shift, scale = np.array([-0.07, 0.05, -0.06]), 100.0 / 0.21
    ours = raycast._embree_rays(origins, directions, shift, scale)
    theirs = embree_rays(origins, directions, shift, scale)
    for a, b in zip(ours, theirs, strict=True):
        assert a.dtype == b.dtype == np.float32
        assert np.array_equal(a, b)


def test_requested_backend_that_is_missing_names_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(raycast, "available_backends", lambda: ("triangle",))
    with pytest.raises(at.BackendError, match="pip install embreex"):
        _box_model(ray_backend="embree")
    assert _box_model(ray_backend="auto").ray_backend == "triangle"
    with pytest.raises(at.InputError, match="ray_backend must be"):
        _box_model(ray_backend="optix")


def test_pickles_without_acceleration_structures(bunny: at.ObjectModel) -> None:
    bunny.intersect(np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0]]))
    bunny.closest_points(np.zeros((1, 3)))
    blob = pickle.dumps(bunny)
    arrays = (
        bunny.vertices.nbytes
        + bunny.faces.nbytes
        + bunny.surface_points.nbytes
        + bunny.surface_normals.nbytes
    )
    assert len(blob) < arrays + 100_000
    clone = pickle.loads(blob)
    assert clone._point_tree is None and clone._ray_cache is None
    origins, directions = np.array([[-0.02, 0.1, 0.5]]), np.array([[0.0, 0.0, -1.0]])
    assert np.array_equal(
        clone.intersect(origins, directions).locations, bunny.intersect(origins, directions).locations
    )


@pytest.mark.parametrize(
    ("vertices", "faces", "match"),
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "at least 3 vertices"),
        (np.eye(3), np.zeros((0, 3), int), r"faces must have shape \(f, 3\) with f >= 1"),
        (np.eye(4)[:, :3], [[0, 1, 2, 3]], "triangles.*4 vertices"),
        (np.eye(3), [[0, 1, 5]], "index vertices 0..2"),
        (np.eye(3), [[0.0, 1.0, 2.0]], "integer"),
        (np.eye(3) * np.nan, [[0, 1, 2]], "non-finite"),
        (np.zeros((3, 3)), [[0, 1, 2]], "non-zero area"),
    ],
)
def test_bad_meshes(vertices: object, faces: object, match: str) -> None:
    with pytest.raises(at.MeshError, match=match):
        at.ObjectModel(vertices, faces)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(at.MeshError, match="does not exist"):
        at.ObjectModel.from_file(tmp_path / "missing.ply")
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01 not a mesh")
    with pytest.raises(at.MeshError, match=r"garbage\.stl"):
        at.ObjectModel.from_file(garbage)
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).normal(size=(10, 3))).export(cloud)
    with pytest.raises(at.MeshError, match="no triangles"):
        at.ObjectModel.from_file(cloud)
    with pytest.raises(at.MeshError, match="neither a known object"):
        at.ObjectModel.load("teapot-that-is-not-there")


def test_bad_rays(potato: at.ObjectModel) -> None:
    with pytest.raises(at.InputError, match="same shape"):
        potato.intersect(np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(at.InputError, match="non-zero"):
        potato.intersect(np.zeros((1, 3)), np.zeros((1, 3)))


def test_builtin_objects_are_asymmetric(potato: at.ObjectModel, crystal: at.ObjectModel) -> None:
    for model in (potato, crystal):
        centred = model.surface_points - model.surface_points.mean(axis=0)
        eig = np.linalg.eigvalsh(centred.T @ centred)
        assert np.min(np.diff(eig)) > 0.05 * eig.max()
        # Not symmetric under the 180-degree flips about its principal axes.
        _, vec = np.linalg.eigh(centred.T @ centred)
        for axis in vec.T:
            flip = Rotation.from_rotvec(np.pi * axis).apply(centred)
            gap = model.closest_points(flip + model.surface_points.mean(axis=0))[1]
            assert np.mean(gap) > 0.003


def test_first_use_from_many_threads_builds_the_ray_caster_once() -> None:
    import threading

    model = at.ObjectModel.load("potato")
    origins = np.tile([0.0, 0.0, 0.5], (50, 1)) + np.random.default_rng(0).normal(scale=0.01, size=(50, 3))
    directions = np.tile([0.0, 0.0, -1.0], (50, 1))
    results: list[np.ndarray] = []
    failures: list[BaseException] = []

    def cast() -> None:
        try:
            results.append(model.intersect(origins, directions).distances)
        except BaseException as exc:  # collected, so the test names what failed
            failures.append(exc)

    threads = [threading.Thread(target=cast) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == [] and len(results) == 8
    assert all(np.array_equal(r, results[0]) for r in results)


@pytest.mark.parametrize("shape", ["plane", "needle", "eight", "cloud"])
def test_grid_distances_are_the_trees_on_awkward_point_sets(shape: str, rng: np.random.Generator) -> None:
    # Degenerate extents (no thickness, one long axis, a handful of points) and a
    # volume: the grid's cell sizing must keep every answer exact.
    points = {
        "plane": np.c_[rng.uniform(0, 0.1, (3000, 2)), np.zeros(3000)],
        "needle": np.c_[rng.uniform(0, 0.2, 500), np.zeros((500, 2))],
        "eight": np.array([[x, y, z] for x in (0, 0.1) for y in (0, 0.05) for z in (0, 0.02)]),
        "cloud": rng.normal(scale=0.05, size=(5000, 3)),
    }[shape]
    queries = points[rng.integers(0, len(points), 3000)] + rng.normal(scale=0.004, size=(3000, 3))
    queries[:300] = rng.uniform(-0.5, 0.5, size=(300, 3))
    tree = kdtree.build_tree(points, np.zeros_like(points))
    expected = kdtree.nearest(queries, tree, np.full(len(queries), -1))[1]
    assert np.array_equal(grid.nearest_distance2(queries, grid.build_grid(points), tree), expected)


def test_edge_distances_are_the_brute_force_ones_and_a_box_faces_own() -> None:
    from activetouch.objects import model as model_module
    from activetouch.objects import shapes

    vertices, faces = shapes.box(0.1)
    box = at.ObjectModel(vertices, faces, name="box", n_samples=3000)
    pts, nrm = box.surface_points, box.surface_normals
    # Every pair, by NumPy: the nearest sample within reach whose normal turns more than 20°.
    gap = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    turn = nrm @ nrm.T < np.cos(np.radians(model_module.EDGE_ANGLE_DEG))
    brute = np.where(turn & (gap <= box.edge_reach), gap, np.inf).min(axis=1)
    assert np.array_equal(box.edge_distances, brute)
    # On the box's big face (z = +0.0125) every sample of another face lies beyond the
    # face's rim, so the edge is at least the rim's distance away, and a sample spacing
    # (2.7 mm here) more at the median.
    top = np.flatnonzero(np.isclose(pts[:, 2], 0.0125) & (nrm[:, 2] > 0.99))
    rim = np.minimum(0.05 - np.abs(pts[top, 0]), 0.0325 - np.abs(pts[top, 1]))
    near = rim < 0.015
    assert np.all(box.edge_distances[top][near] >= rim[near] - 1e-12)
    assert np.median(box.edge_distances[top][near] - rim[near]) < 0.0027
    assert np.allclose(box.edge_distance(pts[top]), box.edge_distances[top])
