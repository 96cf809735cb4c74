"""Symmetry groups: detection on built and built-in shapes, the group's algebra, and declarations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import activetouch as at
from activetouch.errors import InputError
from activetouch.geometry import so3
from activetouch.geometry.quaternion import quaternion_from_matrix
from activetouch.geometry.sampling import uniform_rotations
from activetouch.objects import symmetry
from activetouch.objects.declared_symmetry import symmetry_from
from activetouch.objects.shapes import BUILTIN, SYMMETRIC
from activetouch.objects.symmetry import SymmetryGroup, detect_symmetry
from activetouch.report import metrics


def _model(
    mesh: trimesh.Trimesh, name: str, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> at.ObjectModel:
    return at.ObjectModel(np.asarray(mesh.vertices) + np.asarray(shift), np.asarray(mesh.faces), name=name)


@pytest.fixture(scope="module")
def builtin() -> dict[str, at.ObjectModel]:
    return {name: at.ObjectModel.load(name) for name in BUILTIN}


def test_detection_finds_each_built_in_shape_s_group(builtin: dict[str, at.ObjectModel]) -> None:
    expected = {
        # name: (discrete elements, axis of revolution)
        "cylinder": (2, True),
        "bottle": (1, True),
        "cone": (1, True),
        "box": (4, False),
        "hex-prism": (12, False),
        "flatted-cylinder": (2, False),  # the flat breaks the revolution, not the half turn about its normal
        "notched-box": (1, False),
        "holed-plate": (1, False),
        "potato": (1, False),
        "crystal": (1, False),
    }
    assert set(expected) == set(BUILTIN) and set(SYMMETRIC) <= set(expected)
    for name, (count, revolution) in expected.items():
        group = builtin[name].symmetry
        assert (len(group.rotations), group.continuous) == (count, revolution), name
        assert group.source == "detected"
        if revolution:
            np.testing.assert_allclose(np.abs(group.axis), [0.0, 0.0, 1.0], atol=1e-6)


def test_equal_principal_moments_do_not_hide_a_group() -> None:
    # A cube's three moments are equal (any axes are principal), a square prism's two:
    # the faces name the axes. Every element maps the vertex set onto itself, an
    # independent check of the surface test.
    for extents, count in (((0.1, 0.1, 0.1), 24), ((0.1, 0.1, 0.05), 8), ((0.15, 0.08, 0.04), 4)):
        model = _model(trimesh.creation.box(extents=extents), "box")
        group = model.symmetry
        assert len(group.rotations) == count and not group.continuous
        tree = cKDTree(model.vertices)
        for rot, offset in zip(group.rotations, group.offsets, strict=True):
            assert np.max(tree.query(model.vertices @ rot.T + offset)[0]) < 1e-9
    hexagon = _model(
        trimesh.creation.cylinder(radius=0.03, height=0.02, sections=6), "nut", (0.2, -0.1, 0.05)
    )
    group = hexagon.symmetry
    assert len(group.rotations) == 12
    tree = cKDTree(hexagon.vertices)
    for rot, offset in zip(group.rotations, group.offsets, strict=True):
        assert np.max(tree.query(hexagon.vertices @ rot.T + offset)[0]) < 1e-9


def test_a_body_of_revolution_turns_onto_itself_by_any_angle(builtin: dict[str, at.ObjectModel]) -> None:
    # Independent of the detector's test: exact distances to the mesh after random turns.
    rng = np.random.default_rng(3)
    for name in ("cylinder", "bottle", "cone"):
        model = builtin[name]
        group = model.symmetry
        points = model.surface_points[rng.choice(len(model.surface_points), 500, replace=False)]
        c = model.centroid
        for angle in rng.uniform(0.1, 2 * math.pi, 3):
            moved = (points - c) @ so3.exp(angle * group.axis).T + c
            _, distance, _ = trimesh.proximity.closest_point(model.mesh, moved)
            assert np.quantile(distance, 0.99) < 0.2e-3, name
    # The bottle's neck and the cone's point: no half turn across the axis.
    for name in ("bottle", "cone"):
        assert len(builtin[name].symmetry.rotations) == 1


def test_the_chunked_symmetry_check_decides_as_the_whole_percentile(potato: at.ObjectModel) -> None:
    """Stopping once too many samples are off the surface gives the full 99th-percentile rule's answer."""
    cylinder = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=12)
    shapes = [potato, _model(cylinder, "prism")]
    rng = np.random.default_rng(4)
    for model in shapes:
        points = model.surface_points[rng.choice(len(model.surface_points), 4000, replace=False)]
        tree = cKDTree(model.surface_points)
        tolerance = symmetry.RELATIVE_TOLERANCE * float(np.max(model.extents))
        axes = symmetry.candidate_axes(model)
        turns = [so3.exp(2 * math.pi / k * a) for a in axes for k in symmetry.ORDERS]
        turns += [so3.exp(v) for v in rng.normal(scale=[[0.01], [0.05], [0.3]], size=(3, 3))]
        for rot in turns:
            moved = (points - model.centroid) @ rot.T + model.centroid
            _, index = tree.query(moved)
            offsets = np.einsum("ij,ij->i", moved - model.surface_points[index], model.surface_normals[index])
            expected = bool(np.quantile(np.abs(offsets), symmetry.QUANTILE) < tolerance)
            assert symmetry.maps_onto_itself(model, points, rot, tolerance) == expected


