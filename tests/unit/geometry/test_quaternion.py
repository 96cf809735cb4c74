from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from activetouch import InputError
from activetouch.estimation.quaternion_filter import pseudo_measurement_matrix
from activetouch.geometry import quaternion as Q

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
quat = arrays(np.float64, (4,), elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3).map(Q.normalize)
vec = arrays(np.float64, (3,), elements=finite)


def test_pseudo_measurement_null_vector_is_q_not_its_conjugate(rng: np.random.Generator) -> None:
    q = Q.normalize(rng.normal(size=(1000, 4)))
    o = rng.normal(size=(1000, 3))
    s = np.einsum("nij,nj->ni", Q.matrix_from_quaternion(q), o)
    h = pseudo_measurement_matrix(s, o)
    assert np.max(np.abs(np.einsum("nij,nj->ni", h, q))) < 1e-12
    # The paper's sign slip makes the conjugate the null vector: that must not hold here.
    residual_conj = np.linalg.norm(np.einsum("nij,nj->ni", h, Q.conjugate(q)), axis=1)
    assert np.median(residual_conj) > 0.1


@given(quat, quat)
def test_multiply_matches_scipy_composition(p: np.ndarray, q: np.ndarray) -> None:
    expected = (Q.rotation_from_quaternion(p) * Q.rotation_from_quaternion(q)).as_matrix()
    assert np.allclose(Q.matrix_from_quaternion(Q.multiply(p, q)), expected, atol=1e-12)


@given(quat)
def test_matrix_matches_scipy_and_round_trips(q: np.ndarray) -> None:
    r = Q.matrix_from_quaternion(q)
    assert np.allclose(r, Q.rotation_from_quaternion(q).as_matrix(), atol=1e-12)
    back = Q.quaternion_from_matrix(r)
    assert np.allclose(Q.align_sign(back, q), q, atol=1e-9)


@given(quat, vec)
def test_rotation_by_sandwich_product(q: np.ndarray, v: np.ndarray) -> None:
    pure = np.concatenate([[0.0], v])
    rotated = Q.multiply(Q.multiply(q, pure), Q.conjugate(q))
    assert np.allclose(rotated[1:], Q.matrix_from_quaternion(q) @ v, atol=1e-10)
    assert abs(rotated[0]) < 1e-10


@settings(max_examples=200)
@given(quat, quat)
def test_geodesic_angle_matches_trace_formula(p: np.ndarray, q: np.ndarray) -> None:
    rp, rq = Q.matrix_from_quaternion(p), Q.matrix_from_quaternion(q)
    cos = np.clip((np.trace(rp @ rq.T) - 1) / 2, -1, 1)
    assert Q.geodesic_angle(p, q) == pytest.approx(np.arccos(cos), abs=2e-7)
    assert Q.geodesic_angle(p, -q) == pytest.approx(Q.geodesic_angle(p, q), abs=1e-12)


def test_geodesic_angle_is_accurate_for_tiny_angles() -> None:
    q = Q.quaternion_from_rotation(Rotation.from_rotvec([1e-9, 0, 0]))
    assert Q.geodesic_angle(np.array([1.0, 0, 0, 0]), q) == pytest.approx(1e-9, rel=1e-6)


def test_scipy_conversion_is_scalar_first() -> None:
    q = np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])
    rot = Q.rotation_from_quaternion(q)
    assert np.allclose(rot.as_rotvec(), [0.6, 0, 0])
    assert np.allclose(Q.quaternion_from_rotation(rot), q)


def test_batched_shapes(rng: np.random.Generator) -> None:
    q = Q.normalize(rng.normal(size=(2, 5, 4)))
    assert Q.matrix_from_quaternion(q).shape == (2, 5, 3, 3)
    assert Q.multiply(q, q[0]).shape == (2, 5, 4)
    assert pseudo_measurement_matrix(rng.normal(size=(7, 3)), rng.normal(size=(7, 3))).shape == (7, 4, 4)


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ([1.0, 0.0, 0.0], "shape (..., 4)"),
        ([0.0, 0.0, 0.0, 0.0], "non-zero"),
        ([np.nan, 0, 0, 1], "non-finite"),
    ],
)
def test_check_quaternion_rejects(value: list[float], fragment: str) -> None:
    with pytest.raises(
        InputError, match=fragment.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")
    ):
        Q.check_quaternion(value)


@pytest.mark.parametrize("noise", [0.0, 1e-15, 1e-14, 1e-12, 1e-9])
def test_matrix_conversion_is_scipys_full_one_bit_for_bit(noise: float, rng: np.random.Generator) -> None:
    # The conversion skips SciPy's checks only where they would change nothing: at
    # 1e-12 and above SciPy re-orthonormalises, and so must the conversion.
    matrices = Rotation.random(500, random_state=4).as_matrix() + rng.normal(scale=noise, size=(500, 3, 3))
    expected = Q.quaternion_from_rotation(Rotation.from_matrix(matrices))
    assert np.array_equal(Q.quaternion_from_matrix(matrices), expected)
    assert np.array_equal(Q.quaternion_from_matrix(matrices[7]), expected[7])
    with pytest.raises(ValueError, match="determinant"):
        Q.quaternion_from_matrix(-matrices[:3])
