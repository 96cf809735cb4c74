"""The swept ball: its first contact against the mesh's own distance field, and r = 0 against the ray cast."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.objects.ball_features import ball_features
from activetouch.objects.sphere_cast import EDGE, FACE, VERTEX, sphere_cast

from ...reference import ball_everywhere


def _rays(model: at.ObjectModel, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays from a sphere around the object towards points near it: many hit, some graze, some miss."""
    rng = np.random.default_rng(seed)
    centre = model.centroid
    size = float(np.max(model.extents))
    start = rng.normal(size=(count, 3))
    start = centre + 1.5 * size * start / np.linalg.norm(start, axis=1, keepdims=True)
    aim = centre + rng.uniform(-0.6, 0.6, size=(count, 3)) * model.extents
    d = aim - start
    return start, d / np.linalg.norm(d, axis=1, keepdims=True)


def _distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    return np.asarray(trimesh.proximity.closest_point(mesh, points)[1])


@pytest.mark.parametrize("radius", [0.002, 0.01])
def test_the_first_contact_is_where_the_distance_field_first_reaches_r(
    potato: at.ObjectModel, radius: float
) -> None:
    o, d = _rays(potato, 120, seed=1)
    hits = sphere_cast(potato.vertices, potato.faces, o, d, radius)
    mesh = potato.mesh
    assert 30 < np.count_nonzero(hits.hit) < 120  # some rays' balls pass by
    # At the contact the centre is exactly r from the mesh, the contact point is the nearest
    # point, and the normal points from it to the centre.
    centre = o + np.where(hits.hit, hits.distance, 0.0)[:, None] * d
    h = hits.hit
    np.testing.assert_allclose(_distance(mesh, centre[h]), radius, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(centre[h] - hits.contact[h], axis=1), radius, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(hits.normal[h], axis=1), 1.0, atol=1e-12)
    # Nowhere before it was the ball touching (the mesh's distance, sampled along the way), and a ball
    # that touches nothing stays farther than r all along (sampled up to past the object).
    steps = np.linspace(0.0, 1.0, 60, endpoint=False)[1:]
    for i in range(len(o)):
        end = hits.distance[i] if h[i] else 3.0 * float(np.max(potato.extents))
        along = o[i] + (steps * end)[:, None] * d[i]
        assert np.all(_distance(mesh, along) > radius - 1e-9), i
    assert {FACE, EDGE, VERTEX} >= set(hits.feature[h].tolist()) and FACE in hits.feature[h]


def test_a_point_probe_is_the_ray_cast(potato: at.ObjectModel) -> None:
    o, d = _rays(potato, 400, seed=2)
    ball = sphere_cast(potato.vertices, potato.faces, o, d, 0.0)
    ray = potato.intersect(o, d)
    agree = ball.hit == ray.hit
    assert np.mean(agree) > 0.99  # a ray through an edge may go either way in float32
    both = ball.hit & ray.hit
    np.testing.assert_allclose(ball.contact[both], ray.locations[both], atol=1e-6)
    np.testing.assert_allclose(o[both] + ball.distance[both, None] * d[both], ball.contact[both], atol=1e-12)


def test_a_ball_against_one_triangle_in_closed_form() -> None:
    # The unit triangle in z = 0, a ball of 0.1 falling from above onto each of its parts.
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    faces = np.array([[0, 1, 2]])
    down = np.array([[0.0, 0.0, -1.0]] * 4)
    starts = np.array([[0.2, 0.2, 1.0], [0.5, -0.05, 1.0], [-0.06, -0.08, 1.0], [2.0, 2.0, 1.0]])
    hits = sphere_cast(vertices, faces, starts, down, 0.1)
    # Face: the centre stops 0.1 above the plane. Edge y = 0, 0.05 off: height sqrt(0.1² - 0.05²).
    # Vertex at the origin, 0.1 off in the plane: it just touches at height 0.
    np.testing.assert_allclose(hits.distance[:3], [0.9, 1.0 - np.sqrt(0.01 - 0.0025), 1.0], atol=1e-12)
    assert hits.feature[:3].tolist() == [FACE, EDGE, VERTEX] and not hits.hit[3]
    np.testing.assert_allclose(hits.contact[1], [0.5, 0.0, 0.0], atol=1e-12)
    # A ball that starts within r touches at once.
    assert sphere_cast(vertices, faces, [[0.2, 0.2, 0.05]], [[1.0, 0.0, 0.0]], 0.1).distance[0] == 0.0


