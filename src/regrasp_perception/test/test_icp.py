"""Point-to-plane ICP, planar and 6-DoF (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp_common.core.se3 import Pose
from regrasp_perception.core.icp import DepthView, IcpConfig, _pad_by_owner, refine, refine_batch
from regrasp_perception.core.model import GRID_CELL, GRID_EXACT_BOUND, ObjectTemplate


def _visible_scene(tpl: ObjectTemplate, true: Pose, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    pts, nrm = tpl.dense_points[::8], tpl.dense_normals[::8]
    seen = nrm @ np.array([0.6, 0.4, 0.6]) > 0.1  # the side facing a camera up and to the side
    return (true.transform_points(pts[seen]) + rng.normal(0, 0.0007, (int(seen.sum()), 3)),
            true.rotation.apply(nrm[seen]))


@pytest.mark.parametrize("name", ["mug", "box"])
@pytest.mark.parametrize("planar", [True, False])
def test_icp_converges_from_a_perturbed_pose(templates: dict[str, ObjectTemplate], name: str, planar: bool) -> None:
    tpl = templates[name]
    rng = np.random.default_rng(5)
    true = Pose(np.array([0.6, 0.0, 0.0]), Rotation.from_euler("z", 0.4).as_quat())
    scene_p, scene_n = _visible_scene(tpl, true, rng)
    if planar:
        start = Pose(true.position + [0.006, -0.004, 0.0], (Rotation.from_euler("z", 0.12) * true.rotation).as_quat())
    else:
        start = Pose(true.position + [0.005, -0.004, 0.004],
                     (Rotation.from_rotvec([0.05, -0.04, 0.1]) * true.rotation).as_quat())
    result = refine(tpl, start.matrix(), scene_p, scene_n, planar=planar, config=IcpConfig())
    fitted = Pose.from_matrix(result.pose)
    assert fitted.translation_distance(true) < 0.0015
    assert np.degrees(fitted.rotation_distance(true)) < 1.0
    assert result.inlier_fraction > 0.9
    assert result.rms < 0.0015
    if planar:  # the planar mode never leaves the plane nor tilts
        assert abs(fitted.position[2] - start.position[2]) < 1e-9
        np.testing.assert_allclose(fitted.rotation.apply([0, 0, 1.0]), [0, 0, 1.0], atol=1e-9)


def test_score_of_a_wrong_pose_is_low(templates: dict[str, ObjectTemplate]) -> None:
    tpl = templates["box"]
    true = Pose(np.array([0.6, 0.0, 0.0]))
    scene_p, scene_n = _visible_scene(tpl, true, np.random.default_rng(6))
    right = refine(tpl, true.matrix(), scene_p, scene_n, planar=True, config=IcpConfig(iterations=0))
    wrong = Pose(true.position + [0.03, 0.03, 0.0])
    result = refine(tpl, wrong.matrix(), scene_p, scene_n, planar=True, config=IcpConfig(iterations=0))
    assert right.inlier_fraction > 0.95
    assert result.inlier_fraction < 0.3


def test_refine_batch_equals_one_refine_per_start(templates: dict[str, ObjectTemplate]) -> None:
    """Padded blocks of different sizes, rows given in any owner order: each ICP as if alone."""
    tpl = templates["mug"]
    rng = np.random.default_rng(9)
    true = Pose(np.array([0.6, 0.0, 0.0]), Rotation.from_euler("z", 0.4).as_quat())
    scene_p, scene_n = _visible_scene(tpl, true, rng)
    sizes = [scene_p.shape[0], scene_p.shape[0] // 2, scene_p.shape[0] // 3]
    starts = [Pose(true.position + [0.004 * k, -0.003, 0.0], (Rotation.from_euler("z", 0.1 * k) * true.rotation)
                   .as_quat()).matrix() for k in range(3)]
    rows = [rng.permutation(scene_p.shape[0])[:n] for n in sizes]
    owner = np.concatenate([np.full(n, k) for k, n in enumerate(sizes)])
    mixed = rng.permutation(owner.size)
    points, normals = np.concatenate([scene_p[r] for r in rows]), np.concatenate([scene_n[r] for r in rows])
    batch = refine_batch(tpl, np.array(starts), points[mixed], normals[mixed], owner[mixed], planar=True,
                         config=IcpConfig())
    for k in range(3):
        alone = refine(tpl, starts[k], scene_p[rows[k]], scene_n[rows[k]], planar=True, config=IcpConfig())
        np.testing.assert_allclose(batch[k].pose, alone.pose, atol=1e-9)
        assert batch[k].inlier_fraction == alone.inlier_fraction


def test_pad_by_owner_blocks() -> None:
    points = np.arange(18, dtype=float).reshape(6, 3)
    owner = np.array([2, 0, 2, 2, 0, 3])
    block_p, block_n, real = _pad_by_owner(points, -points, owner, 5)
    assert block_p.shape == (5, 3, 3)
    np.testing.assert_array_equal(real, [[1, 1, 0], [0, 0, 0], [1, 1, 1], [1, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(block_p[0], points[[1, 4, 1]])  # padding repeats the block's first row
    np.testing.assert_array_equal(block_p[2], points[[0, 2, 3]])
    np.testing.assert_array_equal(block_n[3], -points[[5, 5, 5]])


def test_grid_lookup_answers_as_the_tree_within_its_bound(templates: dict[str, ObjectTemplate]) -> None:
    """Below ``GRID_EXACT_BOUND`` the grid alone gives ``nearest_approx``'s answers with the tree
    fallback; every answer is within a cell diagonal of the exact nearest distance."""
    tpl = templates["mug"]
    rng = np.random.default_rng(12)
    near = tpl.dense_points[rng.choice(tpl.dense_points.shape[0], 4000)] + rng.normal(0, 0.008, (4000, 3))
    far = rng.uniform(-0.4, 0.4, (1000, 3))  # also outside the grid
    local = np.concatenate([near, far])
    for bound in (0.005, 0.015, GRID_EXACT_BOUND):
        fast_d, fast_i = tpl.nearest_approx(local, upper_bound=bound)
        slow_d, slow_i = tpl.nearest_approx(local, upper_bound=bound + 1e-7)  # the grid + tree path
        slow_found = slow_d <= bound
        np.testing.assert_array_equal(np.isfinite(fast_d), slow_found)
        np.testing.assert_array_equal(fast_i[slow_found], slow_i[slow_found])
        np.testing.assert_allclose(fast_d[slow_found], slow_d[slow_found], rtol=1e-12)
    exact, _ = tpl.tree.query(local)
    index = tpl.grid_lookup(local)
    answered = index >= 0
    grid_d = np.linalg.norm(local[answered] - tpl.dense_points[index[answered]], axis=1)
    assert np.all(grid_d >= exact[answered] - 1e-12)
    assert np.all(grid_d <= exact[answered] + np.sqrt(3.0) * GRID_CELL + 1e-12)
    assert not answered[4000:][np.abs(far).max(axis=1) > 0.3].any()  # far outside: no sample


def _see_through_by_definition(view: DepthView, model_p: np.ndarray, model_n: np.ndarray, pose: np.ndarray) -> float:
    t = view.world_to_camera @ pose
    p = model_p @ t[:3, :3].T + t[:3, 3]
    n = model_n @ t[:3, :3].T
    p = p[(np.sum(n * p, axis=1) < 0) & (p[:, 2] > 1e-3)]
    u = np.rint(view.intrinsics[0, 0] * p[:, 0] / p[:, 2] + view.intrinsics[0, 2]).astype(int)
    v = np.rint(view.intrinsics[1, 1] * p[:, 1] / p[:, 2] + view.intrinsics[1, 2]).astype(int)
    h, w = view.depth.shape
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    observed = view.depth[v[inside], u[inside]]
    valid = np.isfinite(observed)
    return float(np.mean(observed[valid] > p[inside][valid, 2] + view.margin)) if valid.any() else 0.0


def test_see_through_fractions_of_many_poses(templates: dict[str, ObjectTemplate]) -> None:
    tpl = templates["mug"]
    extrinsic = Pose(np.array([0.6, 0.0, 0.8]), Rotation.from_euler("x", np.pi).as_quat())  # looking down
    k = np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]])
    true = Pose(np.array([0.62, 0.01, 0.0]), Rotation.from_euler("z", 0.3).as_quat())
    cloud = extrinsic.inverse().transform_points(true.transform_points(tpl.dense_points))
    view = DepthView.from_cloud(cloud, k, 160, 120, extrinsic.matrix())
    rng = np.random.default_rng(2)
    poses = np.array([Pose(true.position + rng.normal(0, 0.03, 3) * [1, 1, 0],
                           Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_quat()).matrix()
                      for _ in range(70)] + [np.eye(4)])  # the last one out of view
    fractions = view.see_through_fractions(tpl.points, tpl.normals, poses, chunk=16)
    expected = [_see_through_by_definition(view, tpl.points, tpl.normals, p) for p in poses]
    np.testing.assert_allclose(fractions, expected, atol=1e-12)
    assert fractions[:70].max() > 0.2 and view.see_through_fraction(tpl.points, tpl.normals, true.matrix()) < 0.05
