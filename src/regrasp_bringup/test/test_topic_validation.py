"""What the orchestrator (and the runner's particle log) accept from the belief's topics."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Header

from regrasp_bringup.validation import check_topic_message, checked_pose_rows
from regrasp_common import conversions as cv
from regrasp_common import names
from regrasp_common.core.errors import InvalidInputError


def _rows(count: int) -> np.ndarray:
    rows = np.zeros((count, 7))
    rows[:, 0] = np.linspace(0.5, 0.7, count)
    rows[:, 6] = 1.0
    return rows


def test_particles_pass_as_rows_and_a_bad_pose_is_named_with_the_count_of_the_others() -> None:
    rows = _rows(1000)
    msg = cv.pose_rows_to_ros(rows, Header(frame_id=names.WORLD_FRAME))
    check_topic_message(names.BELIEF_PARTICLES, msg)
    assert checked_pose_rows(cv.pose_rows_from_ros(msg.poses), "particles") is not None
    rows[17, 1] = np.nan
    rows[400, 3:] = 0.0
    with pytest.raises(InvalidInputError, match=r"pose 17 \(of 1000\) is non-finite or has a zero quaternion; 1 more"):
        check_topic_message(names.BELIEF_PARTICLES, cv.pose_rows_to_ros(rows, Header(frame_id=names.WORLD_FRAME)))
    with pytest.raises(InvalidInputError, match="frame"):
        check_topic_message(names.BELIEF_PARTICLES, cv.pose_rows_to_ros(_rows(3), Header(frame_id="camera")))