def _open(model: at.ObjectModel) -> tuple[np.ndarray, np.ndarray]:
    """The model with a patch of faces taken out: open, so no ray's side is known."""
    keep = np.linalg.norm(model.vertices[model.faces].mean(axis=1) - model.vertices[0], axis=1) > 0.02
    return model.vertices, model.faces[keep]


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("radius", [0.0, 0.004])
def test_the_tree_search_is_the_search_of_every_feature(
    potato: at.ObjectModel, closed: bool, radius: float
) -> None:
    # Rays from outside and from inside the part (the origin moved to the centroid's side of the
    # surface), with and without the point ray's bound and side, against a brute-force search.
    vertices, faces = (potato.vertices, potato.faces) if closed else _open(potato)
    model = at.ObjectModel(vertices, faces)
    o, d = _rays(model, 150, seed=3)
    inner = model.centroid + 0.3 * (o[:40] - model.centroid) / 1.5
    o = np.concatenate([o, inner])
    d = np.concatenate([d, d[:40]])
    features = ball_features(vertices, faces)
    assert features.closed is closed
    lam, point = ball_everywhere(vertices, faces, o, d, radius)
    assert 0 < np.count_nonzero(np.isfinite(lam)) < len(o)
    for hits in (sphere_cast(vertices, faces, o, d, radius), model.sweep(o, d, radius) if radius else None):
        if hits is None:
            continue
        np.testing.assert_array_equal(hits.hit, np.isfinite(lam))
        h = hits.hit
        np.testing.assert_allclose(hits.distance[h], lam[h], rtol=0, atol=1e-12)
        # Where the ball is not already touching at its origin, the contact is one point.
        moving = h & (lam > 0)
        np.testing.assert_allclose(hits.contact[moving], point[moving], atol=1e-9)


def test_a_closed_mesh_and_its_convex_edges(potato: at.ObjectModel) -> None:
    box = at.ObjectModel.load("notched-box")
    features = ball_features(box.vertices, box.faces)
    assert features.closed
    # The notched box's slot has concave edges: a ball from outside leaves them out; the flat
    # diagonals of its sides too; nothing is left out for a ball from inside.
    edges_every = sum(bin(int(m) & 7).count("1") for m in features.every)
    edges_outside = sum(bin(int(m) & 7).count("1") for m in features.outside)
    assert edges_every == len(box.faces) * 3 // 2
    assert 0 < edges_outside < edges_every
    # A face turned the other way: not consistently wound, so not closed.
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not ball_features(box.vertices, flipped).closed
    assert not ball_features(*_open(potato)).closed


def test_at_an_edge_the_triangle_is_the_face_most_like_the_ball_normal() -> None:
    # Two faces meeting at a ridge along x, tilted ±30° about it; a ball dropped onto the ridge
    # a little towards one side touches the edge, and names the face on that side.
    s, c = np.sin(np.radians(30)), np.cos(np.radians(30))
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, c, -s], [1, c, -s], [0, -c, -s], [1, -c, -s]])
    faces = np.array([[0, 1, 3], [0, 3, 2], [0, 4, 5], [0, 5, 1]])
    for y, side in ((0.02, {0, 1}), (-0.02, {2, 3})):
        hits = sphere_cast(vertices, faces, [[0.5, y, 1.0]], [[0.0, 0.0, -1.0]], 0.1)
        assert hits.feature[0] == EDGE and int(hits.triangle[0]) in side


@pytest.mark.parametrize("closed", [True, False])
def test_touched_is_the_sweeps_hit(potato: at.ObjectModel, closed: bool) -> None:
    # Whether the ball touches, for less: the point ray's hits, and a search that stops at its first
    # contact for the others. Grazing rays (aimed past the part) make both answers occur.
    vertices, faces = (potato.vertices, potato.faces) if closed else _open(potato)
    model = at.ObjectModel(vertices, faces)
    o, d = _rays(model, 300, seed=4)
    for radius in (0.0, 0.003, 0.01):
        hit = model.sweep(o, d, radius).hit if radius else model.cast(o, d).hit
        touched = model.touched(o, d, radius)
        np.testing.assert_array_equal(touched, hit)
        assert 0 < np.count_nonzero(touched) < len(o)
    # Some rays miss as points and still touch as a 1 cm ball: the search, not the point ray, said so.
    assert np.any(model.touched(o, d, 0.01) & ~model.touched(o, d, 0.0))
