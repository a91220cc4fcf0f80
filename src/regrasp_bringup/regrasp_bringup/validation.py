"""Checks of what the orchestrator node receives on topics: the belief's estimate, particles
and hypotheses, and the sim's ground truth (for the record only). A message that fails is
never stored, so a malformed one cannot end a trial in flight. RunTrial goals are checked
by ``core.episode_machine.trial_from_goal``."""

from __future__ import annotations

from typing import Any

import numpy as np

from regrasp_common import conversions as cv
from regrasp_common import names
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.validation import MAX_POSES, checked_header, checked_length

WORLD = ("", names.WORLD_FRAME)


def _poses_are_sane(poses: Any, what: str) -> None:
    checked_pose_rows(cv.pose_rows_from_ros(poses), what)


def checked_pose_rows(values: np.ndarray, what: str) -> np.ndarray:
    """``values`` ((N, 7) pose rows) if every pose is finite with a quaternion of norm well
    above 0 (vectorised: particles are many); else InvalidInputError naming the first bad one."""
    finite = np.all(np.isfinite(values), axis=1)
    unit = np.linalg.norm(np.where(np.isfinite(values[:, 3:]), values[:, 3:], 0.0), axis=1) > 1e-6
    bad = np.flatnonzero(~(finite & unit))
    if bad.size:
        raise InvalidInputError(f"{what}: pose {int(bad[0])} (of {len(values)}) is non-finite or has a zero quaternion"
                                + (f"; {bad.size - 1} more" if bad.size > 1 else ""))
    return values


def check_topic_message(topic: str, msg: Any) -> None:
    """Raise InvalidInputError unless ``msg`` (received on ``topic``) is usable."""
    checked_header(msg.header, topic, WORLD)
    if topic == names.BELIEF_ESTIMATE:
        checked_length(msg.pose.covariance, f"{topic} covariance", expected=36)
        if not np.all(np.isfinite(np.asarray(msg.pose.covariance, dtype=np.float64))):
            raise InvalidInputError(f"{topic}: covariance has non-finite entries")
        _poses_are_sane([msg.pose.pose], topic)
    elif topic in (names.BELIEF_PARTICLES, names.BELIEF_HYPOTHESES):
        checked_length(msg.poses, f"{topic} poses", minimum=1, maximum=MAX_POSES)
        _poses_are_sane(msg.poses, topic)
    elif topic == names.GROUND_TRUTH_OBJECT_POSE:
        _poses_are_sane([msg.pose], topic)
    else:
        raise InvalidInputError(f"the orchestrator does not read {topic}")