def _brute_align(group: SymmetryGroup, rot: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The nearest equivalent by enumeration: every discrete element, and spins on a fine grid."""
    spins = [np.eye(3)]
    if group.axis is not None:
        spins = [so3.exp(t * group.axis) for t in np.linspace(0.0, 2 * math.pi, 8000, endpoint=False)]
    candidates = np.array([rot @ s @ e for s in group.rotations for e in spins])
    return candidates[int(np.argmin(so3.angle(reference.T @ candidates)))]


def test_the_nearest_equivalent_is_the_one_an_enumeration_finds(builtin: dict[str, at.ObjectModel]) -> None:
    rng = np.random.default_rng(7)
    for name in ("cylinder", "cone", "hex-prism", "box"):
        group = builtin[name].symmetry
        rotations = uniform_rotations(rng, 4)
        references = uniform_rotations(rng, 4)
        aligned = group.align(rotations, references)
        for rot, ref, got in zip(rotations, references, aligned, strict=True):
            want = _brute_align(group, rot, ref)
            assert so3.angle(ref.T @ got) <= so3.angle(ref.T @ want) + 1e-6
            # The same physical pose: an element of the group away from the original.
            assert abs(so3.angle(ref.T @ got) - so3.angle(ref.T @ want)) < 1e-3
    # With an axis the angle up to the group is the angle between the two poses' axes.
    cyl = builtin["cylinder"].symmetry
    a, b = uniform_rotations(rng, 2)
    between = math.acos(abs(float((a @ cyl.axis) @ (b @ cyl.axis))))  # the flip makes ±axis one
    assert cyl.angle(a[None], b)[0] == pytest.approx(between, abs=1e-7)


def test_errors_up_to_the_group_count_a_turned_estimate_as_right(builtin: dict[str, at.ObjectModel]) -> None:
    model = builtin["cylinder"]
    group = model.symmetry
    truth = at.Pose.from_rotvec([0.3, -0.2, 0.5], [0.1, 0.0, 0.2])
    # Spun by 100 deg about the axis and flipped across it: the same can.
    turned_rot = truth.rotation @ group.rotations[1] @ so3.exp(math.radians(100.0) * group.axis)
    c = model.centroid
    turned = at.Pose(
        quaternion_from_matrix(turned_rot), truth.translation + truth.rotation @ c - turned_rot @ c
    )
    near = group.nearest(turned, truth, c)
    assert metrics.rotation_error_deg(turned, near) < 1e-6
    assert metrics.position_error(turned, near) < 1e-9
    assert metrics.rotation_error_deg(turned, truth) > 90.0
    assert SymmetryGroup.trivial().nearest(turned, truth, c) is truth


def test_a_near_symmetry_stays_an_error(builtin: dict[str, at.ObjectModel]) -> None:
    # The flatted cylinder turned a quarter about its axis is not the same part.
    model = builtin["flatted-cylinder"]
    quarter = so3.exp(0.5 * math.pi * np.array([1.0, 0.0, 0.0]))
    assert model.symmetry.angle(quarter[None], np.eye(3))[0] == pytest.approx(0.5 * math.pi)


def test_a_declared_group_in_bop_form_round_trips_and_matches_detection(
    builtin: dict[str, at.ObjectModel],
) -> None:
    for name in ("cylinder", "hex-prism", "bottle"):
        model = builtin[name]
        detected = model.symmetry
        bop = detected.to_bop()
        declared = model.with_symmetry(bop).symmetry
        assert declared.source == "declared" and len(declared.rotations) == len(detected.rotations)
        for rot in detected.rotations:
            assert np.min(so3.angle(declared.rotations @ rot.T)) < 1e-9
        assert (declared.axis is None) == (detected.axis is None)
    # BOP writes the identity out, 4x4 row-major, translations in mm.
    shifted = _model(trimesh.creation.box(extents=(0.15, 0.08, 0.04)), "box", (0.2, 0.0, 0.0))
    bop = shifted.symmetry.to_bop()
    assert len(bop["symmetries_discrete"]) == 3
    half_z = next(
        np.reshape(m, (4, 4)) for m in bop["symmetries_discrete"] if np.reshape(m, (4, 4))[2, 2] > 0.5
    )
    np.testing.assert_allclose(half_z[:3, 3], [400.0, 0.0, 0.0], atol=1e-6)  # c - S c, c = (0.2, 0, 0) m


def test_a_declaration_in_metres_or_another_frame_is_refused() -> None:
    shifted = _model(trimesh.creation.box(extents=(0.15, 0.08, 0.04)), "box", (0.2, 0.0, 0.0))
    half_z = [-1.0, 0.0, 0.0, 0.4, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    with pytest.raises(InputError, match=r"moves the part's centroid by 399\.6 mm.*millimetres"):
        shifted.with_symmetry({"symmetries_discrete": [half_z]})  # 0.4 m written where 400 mm is meant
    half_z[3] = 400.0
    assert len(shifted.with_symmetry({"symmetries_discrete": [half_z]}).symmetry.rotations) == 2
    with pytest.raises(InputError, match="is no rotation"):
        shifted.with_symmetry({"symmetries_discrete": [[2.0, *half_z[1:]]]})
    with pytest.raises(InputError, match=r"passes 200\.0 mm from the part.s centroid"):
        shifted.with_symmetry({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    with pytest.raises(InputError, match="a sphere"):
        shifted.with_symmetry({"symmetries_continuous": [{"axis": [0, 0, 1]}, {"axis": [1, 0, 0]}]})


def test_short_forms(builtin: dict[str, at.ObjectModel]) -> None:
    box = builtin["box"]
    assert box.with_symmetry("none").symmetry.is_trivial
    assert box.with_symmetry("detect").symmetry.source == "detected"
    assert len(box.with_symmetry("dihedral:2:z").symmetry.rotations) == 4
    assert len(box.with_symmetry("cyclic:4:0,0,1").symmetry.rotations) == 4
    can = box.with_symmetry("cylinder:z").symmetry
    assert can.continuous and len(can.rotations) == 2 and can.label == "revolution and a half turn"
    assert "free" in box.with_symmetry("revolution:x").symmetry.describe()
    for bad, words in (
        ("spiral:z", "unknown symmetry"),
        ("revolution:w", "x, y, z or three numbers"),
        ("cyclic:1:z", "N from 2 to 60"),
    ):
        with pytest.raises(InputError, match=words):
            box.with_symmetry(bad)
    with pytest.raises(InputError, match="short form"):
        box.with_symmetry(3)


def test_the_model_keeps_its_declaration_apart_from_the_original(builtin: dict[str, at.ObjectModel]) -> None:
    box = builtin["box"]
    declared = box.with_symmetry("none")
    assert declared.symmetry.is_trivial and len(box.symmetry.rotations) == 4
    assert declared.vertices is box.vertices  # shared, not copied
    detected = detect_symmetry(box)
    assert len(symmetry_from(None, box).rotations) == len(detected.rotations)


def test_a_turn_that_only_nearly_fits_does_not_spoil_the_group() -> None:
    # A 16-sided prism: short of revolution at 0.5 % of its size, and some turns of orders
    # it does not have (72 deg) nearly pass; the group found is its own 32 rotations, closed.
    prism = _model(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=16), "prism16")
    group = prism.symmetry
    assert not group.continuous and len(group.rotations) == 32
    for a in group.rotations:
        products = a @ group.rotations
        assert all(np.min(so3.angle(group.rotations @ p.T)) < 1e-6 for p in products)
    tree = cKDTree(prism.vertices)
    for rot, offset in zip(group.rotations, group.offsets, strict=True):
        assert np.max(tree.query(prism.vertices @ rot.T + offset)[0]) < 1e-9
