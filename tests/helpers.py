"""Helpers shared by the tests: imported from here, never from another test module.

Bit-for-bit data (saved rows, a saved session's estimate) depends on the machine's
floating-point paths: NumPy picks its SIMD kernels (AVX-512 or AVX2) at run time, and
their last bits differ, so a long episode drifts into other choices. The data saved
first came from a machine with AVX-512; ``data/avx2/`` holds the same data written, by
the same code, on one without it (an AMD EPYC, NumPy 2.4). :func:`saved_data` picks
the copy of this machine's arithmetic; the comparison itself stays exact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.geometry import quaternion as Q
from activetouch.geometry import so3
from activetouch.planning.planner import RandomTouch
from activetouch.sensors import SimulatedSensor

DATA = Path(__file__).resolve().parent / "data"


def arithmetic() -> str:
    """The floating-point path NumPy takes here: ``"avx512"`` or ``"avx2"`` (or ``"other"``)."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    if features.get("AVX512F") and features.get("AVX512_SKX"):
        return "avx512"
    return "avx2" if features.get("AVX2") and features.get("FMA3") else "other"


def saved_data(relative: str) -> Path:
    """``data/<relative>`` as written on this machine's arithmetic (``data/avx2/`` without AVX-512)."""
    own = DATA / arithmetic() / relative
    return own if own.exists() else DATA / relative


def pose_from_rotvec(rotvec: list[float], translation: list[float]) -> at.Pose:
    return at.Pose(Q.quaternion_from_matrix(so3.exp(np.array(rotvec))), np.array(translation))


def touch_randomly(model: at.ObjectModel, truth: at.Pose, rays: int, noise: float, seed: int) -> tuple:
    """Random box rays executed on ``model`` at ``truth``: contacts with their rays, and misses."""
    rng = np.random.default_rng(seed)
    sensor = SimulatedSensor(model, truth, noise, rng)
    planner = RandomTouch(model, 1)
    contacts, origins, directions, misses = [], [], [], []
    while len(contacts) < rays:
        ray = planner.candidates(truth, rng)
        # Candidates hit at the pose they are drawn for; shift the origin a little so some miss.
        o = ray.origins[0] + rng.normal(scale=0.01, size=3)
        d = ray.directions[0]
        contact = sensor.touch(o, d)
        if contact is None:
            misses.append((o, d))
            continue
        contacts.append(contact)
        origins.append(o)
        directions.append(d)
    return np.array(contacts), np.array(origins), np.array(directions), misses


def lopsided_box() -> at.ObjectModel:
    """A slab with a small block on its +x end: 180 deg about z changes only that end."""
    slab = trimesh.creation.box(extents=(0.12, 0.06, 0.02))
    block = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    block.apply_translation((0.05, 0.0, 0.02))
    mesh = trimesh.util.concatenate([slab, block])
    return at.ObjectModel(mesh.vertices, mesh.faces, name="lopsided")


def random_quaternion(rng: np.random.Generator) -> np.ndarray:
    return Q.quaternion_from_rotation(Rotation.random(random_state=int(rng.integers(2**31))))


def perturbed(q: np.ndarray, rng: np.random.Generator, max_deg: float = 30.0) -> np.ndarray:
    error = Rotation.from_euler("xyz", rng.uniform(-max_deg, max_deg, 3), degrees=True)
    return Q.quaternion_from_rotation(error * Q.rotation_from_quaternion(q))


def paper_case(model: at.ObjectModel, rng: np.random.Generator, n: int, noise: float = 0.0):
    q = random_quaternion(rng)
    true = at.Pose(q, rng.uniform(-0.2, 0.2, 3))
    surface = model.surface_points[rng.choice(len(model.surface_points), n, replace=False)]
    contacts = true.apply(surface) + rng.normal(scale=noise, size=(n, 3)) if noise else true.apply(surface)
    initial = at.Pose(perturbed(q, rng), true.translation + rng.uniform(-0.05, 0.05, 3))
    return true, contacts, initial
