"""Distance fields against analytic and exact mesh distances (no ROS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet_data
import pytest
import trimesh

from regrasp_common.core.distance_field import DistanceField, winding_number
from regrasp_common.core.errors import InvalidInputError, ModelError

RADIUS = 0.05
BOX_EXTENTS = np.array([0.06, 0.06, 0.14])


@pytest.fixture(scope="module")
def sphere_field() -> DistanceField:
    return DistanceField.build(trimesh.creation.icosphere(subdivisions=4, radius=RADIUS))


@pytest.fixture(scope="module")
def box_mesh() -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=BOX_EXTENTS)
    mesh.apply_translation((0.0, 0.0, 0.07))
    return mesh


@pytest.fixture(scope="module")
def box_field(box_mesh: trimesh.Trimesh) -> DistanceField:
    return DistanceField.build(box_mesh)


@pytest.fixture(scope="module")
def mug_mesh() -> trimesh.Trimesh:
    return trimesh.load(Path(pybullet_data.getDataPath()) / "objects" / "mug_col.obj", force="mesh")


@pytest.fixture(scope="module")
def mug_field(mug_mesh: trimesh.Trimesh) -> DistanceField:
    return DistanceField.build(mug_mesh)


def _box_sdf(points: np.ndarray) -> np.ndarray:
    q = np.abs(points - [0.0, 0.0, 0.07]) - BOX_EXTENTS / 2
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _near_surface(mesh: trimesh.Trimesh, count: int, max_offset: float, seed: int) -> np.ndarray:
    """Points within max_offset [m] of the surface, on both sides."""
    rng = np.random.default_rng(seed)
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return points + mesh.face_normals[faces] * rng.uniform(-max_offset, max_offset, (count, 1))


def _random_directions(rng: np.random.Generator, count: int) -> np.ndarray:
    d = rng.normal(size=(count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_sphere_distances_match_analytic(sphere_field: DistanceField) -> None:
    rng = np.random.default_rng(1)
    radii = RADIUS + rng.uniform(-0.03, 0.10, 20000)
    points = _random_directions(rng, 20000) * radii[:, None]
    distances, _ = sphere_field.query(points)
    assert np.max(np.abs(distances - (radii - RADIUS))) < 1.5e-3
    near = np.abs(radii - RADIUS) < 0.03
    assert np.max(np.abs(distances - (radii - RADIUS))[near]) < 1.0e-3


def test_sphere_normals_point_outward(sphere_field: DistanceField) -> None:
    """Measured: within 1 cm of the surface max ~3.6 deg, p99 ~1.1 deg."""
    rng = np.random.default_rng(2)
    directions = _random_directions(rng, 20000)
    radii = RADIUS + rng.uniform(-0.01, 0.01, 20000)
    _, normals = sphere_field.query(directions * radii[:, None])
    angles = np.degrees(np.arccos(np.clip(np.sum(normals * directions, axis=1), -1.0, 1.0)))
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.percentile(angles, 99) < 2.0
    assert np.max(angles) < 5.0


def test_outside_the_grid_box_extends_instead_of_clamping(sphere_field: DistanceField) -> None:
    rng = np.random.default_rng(3)
    directions = _random_directions(rng, 2000)
    for radius in (0.25, 0.5, 1.0):
        distances, normals = sphere_field.query(directions * radius)
        assert np.all(np.abs(distances - (radius - RADIUS)) < 0.03 * radius)
        assert np.all(np.sum(normals * directions, axis=1) > np.cos(np.radians(10.0)))
    assert np.all(sphere_field.bounds[1] < 0.25)


def test_box_matches_analytic_and_trimesh(box_mesh: trimesh.Trimesh, box_field: DistanceField) -> None:
    rng = np.random.default_rng(4)
    points = rng.uniform(box_mesh.bounds[0] - 0.03, box_mesh.bounds[1] + 0.03, (20000, 3))
    distances = box_field.distance(points)
    assert np.max(np.abs(distances - _box_sdf(points))) < 1.5e-3
    pytest.importorskip("rtree")
    subset = points[:2000]
    exact = -trimesh.proximity.signed_distance(box_mesh, subset)  # trimesh: positive inside
    assert np.max(np.abs(box_field.distance(subset) - exact)) < 1.5e-3


def test_mug_near_surface_error(mug_mesh: trimesh.Trimesh, mug_field: DistanceField) -> None:
    """Outside points within 3 cm: exact distances are the minimum over all faces (internal
    faces of the overlapping pieces are never the closest from outside). Inside, ray-parity
    ``contains`` of the whole mesh is wrong where pieces overlap, so the sign reference is
    "inside any piece". Measured: max error ~0.8-1.1 mm, p99 ~0.4 mm."""
    pytest.importorskip("rtree")
    points = _near_surface(mug_mesh, 4000, 0.03, seed=5)
    pieces = mug_mesh.split(only_watertight=True)
    assert len(pieces) == 6
    per_piece = np.stack([trimesh.proximity.signed_distance(p, points) for p in pieces])
    inside_any = np.any(per_piece > 1e-6, axis=0)
    outside = np.all(per_piece < -1e-4, axis=0)
    exact = -per_piece.max(axis=0)
    distances = mug_field.distance(points)
    assert np.max(np.abs(distances - exact)[outside]) < 2.0e-3
    clear_inside = inside_any & (per_piece.max(axis=0) > 1e-3)
    assert np.all(distances[clear_inside] < 0.0)
    assert np.all(distances[outside & (exact > 1e-3)] > 0.0)


def test_mug_cavity_is_solid(mug_field: DistanceField) -> None:
    """mug_col.obj fills the cup: its centre line is inside, well below the rim."""
    distances = mug_field.distance(np.array([[0.0, 0.0, z] for z in (0.01, 0.05, 0.09)]))
    assert np.all(distances < -0.005)


def test_query_shapes_and_distance_agree(box_field: DistanceField) -> None:
    points = np.random.default_rng(6).uniform(-0.2, 0.3, (4, 5, 3))
    distances, normals = box_field.query(points)
    assert distances.shape == (4, 5) and normals.shape == (4, 5, 3)
    assert np.allclose(box_field.distance(points), distances)
    single, _ = box_field.query(np.array([0.0, 0.0, 0.07]))
    assert single.shape == () and float(single) < -0.025


def test_save_load_round_trip(tmp_path: Path, box_field: DistanceField) -> None:
    path = tmp_path / "field.npz"
    box_field.save(path)
    loaded = DistanceField.load(path)
    assert loaded.spacing == box_field.spacing
    assert np.array_equal(loaded.origin, box_field.origin)
    assert np.array_equal(loaded.values, box_field.values)
    assert np.array_equal(loaded._table, box_field._table)
    with np.load(path) as data:  # stored uncompressed: every node loads it at start-up
        assert all(info.compress_type == 0 for info in data.zip.infolist())


def test_lookup_table_is_the_distance_and_its_gradient(box_field: DistanceField) -> None:
    table = box_field._table
    assert table.dtype == np.float32 and table.shape == (*box_field.shape, 4)
    assert np.array_equal(table[..., 0], box_field.values)
    for axis, gradient in enumerate(np.gradient(box_field.values, box_field.spacing), start=1):
        assert np.array_equal(table[..., axis], gradient)


def test_bad_inputs_raise(tmp_path: Path, box_field: DistanceField) -> None:
    with pytest.raises(InvalidInputError):
        box_field.query(np.zeros((3, 2)))
    with pytest.raises(InvalidInputError):
        DistanceField(origin=np.zeros(3), spacing=-1.0, values=np.zeros((3, 3, 3)))
    with pytest.raises(InvalidInputError):
        DistanceField(origin=np.zeros(2), spacing=0.01, values=np.zeros((3, 3, 3)))
    with pytest.raises(ModelError):
        DistanceField.build(trimesh.Trimesh())
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError):
        DistanceField.load(tmp_path / "junk.npz")


def test_winding_number_counts_overlapping_bodies() -> None:
    a = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b.apply_translation((0.05, 0.0, 0.0))
    union = trimesh.util.concatenate([a, b])
    w = winding_number(union, np.array([[-0.04, 0, 0], [0.02, 0, 0], [0.09, 0, 0], [0.2, 0, 0]]))
    assert np.allclose(w, [1.0, 2.0, 1.0, 0.0], atol=1e-9)
    field = DistanceField.build(union, spacing=0.005, padding=0.02, num_samples=50_000)
    # Inside the overlap the nearest true surface is 0.05 m away, not the internal faces.
    assert field.distance(np.array([0.025, 0.0, 0.0])) == pytest.approx(-0.05, abs=2e-3)


def test_the_gradient_table_is_built_on_the_first_normal_query_only(sphere_field: DistanceField) -> None:
    field = DistanceField(origin=sphere_field.origin, spacing=sphere_field.spacing, values=sphere_field.values)
    rng = np.random.default_rng(3)
    inside_grid = rng.uniform(-0.03, 0.03, size=(200, 3))
    distances = field.distance_xyz(*inside_grid.T)
    assert field._gradient_table is None  # distances inside the grid need no gradients
    d, normals = field.query(inside_grid)
    table = field._gradient_table
    assert table is not None and table.shape == (*field.shape, 4) and not table.flags.writeable
    np.testing.assert_allclose(table[..., 1:], np.stack(np.gradient(field.values, field.spacing), axis=-1),
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(d, distances, rtol=0, atol=1e-12)
    reference_d, reference_normals = sphere_field.query(inside_grid)
    np.testing.assert_array_equal(normals, reference_normals)
    field.prepare_normals()
    assert field._gradient_table is table  # built once
