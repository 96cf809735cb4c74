"""Pose constructors against independent rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest

import activetouch as at


def _axis_rotation(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def test_from_rotvec_is_rodrigues() -> None:
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    angle = 0.8
    pose = at.Pose.from_rotvec(axis * angle, [0.1, 0.2, 0.3])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    expected = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    np.testing.assert_allclose(pose.rotation, expected, atol=1e-12)
    np.testing.assert_array_equal(pose.translation, [0.1, 0.2, 0.3])


@pytest.mark.parametrize("seq", ["xyz", "zyx", "XYZ", "ZXZ"])
def test_from_euler_composes_axis_rotations(seq: str) -> None:
    angles = np.array([0.3, -0.7, 1.1])
    pose = at.Pose.from_euler(seq, angles)
    mats = [_axis_rotation(axis.lower(), a) for axis, a in zip(seq, angles, strict=True)]
    # Extrinsic (lower case): later rotations act on the left; intrinsic: on the right.
    expected = mats[2] @ mats[1] @ mats[0] if seq.islower() else mats[0] @ mats[1] @ mats[2]
    np.testing.assert_allclose(pose.rotation, expected, atol=1e-12)
    degrees = at.Pose.from_euler(seq, np.degrees(angles), degrees=True)
    np.testing.assert_allclose(degrees.rotation, expected, atol=1e-12)


def test_from_matrix_round_trip() -> None:
    pose = at.Pose.from_euler("xyz", [0.2, 0.4, -0.1], [1.0, 2.0, 3.0])
    again = at.Pose.from_matrix(pose.matrix)
    np.testing.assert_allclose(again.matrix, pose.matrix, atol=1e-12)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: at.Pose.from_rotvec([0.0, 0.0, 90.0]), "degrees"),
        (lambda: at.Pose.from_rotvec([0.0, 1.0]), r"shape \(3,\)"),
        (lambda: at.Pose.from_euler("xxy1", [0, 0, 0]), "three axes"),
        (lambda: at.Pose.from_euler("xYz", [0, 0, 0]), "three axes"),
        (lambda: at.Pose.from_euler("xyz", [0, np.nan, 0]), "non-finite"),
    ],
)
def test_bad_input_is_named(call, message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(at.InputError, match=message):
        call()


def test_the_rotation_is_computed_once_and_cannot_go_stale() -> None:
    quaternion = np.array([0.9, 0.1, -0.3, 0.2])
    pose = at.Pose(quaternion, [0.0, 0.0, 0.0])
    assert pose.rotation is pose.rotation
    k = quaternion / np.linalg.norm(quaternion)
    w, v = k[0], k[1:]
    cross = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    np.testing.assert_allclose(pose.rotation, np.eye(3) + 2 * w * cross + 2 * cross @ cross, atol=1e-15)
    # The pose owns its quaternion: the caller's array stays writable, the pose's are not.
    quaternion[0] = 0.0
    assert pose.quaternion[0] == pytest.approx(k[0])
    for array in (pose.quaternion, pose.rotation):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1.0
