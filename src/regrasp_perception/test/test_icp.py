"""Point-to-plane ICP, planar and 6-DoF (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from regrasp_common.core.se3 import Pose
from regrasp_perception.core.icp import IcpConfig, refine
from regrasp_perception.core.model import ObjectTemplate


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
