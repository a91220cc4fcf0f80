"""Checks of everything the sim node receives: trajectories (topic and ExecuteTrajectory),
CloseHand goals and SetupTrial requests. Each returns core values or raises
InvalidInputError naming the field at fault."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from typing import Any

import numpy as np

from regrasp_common import conversions as cv
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import Pose
from regrasp_common.core.trajectory import Trajectory, validate_trajectory
from regrasp_common.validation import checked_length, finite_in

MAX_DEPTH_DROPOUT = 0.95
MAX_DEPTH_NOISE = 0.05
"""[m] the largest SetupTrial.depth_noise_std."""
MAX_OCCLUDER_EXTENT = 2.0
"""[m] the largest side of an occluder box."""
MAX_PLACEMENT = 5.0
"""[m] the farthest an object or occluder may be placed from the world origin."""
MAX_THRESHOLD_SCALE = 100.0
MAX_HAND_SPEED = 10.0
"""[rad/s] the fastest CloseHand.speed (0 = 1 rad/s)."""
MAX_POINTS = 10_000


def trajectory_from_ros(msg: Any, robot: Any, start: np.ndarray) -> Trajectory:
    """A JointTrajectory the robot can follow from ``start`` (``validate_trajectory``)."""
    checked_length(msg.points, "trajectory points")  # none: validate_trajectory's "no points"
    checked_length(msg.joint_names, "trajectory joint names")  # which ones: validate_trajectory
    return validate_trajectory(cv.trajectory_from_ros(msg), joint_names=robot.joint_names,
                               lower=robot.lower_limits, upper=robot.upper_limits,
                               velocity_limits=robot.velocity_limits, start=start)


def guarded_options(guarded_links: Sequence[str], sensed_links: Collection[str],
                    threshold_scale: float) -> tuple[frozenset[str] | None, float]:
    """(watched links or None = all, threshold scale) of an ExecuteTrajectory goal."""
    unknown = sorted(set(guarded_links) - set(sensed_links))
    if unknown:
        raise InvalidInputError(f"guarded_links {unknown[:5]} are not torque-sensed links")
    scale = finite_in(threshold_scale, "threshold_scale", 0.0, MAX_THRESHOLD_SCALE) or 1.0
    return (frozenset(guarded_links) if guarded_links else None), scale


def masked_links(names: Sequence[str], phalanges: Collection[str]) -> frozenset[str]:
    """The ``masked_links`` of an ExecuteTrajectory goal: phalanges only (the palm's and the arm
    links' guard is never masked)."""
    checked_length(names, "masked_links")
    unknown = sorted(set(names) - set(phalanges))
    if unknown:
        raise InvalidInputError(f"masked_links {unknown[:5]} are not phalanges (the palm and the arm links' guard "
                                "is never masked)")
    return frozenset(names)


def hand_target(state: Any, hand_joint_names: Sequence[str]) -> dict[str, float]:
    """{hand joint: position} of a CloseHand target (unnamed hand joints keep their place)."""
    checked_length(state.name, "target joint names")
    if len(state.name) != len(state.position):
        raise InvalidInputError(f"target has {len(state.name)} names but {len(state.position)} positions")
    unknown = sorted(set(state.name) - set(hand_joint_names))
    if unknown:
        raise InvalidInputError(f"target names {unknown[:5]} are not hand joints")
    values = dict(zip(state.name, (float(v) for v in state.position)))
    if not all(np.isfinite(v) for v in values.values()):
        raise InvalidInputError("target has non-finite positions")
    return values


def hand_speed(speed: float) -> float:
    """CloseHand.speed [rad/s] (0 = 1 rad/s)."""
    return finite_in(speed, "speed [rad/s]", 0.0, MAX_HAND_SPEED) or 1.0


def placement(msg: Any, what: str) -> Pose:
    """A pose within MAX_PLACEMENT of the world origin."""
    pose = cv.pose_from_ros(msg)
    if float(np.linalg.norm(pose.position)) > MAX_PLACEMENT:
        raise InvalidInputError(f"{what} is {np.linalg.norm(pose.position):.3g} m from the origin "
                                f"(at most {MAX_PLACEMENT} m)")
    return pose


def setup_request(request: Any) -> tuple[Pose, list[tuple[Pose, tuple[float, float, float]]]]:
    """(object pose, occluders as (pose, full extents)) of a SetupTrial request whose noise and
    dropout are in range; the object name is checked by loading it."""
    pose = placement(request.object_pose, "object_pose")
    finite_in(request.depth_noise_std, "depth_noise_std [m]", 0.0, MAX_DEPTH_NOISE)
    finite_in(request.depth_dropout, "depth_dropout", 0.0, MAX_DEPTH_DROPOUT)
    if request.seed < 0:
        raise InvalidInputError(f"seed must be >= 0, got {request.seed}")
    checked_length(request.occluder_poses, "occluder_poses")
    if len(request.occluder_poses) != len(request.occluder_sizes):
        raise InvalidInputError(f"{len(request.occluder_poses)} occluder_poses but {len(request.occluder_sizes)} "
                                "occluder_sizes: they must pair up")
    occluders = []
    for k, (pose_msg, size_msg) in enumerate(zip(request.occluder_poses, request.occluder_sizes)):
        size = (float(size_msg.x), float(size_msg.y), float(size_msg.z))
        if not all(np.isfinite(v) and 0.0 < v <= MAX_OCCLUDER_EXTENT for v in size):
            raise InvalidInputError(f"occluder {k}: size {size} must be finite extents in (0, {MAX_OCCLUDER_EXTENT}] m")
        try:
            occluders.append((placement(pose_msg, f"occluder {k}"), size))
        except InvalidInputError as exc:
            raise InvalidInputError(f"occluder {k}: bad pose: {exc}") from exc
    return pose, occluders
