"""The sphere model covers the URDF collision geometry and moves with the links (no ROS)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.link_spheres import (
    LinkSpheres,
    box_spheres,
    build_link_spheres,
    capsule_spheres,
    sphere_centers,
    sphere_centers_from_frames,
)
from regrasp_common.core.robot_model import RobotModel, build_robot_model
from regrasp_common.core.se3 import Pose

TOLERANCE = 1e-3
"""How far outside every sphere a geometry point may be [m]."""


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return build_robot_model()


@pytest.fixture(scope="module")
def spheres(model: RobotModel) -> LinkSpheres:
    return build_link_spheres(model)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def outside_distance(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """How far each point (M, 3) is outside the union of the spheres [m] (<= 0: inside)."""
    gaps = np.linalg.norm(points[:, None, :] - centers[None], axis=-1) - radii[None]
    return gaps.min(axis=1)


def collision_geometry(model: RobotModel) -> dict[str, tuple[str, ET.Element, Pose]]:
    """link -> (tag, geometry element, collision origin), parsed independently of the module."""
    out = {}
    for link in ET.fromstring(model.urdf).findall("link"):
        collision = link.find("collision")
        if collision is None:
            continue
        origin = collision.find("origin")
        pose = Pose.from_xyz_rpy([float(v) for v in origin.get("xyz", "0 0 0").split()],
                                 [float(v) for v in origin.get("rpy", "0 0 0").split()])
        shape = collision.find("geometry")[0]
        out[link.get("name")] = (shape.tag, shape, pose)
    return out


def test_sphere_count_is_modest(model, spheres) -> None:
    assert 40 <= spheres.count <= 120
    covered = {model.link_names[i] for i in spheres.link_indices}
    assert covered == set(collision_geometry(model))
    assert np.all(np.diff(spheres.link_indices) >= 0)


def test_arm_meshes_are_covered(model, spheres) -> None:
    meshes = {k: v for k, v in collision_geometry(model).items() if v[0] == "mesh"}
    assert len(meshes) == 8
    for link, (_, shape, origin) in meshes.items():
        mesh = trimesh.load(shape.get("filename"), force="mesh")
        surface, _ = trimesh.sample.sample_surface(mesh, 3000, seed=123)
        points = origin.transform_points(np.concatenate([mesh.vertices, surface]))
        centers, radii = spheres.of_link(model.link_names.index(link))
        assert centers.shape[0] <= 8
        assert outside_distance(points, centers, radii).max() <= TOLERANCE, link


def test_hand_capsules_and_palm_are_covered(model, spheres) -> None:
    primitives = {k: v for k, v in collision_geometry(model).items() if v[0] in ("capsule", "box")}
    assert len(primitives) == 15
    for link, (tag, shape, origin) in primitives.items():
        if tag == "capsule":
            radius, length = float(shape.get("radius")), float(shape.get("length"))
            solid = trimesh.creation.capsule(height=length, radius=radius, count=[24, 24])
        else:
            solid = trimesh.creation.box(extents=[float(v) for v in shape.get("size").split()])
        surface, _ = trimesh.sample.sample_surface(solid, 2000, seed=5)
        points = origin.transform_points(np.concatenate([solid.vertices, surface]))
        centers, radii = spheres.of_link(model.link_names.index(link))
        assert outside_distance(points, centers, radii).max() <= TOLERANCE, link
        if tag == "capsule":
            assert np.all(radii <= float(shape.get("radius")) + 0.01 + 1e-5)


def test_capsule_spheres_fill_the_capsule(rng) -> None:
    radius, length = 0.01, 0.05
    centers, radii = capsule_spheres(radius, length, max_error=0.002)
    assert np.all(radii - radius <= 0.002 + 1e-12)
    # uniform points in the solid capsule: the cylinder and the two end balls
    direction = rng.normal(size=(4000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    points = direction * radius * rng.uniform(0, 1, (4000, 1)) ** (1 / 3)
    points[:, 2] += rng.uniform(-length / 2, length / 2, 4000)
    assert outside_distance(points, centers, radii).max() <= 1e-12


def test_box_spheres_fill_the_box_and_respect_the_error(rng) -> None:
    size = np.array([0.04, 0.09, 0.08])
    for max_error in (0.005, 0.01, 0.02):
        centers, radii = box_spheres(size, max_error=max_error)
        points = rng.uniform(-size / 2, size / 2, (5000, 3))
        assert outside_distance(points, centers, radii).max() <= 1e-12
        # the union reaches at most max_error beyond the box
        far = np.abs(centers) + radii[:, None]
        assert np.all(far - size / 2 <= max_error + 1e-12)


def test_finer_error_means_more_spheres(model, spheres) -> None:
    fine = build_link_spheres(model, max_error=0.005)
    coarse = build_link_spheres(model, max_error=0.03)
    assert coarse.count < spheres.count < fine.count


def test_subset_of_links(model) -> None:
    only = build_link_spheres(model, links=("hand_palm", "index_link_0"))
    assert {model.link_names[i] for i in only.link_indices} == {"hand_palm", "index_link_0"}
    with pytest.raises(InvalidInputError):
        build_link_spheres(model, links=("nope",))
    with pytest.raises(InvalidInputError):
        build_link_spheres(model, max_error=0.0)


def test_sphere_centers_follow_the_links(model, spheres, rng) -> None:
    kin = Kinematics(model, base_pose=Pose.from_xyz_rpy((0.1, 0.2, 0.7), (0.0, 0.0, 1.0)))
    q = rng.uniform(model.lower_limits, model.upper_limits, size=(50, 21))
    world = sphere_centers(kin, q, spheres)
    assert world.shape == (50, spheres.count, 3)
    frames = kin.forward(q)
    per_sphere = frames[:, spheres.link_indices]
    expected = np.einsum("nsij,sj->nsi", per_sphere[..., :3, :3], spheres.centers) + per_sphere[..., :3, 3]
    np.testing.assert_allclose(world, expected, atol=1e-12)
    np.testing.assert_allclose(sphere_centers_from_frames(frames, spheres), world)
    assert sphere_centers(kin, q[0], spheres).shape == (1, spheres.count, 3)


def test_link_spheres_validation() -> None:
    with pytest.raises(InvalidInputError):
        LinkSpheres(np.array([0, 1]), np.zeros((2, 2)), np.ones(2))
    with pytest.raises(InvalidInputError):
        LinkSpheres(np.array([0, 1]), np.zeros((2, 3)), np.array([1.0, -1.0]))
    with pytest.raises(InvalidInputError):
        LinkSpheres(np.array([1, 0]), np.zeros((2, 3)), np.ones(2))
    with pytest.raises(InvalidInputError):
        LinkSpheres(np.array([0.0]), np.zeros((1, 3)), np.ones(1))
    with pytest.raises(InvalidInputError):
        sphere_centers_from_frames(np.zeros((2, 3, 4)), LinkSpheres(np.array([0]), np.zeros((1, 3)), np.ones(1)))
