"""Cloud preprocessing: bad clouds, the table plane, clusters, normals (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp_common.core.se3 import Pose
from regrasp_perception.core.extrinsic import DEFAULT_CAMERA_QUAT_XYZW, DEFAULT_CAMERA_XYZ, extrinsic_from_params
from regrasp_perception.core.scene import (
    SceneConfig,
    SceneError,
    estimate_normals,
    euclidean_clusters,
    extract_object,
    fit_plane,
    voxel_downsample,
)
from regrasp_sim.core.camera import CameraConfig

CONFIG = SceneConfig()


def _table(rng: np.random.Generator, tilt_deg: float = 0.0, offset: float = 0.0, n: int = 6000) -> np.ndarray:
    xy = rng.uniform([0.3, -0.4], [1.0, 0.4], size=(n, 2))
    pts = np.c_[xy, np.zeros(n)]
    return Rotation.from_euler("x", tilt_deg, degrees=True).apply(pts) + [0, 0, offset]


def test_default_extrinsic_is_the_sims_mount() -> None:
    truth = CameraConfig().optical_pose()
    believed = extrinsic_from_params(DEFAULT_CAMERA_XYZ, DEFAULT_CAMERA_QUAT_XYZW)
    assert believed.translation_distance(truth) < 1e-9
    assert believed.rotation_distance(truth) < 1e-7


@pytest.mark.parametrize("xyz, quat, reason", [
    ((0.0, 0.0), (0, 0, 0, 1), "3 finite"),
    ((0.0, np.nan, 0.0), (0, 0, 0, 1), "3 finite"),
    ((0.0, 0.0, 0.0), (0, 0, np.inf, 1), "4 finite"),
    ((0.0, 0.0, 0.0), (0, 0, 0.1, 0.1), "norm"),
])
def test_extrinsic_rejects_nonsense(xyz: tuple[float, ...], quat: tuple[float, ...], reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        extrinsic_from_params(xyz, quat)


def test_extrinsic_normalises_the_quaternion() -> None:
    pose = extrinsic_from_params((1, 2, 3), (0, 0, 0, 2.0))
    np.testing.assert_allclose(pose.quaternion, [0, 0, 0, 1])


@pytest.mark.parametrize("cloud, reason", [
    (np.zeros((0, 3)), "empty"),
    (np.full((500, 3), np.nan), "no finite point"),
])
def test_bad_clouds_raise_scene_errors(cloud: np.ndarray, reason: str) -> None:
    with pytest.raises(SceneError, match=reason):
        extract_object(cloud, Pose(), model_diameter=0.1, config=CONFIG, rng=np.random.default_rng(0))


def test_table_only_has_no_object() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(SceneError, match="no object above the table"):
        extract_object(_table(rng), Pose(), model_diameter=0.1, config=CONFIG, rng=rng)


def test_no_table_is_reported() -> None:
    rng = np.random.default_rng(0)
    wall = np.c_[np.full(3000, 0.8), rng.uniform(-0.3, 0.3, 3000), rng.uniform(0.0, 0.4, 3000)]
    with pytest.raises(SceneError, match="table"):
        extract_object(wall, Pose(), model_diameter=0.1, config=CONFIG, rng=rng)


def test_plane_fit_recovers_a_tilted_shifted_table() -> None:
    rng = np.random.default_rng(1)
    pts = np.vstack([_table(rng, tilt_deg=3.0, offset=0.02), rng.uniform([0.5, -0.1, 0.05], [0.6, 0.0, 0.2],
                                                                         size=(800, 3))])
    plane = fit_plane(pts, config=CONFIG, rng=rng)
    expected = Rotation.from_euler("x", 3.0, degrees=True).apply([0, 0, 1.0])
    assert np.degrees(np.arccos(np.clip(plane.normal @ expected, -1, 1))) < 0.05
    assert abs(plane.offset - 0.02 * expected[2]) < 1e-4
    np.testing.assert_allclose(plane.frame().rotation.apply([0, 0, 1.0]), plane.normal, atol=1e-9)


def test_clusters_separate_and_normals_face_the_camera() -> None:
    rng = np.random.default_rng(2)
    a = rng.normal([0.5, 0.0, 0.05], 0.01, size=(300, 3))
    b = rng.normal([0.8, 0.3, 0.05], 0.01, size=(200, 3))
    labels = euclidean_clusters(np.vstack([a, b]), 0.02)
    assert len(set(labels[:300])) == 1 and len(set(labels[300:])) == 1 and labels[0] != labels[300]
    flat = np.c_[rng.uniform(0, 0.1, (400, 2)), np.zeros(400)]
    normals = estimate_normals(flat, np.array([0.05, 0.05, 1.0]), 12)
    np.testing.assert_allclose(normals, np.tile([0, 0, 1.0], (400, 1)), atol=1e-6)
    down, down_n = voxel_downsample(flat, normals, 0.02)
    assert down.shape[0] <= 25 and np.allclose(np.linalg.norm(down_n, axis=1), 1.0)


def test_config_validates() -> None:
    with pytest.raises(ValueError):
        SceneConfig(workspace_min=(1.0, 0.0, 0.0), workspace_max=(0.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        SceneConfig(voxel_size=0.0)
