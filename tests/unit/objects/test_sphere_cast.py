"""The swept ball: its first contact against the mesh's own distance field, and r = 0 against the ray cast."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import activetouch as at
from activetouch.objects.sphere_cast import EDGE, FACE, VERTEX, sphere_cast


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
