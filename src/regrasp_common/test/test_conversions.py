"""Message round trips (no rclpy.init needed, as in nav2's conversion tests)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Pose as PoseMsg
from hypothesis import given, settings
from hypothesis import strategies as st
from std_msgs.msg import Header

from regrasp_common import conversions as cv
from regrasp_common.core.contacts import SOURCE_ENVIRONMENT, SOURCE_OBJECT, SensedContact, TactileObservation
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trajectory import Trajectory

finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite, finite).filter(
    lambda q: np.linalg.norm(q) > 1e-3))
def test_pose_round_trip(position: tuple[float, ...], quaternion: tuple[float, ...]) -> None:
    pose = Pose(np.array(position), np.array(quaternion))
    back = cv.pose_from_ros(cv.pose_to_ros(pose))
    assert np.allclose(back.position, pose.position)
    assert np.allclose(back.quaternion, pose.quaternion)


def test_nan_pose_is_rejected() -> None:
    msg = PoseMsg()
    msg.position.x = float("nan")
    msg.orientation.w = 1.0
    with pytest.raises(InvalidInputError):
        cv.pose_from_ros(msg)


def test_pose_rows_round_trip_bit_for_bit_and_agree_with_the_pose_conversion() -> None:
    rng = np.random.default_rng(7)
    rows = np.hstack([rng.normal(size=(300, 3)), rng.normal(size=(300, 4))])
    rows[:, 3:] /= np.linalg.norm(rows[:, 3:], axis=1, keepdims=True)
    header = Header(frame_id="world")
    msg = cv.pose_rows_to_ros(rows, header)
    assert msg.header.frame_id == "world" and len(msg.poses) == 300
    assert np.array_equal(cv.pose_rows_from_ros(msg.poses), rows)  # float64 both ways: exact
    poses = [Pose(r[:3], r[3:]) for r in rows]
    assert np.allclose(cv.pose_rows_from_ros(cv.pose_array_to_ros(poses, header).poses), rows, atol=1e-15)
    assert cv.pose_rows_from_ros([]).shape == (0, 7)


def test_trajectory_round_trip() -> None:
    trajectory = Trajectory(("a", "b"), np.array([0.0, 0.25, 1.5]), np.arange(6.0).reshape(3, 2))
    back = cv.trajectory_from_ros(cv.trajectory_to_ros(trajectory))
    assert back.joint_names == trajectory.joint_names
    assert np.allclose(back.times, trajectory.times)
    assert np.allclose(back.positions, trajectory.positions)


def test_ragged_trajectory_is_rejected() -> None:
    msg = cv.trajectory_to_ros(Trajectory(("a", "b"), np.array([0.0]), np.zeros((1, 2))))
    msg.points[0].positions = [0.0]
    with pytest.raises(InvalidInputError, match="positions"):
        cv.trajectory_from_ros(msg)


def test_cloud_round_trip_and_depth_image() -> None:
    points = np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32)
    back = cv.points_from_ros(cv.points_to_ros(points, Header(frame_id="cam")))
    assert np.allclose(back, points)
    depth = np.full((4, 5), 0.7, dtype=np.float32)
    depth[0, 0] = np.nan
    again = cv.depth_image_from_ros(cv.depth_image_to_ros(depth, Header()))
    assert np.isnan(again[0, 0]) and np.allclose(again[1:], 0.7)


def test_contacts_round_trip_keeps_observed_links_and_sources() -> None:
    observation = TactileObservation(
        (SensedContact("thumb_link_1", np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 1.0]), 0.5, 12.0,
                       SOURCE_OBJECT),
         SensedContact("index_link_2", np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.3, 8.0, SOURCE_ENVIRONMENT)),
        ("thumb_link_0", "thumb_link_1", "index_link_2"))
    back = cv.contacts_from_ros(cv.contacts_to_ros(observation, Header()))
    assert back.observed_links == observation.observed_links
    assert [c.link for c in back.contacts] == ["thumb_link_1", "index_link_2"]
    assert back.touched_environment
    assert np.allclose(back.contacts[0].position, [0.1, 0.2, 0.3])


def test_contact_with_nan_is_rejected() -> None:
    msg = cv.contacts_to_ros(TactileObservation(
        (SensedContact("a", np.zeros(3), np.ones(3), 0.1, 1.0, SOURCE_OBJECT),), ("a",)), Header())
    msg.contacts[0].position.x = float("nan")
    with pytest.raises(InvalidInputError, match="non-finite"):
        cv.contacts_from_ros(msg)


def test_strict_json_sends_non_finite_floats_as_null_and_numpy_as_plain_numbers() -> None:
    import json
    import math

    from regrasp_common.conversions import strict_json

    value = {"a": math.nan, "b": [1.0, math.inf, -math.inf], "c": np.float64(2.5), "d": np.int64(3),
             "e": np.array([0.5, np.nan]), "f": np.bool_(True), "g": "NaN"}
    text = strict_json(value)
    for token in ("NaN", "Infinity"):
        assert token not in text.replace('"NaN"', "")

    def refuse(name: str) -> None:
        raise AssertionError(name)

    assert json.loads(text, parse_constant=refuse) == {"a": None, "b": [1.0, None, None], "c": 2.5, "d": 3,
                                                       "e": [0.5, None], "f": True, "g": "NaN"}
