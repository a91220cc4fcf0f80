"""The belief node's message checks (``regrasp_belief.validation``), without ROS running."""

from __future__ import annotations

import pytest
from geometry_msgs.msg import Pose as RosPose
from geometry_msgs.msg import PoseArray

from regrasp_belief import validation
from regrasp_common import names
from regrasp_common.core.errors import InvalidInputError


def test_an_empty_sample_set_is_refused_at_once() -> None:
    """On the samples topic it used to wait 0.5 s for scores before the core refused it."""
    with pytest.raises(InvalidInputError, match="at least one pose sample"):
        validation.samples_from_ros(PoseArray())


def test_a_sample_set_in_another_frame_is_refused() -> None:
    one = RosPose()
    one.orientation.w = 1.0
    good = PoseArray(poses=[one])
    good.header.frame_id = names.WORLD_FRAME
    assert len(validation.samples_from_ros(good)) == 1
    elsewhere = PoseArray(poses=[one])
    elsewhere.header.frame_id = "map"
    with pytest.raises(InvalidInputError, match="frame_id"):
        validation.samples_from_ros(elsewhere)
