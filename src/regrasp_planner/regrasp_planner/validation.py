"""Checks of everything the planner node receives: the belief's topics, PlanGrasp goals and
PlanRetreat requests. Each returns core values or raises InvalidInputError naming the field."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from regrasp_common import conversions as cv
from regrasp_common import names
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import Pose
from regrasp_common.validation import MAX_POSES, checked_header, checked_length, finite_in, stamp_seconds

WORLD = ("", names.WORLD_FRAME)
MAX_TIME_BUDGET = 600.0
"""[s] the longest PlanGrasp.time_budget accepted (0 = the node's ``time_budget``)."""
MAX_LIFT_HEIGHT = 1.0
"""[m] the highest PlanRetreat.lift_height accepted (0 = the node's ``lift_height``)."""
_DIGEST = re.compile(r"[0-9a-f]{12}")
_LEVELS = (0, 1, 2, 3)


def hypotheses_from_ros(msg: Any) -> tuple[list[Pose], float]:
    """(poses, stamp [s]) of a /belief/hypotheses PoseArray (world frame, >= 1 pose)."""
    stamp = checked_header(msg.header, names.BELIEF_HYPOTHESES, WORLD)
    checked_length(msg.poses, f"{names.BELIEF_HYPOTHESES} poses", minimum=1, maximum=MAX_POSES)
    poses, bad = [], []
    for index, pose in enumerate(msg.poses):
        try:
            poses.append(cv.pose_from_ros(pose))
        except InvalidInputError as exc:
            bad.append(f"p{index + 1} (poses[{index}]): {exc}")
    if bad:
        raise InvalidInputError("invalid hypotheses: " + "; ".join(bad[:3]) + (" ..." if len(bad) > 3 else ""))
    return poses, stamp


def particles_from_ros(msg: Any) -> tuple[np.ndarray, float]:
    """((N, 7) rows [x y z qx qy qz qw], stamp [s]) of a /belief/particles PoseArray (world frame;
    N = 0 while the belief is not initialised): finite, non-zero quaternions."""
    stamp = checked_header(msg.header, names.BELIEF_PARTICLES, WORLD)
    checked_length(msg.poses, f"{names.BELIEF_PARTICLES} poses", maximum=MAX_POSES)
    rows = cv.pose_rows_from_ros(msg.poses)
    bad = np.flatnonzero(~np.all(np.isfinite(rows), axis=1) | (np.linalg.norm(rows[:, 3:], axis=1) < 1e-9))
    if bad.size:
        raise InvalidInputError(f"{names.BELIEF_PARTICLES}: {bad.size} of {rows.shape[0]} particles are not finite "
                                f"poses with a non-zero quaternion (first: poses[{int(bad[0])}])")
    return rows, stamp


def covariance_diagonal_from_ros(msg: Any) -> np.ndarray:
    """The 6 variances of a /belief/estimate (world frame, finite pose, variances >= 0)."""
    checked_header(msg.header, names.BELIEF_ESTIMATE, WORLD)
    checked_length(msg.pose.covariance, f"{names.BELIEF_ESTIMATE} covariance", expected=36)
    _, covariance = cv.pose_with_covariance_from_ros(msg)
    diagonal = np.diag(covariance).copy()
    if not (np.all(np.isfinite(covariance)) and np.all(diagonal >= 0)):
        raise InvalidInputError(f"{names.BELIEF_ESTIMATE}: covariance must be finite with a non-negative diagonal")
    return diagonal


def weights_from_ros(msg: Any) -> tuple[float, np.ndarray]:
    """(stamp [s], weights) of a /belief/hypothesis_weights (finite, >= 0, positive sum)."""
    stamp = checked_header(msg.header, names.BELIEF_HYPOTHESIS_WEIGHTS, WORLD)
    checked_length(msg.weights, f"{names.BELIEF_HYPOTHESIS_WEIGHTS} weights", minimum=1)
    weights = np.asarray(msg.weights, dtype=np.float64)
    if not (np.all(np.isfinite(weights)) and np.all(weights >= 0) and weights.sum() > 0):
        raise InvalidInputError(f"{names.BELIEF_HYPOTHESIS_WEIGHTS}: weights must be finite, >= 0, "
                                f"with a positive sum")
    return stamp, weights


def belief_digest_from_status(msg: Any) -> str | None:
    """The observation-model digest in the belief node's status (None if it carries none).
    Refuses an array without exactly one status named like the belief node, an unknown
    level, or a digest that is not 12 hex digits."""
    checked_length(msg.status, f"{names.status_topic(names.BELIEF_NODE)} status", minimum=1)
    mine = [s for s in msg.status if s.name == names.BELIEF_NODE]
    if len(mine) != 1 or len(msg.status) != 1:
        raise InvalidInputError(f"{names.status_topic(names.BELIEF_NODE)}: expected one status named "
                                f"{names.BELIEF_NODE!r}, got {[s.name for s in msg.status][:5]}")
    status = mine[0]
    level = status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)  # a ROS byte
    if level not in _LEVELS:
        raise InvalidInputError(f"{names.status_topic(names.BELIEF_NODE)}: unknown level {level}")
    checked_length(status.values, f"{names.status_topic(names.BELIEF_NODE)} values")
    digest = None
    for value in status.values:
        if value.key == "observation_digest":
            if not _DIGEST.fullmatch(value.value):
                raise InvalidInputError(f"{names.status_topic(names.BELIEF_NODE)}: observation_digest "
                                        f"{value.value[:40]!r} is not 12 hex digits")
            digest = value.value
    return digest


def start_from_ros(state: Any, joint_names: Sequence[str]) -> np.ndarray:
    """The start configuration of a JointState naming exactly the robot's joints."""
    checked_length(state.name, "start joint names")
    if len(state.name) != len(joint_names):
        raise InvalidInputError(f"start has {len(state.name)} joints, expected {len(joint_names)}")
    return cv.joint_positions_from_ros(state, joint_names)


def plan_request(strategy: str, strategies: Sequence[str], time_budget: float, default_budget: float,
                 belief_min_stamp: Any) -> tuple[float, float]:
    """(budget [s], belief_min_stamp [s]) of a PlanGrasp goal; refuses an unknown strategy."""
    if strategy not in strategies:
        raise InvalidInputError(f"unknown strategy {strategy[:40]!r} (known: {sorted(strategies)})")
    budget = finite_in(time_budget, "time_budget [s]", 0.0, MAX_TIME_BUDGET) or default_budget
    return budget, stamp_seconds(belief_min_stamp, "belief_min_stamp")


def lift_height(value: float, default: float) -> float:
    """PlanRetreat.lift_height [m] (0 = ``default``)."""
    return finite_in(value, "lift_height [m]", 0.0, MAX_LIFT_HEIGHT) or default
