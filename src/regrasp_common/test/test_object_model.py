"""Loading shipped and user objects, field caching (no ROS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import pytest
import trimesh

from regrasp_common.core import object_model
from regrasp_common.core.errors import ModelError
from regrasp_common.core.object_model import ObjectModel, available_objects, load_object


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("regrasp_cache")


@pytest.fixture(scope="module")
def shipped(cache_dir: Path) -> dict[str, ObjectModel]:
    return {name: load_object(name, cache_dir=cache_dir) for name in available_objects()}


@pytest.fixture
def pybullet_client():
    client = pybullet.connect(pybullet.DIRECT)
    yield client
    pybullet.disconnect(physicsClientId=client)


def test_shipped_objects(shipped: dict[str, ObjectModel]) -> None:
    assert sorted(shipped) == ["box", "cylinder", "mug"]
    for name, model in shipped.items():
        assert model.name == name
        assert model.rest_z == 0.0
        assert model.mass > 0.0
        assert model.grasp is not None
        for joints in (model.grasp.pregrasp_fingers, model.grasp.closed_fingers):
            assert all(isinstance(k, str) and isinstance(v, float) for k, v in joints.items())
        assert model.grasp.approach_offset >= 0.0
        assert Path(model.collision_mesh_path).suffix == ".obj"
        assert Path(model.visual_mesh_path).is_file()
        assert np.all(model.field.bounds[0] < model.mesh.bounds[0] - 0.10)
        assert np.all(model.field.bounds[1] > model.mesh.bounds[1] + 0.10)
        assert model.field.distance(model.center_of_mass) < 0.0
        assert model.radius >= np.max(np.linalg.norm(model.mesh.vertices - model.center_of_mass, axis=1)) - 1e-12
    assert shipped["box"].symmetry.kind == "discrete" and shipped["box"].symmetry.order == 4
    assert shipped["cylinder"].symmetry.kind == "continuous"
    assert shipped["mug"].symmetry.kind == "none"
    assert np.allclose(shipped["mug"].body_axis, [0.0, 0.0, 1.0])


def test_generated_meshes_have_their_origin_at_the_bottom_centre(shipped: dict[str, ObjectModel]) -> None:
    box, cylinder = shipped["box"], shipped["cylinder"]
    assert np.allclose(box.mesh.bounds, [[-0.03, -0.03, 0.0], [0.03, 0.03, 0.14]])
    assert np.allclose(cylinder.mesh.bounds, [[-0.035, -0.035, 0.0], [0.035, 0.035, 0.16]])
    assert np.allclose(box.center_of_mass, [0.0, 0.0, 0.07], atol=1e-3)
    assert np.allclose(cylinder.center_of_mass, [0.0, 0.0, 0.08], atol=1e-3)
    assert box.field.distance(np.array([0.0, 0.0, 0.20])) == pytest.approx(0.06, abs=1e-3)
    assert cylinder.field.distance(np.array([0.08, 0.0, 0.05])) == pytest.approx(0.045, abs=1e-3)


def test_mug_frame(shipped: dict[str, ObjectModel]) -> None:
    """pybullet_data's mug: metres, origin at the cup's bottom centre, handle along +y."""
    mug = shipped["mug"]
    assert np.allclose(mug.mesh.bounds, [[-0.041, -0.041, 0.0], [0.041, 0.080633, 0.1]], atol=1e-5)
    handle = [piece for piece in mug.mesh.split(only_watertight=True) if piece.bounds[1, 1] > 0.05]
    assert handle
    for piece in handle:  # convex pieces: their centroids are inside
        assert piece.centroid[1] > 0.041
        assert mug.field.distance(piece.centroid) < 0.0
    assert mug.field.distance(np.array([0.0, -0.066, 0.05])) > 0.02  # opposite side: air
    visual = trimesh.load(mug.visual_mesh_path, force="mesh")
    assert np.allclose(visual.bounds, mug.mesh.bounds, atol=1e-3)


def test_collision_meshes_load_in_pybullet(shipped: dict[str, ObjectModel], pybullet_client: int) -> None:
    for model in shipped.values():
        shape = pybullet.createCollisionShape(pybullet.GEOM_MESH, fileName=model.collision_mesh_path,
                                              physicsClientId=pybullet_client)
        assert shape >= 0


def test_fields_are_cached(cache_dir: Path, shipped: dict[str, ObjectModel],
                           monkeypatch: pytest.MonkeyPatch) -> None:
    assert len(list(cache_dir.glob("*.npz"))) == 3

    def fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("the field should come from the cache")

    monkeypatch.setattr(object_model.DistanceField, "build", fail)
    again = load_object("box", cache_dir=cache_dir)
    assert np.array_equal(again.field.values, shipped["box"].field.values)


def test_user_yaml_with_finger_values(tmp_path: Path, cache_dir: Path) -> None:
    mesh = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    mesh.apply_translation((0.0, 0.0, 0.02))  # bottom 5 mm above the origin
    mesh.export(tmp_path / "brick.obj")
    (tmp_path / "object.yaml").write_text(
        "name: brick\n"
        "mesh: brick.obj\n"
        "mass: 0.1\n"
        "symmetry: {type: discrete, axis: [0, 0, 2], order: 2}\n"
        "field: {spacing: 0.004, padding: 0.11}\n"
        "grasp:\n"
        "  pregrasp_wrist: {position: [0, 0, 0.15], quaternion_xyzw: [1, 0, 0, 0]}\n"
        "  pregrasp_fingers: {index_1: 0.1, thumb_0: 0.5}\n"
        "  closed_fingers: {index_1: 1.2}\n"
        "  approach_offset: 0.08\n"
        "  description: top grasp\n")
    model = load_object(str(tmp_path / "object.yaml"), cache_dir=cache_dir)
    assert model.name == "brick" and model.rest_z == pytest.approx(-0.005)
    assert model.field.spacing == 0.004
    assert np.allclose(model.symmetry.axis, [0, 0, 1]) and model.symmetry.order == 2
    assert model.grasp is not None
    assert model.grasp.pregrasp_fingers == {"index_1": 0.1, "thumb_0": 0.5}
    assert model.grasp.closed_fingers == {"index_1": 1.2}
    assert np.allclose(model.grasp.pregrasp_wrist.position, [0, 0, 0.15])
    assert model.grasp.description == "top grasp"
    assert load_object(str(tmp_path), cache_dir=cache_dir).name == "brick"


def test_empty_finger_maps_are_accepted(tmp_path: Path, cache_dir: Path) -> None:
    trimesh.creation.box(extents=(0.03, 0.03, 0.03)).export(tmp_path / "cube.obj")
    (tmp_path / "object.yaml").write_text(
        "name: cube\nmesh: cube.obj\nmass: 0.1\n"
        "grasp:\n  pregrasp_wrist: {position: [0, 0, 0.2], quaternion_xyzw: [0, 0, 0, 1]}\n"
        "  pregrasp_fingers: {}\n  closed_fingers:\n  approach_offset: 0.1\n")
    model = load_object(str(tmp_path / "object.yaml"), cache_dir=cache_dir)
    assert model.grasp is not None
    assert model.grasp.pregrasp_fingers == {} and model.grasp.closed_fingers == {}
    assert model.symmetry.kind == "none" and model.body_axis is None


def test_bare_mesh_file(tmp_path: Path, cache_dir: Path) -> None:
    mesh = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    mesh.export(tmp_path / "cube.stl")
    model = load_object(str(tmp_path / "cube.stl"), cache_dir=cache_dir)
    assert model.name == "cube" and model.grasp is None and model.symmetry.kind == "none"
    assert model.mass == pytest.approx(1000.0 * 0.05 ** 3, rel=0.05)
    assert model.collision_mesh_path.endswith(".obj") and Path(model.collision_mesh_path).is_file()
    assert model.rest_z == pytest.approx(0.025)


def test_bad_specs_raise(tmp_path: Path, cache_dir: Path) -> None:
    with pytest.raises(ModelError):
        load_object("teapot", cache_dir=cache_dir)
    (tmp_path / "a.yaml").write_text("name: a\nmass: 0.1\n")  # no mesh
    with pytest.raises(ModelError):
        load_object(str(tmp_path / "a.yaml"), cache_dir=cache_dir)
    (tmp_path / "b.yaml").write_text("name: b\nmesh: missing.obj\nmass: 0.1\n")
    with pytest.raises(ModelError):
        load_object(str(tmp_path / "b.yaml"), cache_dir=cache_dir)
    trimesh.creation.box(extents=(0.02, 0.02, 0.02)).export(tmp_path / "c.obj")
    (tmp_path / "c.yaml").write_text("name: c\nmesh: c.obj\nmass: 0.1\nsymmetry: {type: helical}\n")
    with pytest.raises(ModelError):
        load_object(str(tmp_path / "c.yaml"), cache_dir=cache_dir)
    (tmp_path / "d.yaml").write_text(
        "name: d\nmesh: c.obj\nmass: 0.1\ngrasp: {pregrasp_wrist: {position: [0, 0], "
        "quaternion_xyzw: [0, 0, 0, 1]}, approach_offset: 0.1}\n")
    with pytest.raises(ModelError):
        load_object(str(tmp_path / "d.yaml"), cache_dir=cache_dir)
    (tmp_path / "e.yaml").write_text(": : :\n")
    with pytest.raises(ModelError):
        load_object(str(tmp_path / "e.yaml"), cache_dir=cache_dir)


def test_default_cache_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert object_model.default_cache_dir() == tmp_path / "regrasp"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert object_model.default_cache_dir() == Path.home() / ".cache" / "regrasp"


def test_solid_centroid_is_the_inside_weighted_mean_of_the_nodes(shipped: dict[str, ObjectModel]) -> None:
    field_ = shipped["mug"].field
    weight = np.clip(0.5 - field_.values.astype(np.float64) / field_.spacing, 0.0, 1.0)
    nodes = field_.origin + field_.spacing * np.indices(field_.shape).reshape(3, -1).T
    expected = (nodes * weight.reshape(-1, 1)).sum(axis=0) / weight.sum()
    center, volume = object_model._solid_centroid(field_)
    assert np.allclose(center, expected, rtol=0.0, atol=1e-12)
    assert volume == pytest.approx(weight.sum() * field_.spacing ** 3, rel=1e-12)
