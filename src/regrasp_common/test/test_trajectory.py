"""Trajectory values, validation reasons and time parameterisation."""

from __future__ import annotations

import numpy as np
import pytest

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.robot_model import build_robot_model
from regrasp_common.core.trajectory import Trajectory, time_parameterize, validate_trajectory

MODEL = build_robot_model()
NAMES = MODEL.joint_names


def _validate(trajectory: Trajectory, start: np.ndarray | None = None) -> Trajectory:
    return validate_trajectory(trajectory, joint_names=NAMES, lower=MODEL.lower_limits, upper=MODEL.upper_limits,
                               velocity_limits=MODEL.velocity_limits, start=start)


def test_valid_trajectory_is_returned_in_robot_order() -> None:
    q = np.tile(MODEL.home, (2, 1))
    q[1, 0] += 0.1
    shuffled = tuple(reversed(NAMES))
    trajectory = Trajectory(shuffled, np.array([0.0, 1.0]), q[:, ::-1])
    ordered = _validate(trajectory, start=MODEL.home)
    assert ordered.joint_names == NAMES
    assert np.allclose(ordered.positions, q)


@pytest.mark.parametrize("mutate, reason", [
    (lambda t: Trajectory(t.joint_names[:-1], t.times, t.positions[:, :-1]), "lacks joints"),
    (lambda t: Trajectory(("bogus",) + t.joint_names[1:], t.times, t.positions), "unknown joints"),
    (lambda t: Trajectory(t.joint_names, np.array([0.0, 0.0]), t.positions), "strictly increasing"),
    (lambda t: Trajectory(t.joint_names, t.times, np.where(np.arange(21) == 3, np.nan, t.positions)), "non-finite"),
    (lambda t: Trajectory(t.joint_names, t.times, t.positions + np.eye(21)[0] * 10), "outside"),
    (lambda t: Trajectory(t.joint_names, np.array([0.0, 0.01]), t.positions + np.outer([0, 1], np.eye(21)[1])),
     "rad/s"),
    (lambda t: Trajectory(t.joint_names, t.times[:0], t.positions[:0]), "no points"),
])
def test_invalid_trajectories_are_rejected_with_a_reason(mutate, reason: str) -> None:
    good = Trajectory(NAMES, np.array([0.0, 2.0]), np.tile(MODEL.home, (2, 1)))
    with pytest.raises(InvalidInputError, match=reason):
        _validate(mutate(good))


def test_first_point_far_from_the_robot_at_time_zero_is_rejected() -> None:
    q = MODEL.home + 0.3
    with pytest.raises(InvalidInputError, match="from the current"):
        _validate(Trajectory(NAMES, np.array([0.0]), q[None, :]), start=MODEL.home)
    # The same point later than t=0 is reached by interpolation, as in ros2_control.
    _validate(Trajectory(NAMES, np.array([2.0]), q[None, :]), start=MODEL.home)


def test_time_parameterize_respects_the_scaled_velocity_limits() -> None:
    rng = np.random.default_rng(4)
    waypoints = MODEL.home + rng.uniform(-0.3, 0.3, size=(6, 21))
    trajectory = time_parameterize(waypoints, joint_names=NAMES, velocity_limits=MODEL.velocity_limits,
                                   speed_scale=0.5)
    speed = np.abs(np.diff(trajectory.positions, axis=0)) / np.diff(trajectory.times)[:, None]
    assert np.all(speed <= 0.5 * MODEL.velocity_limits + 1e-9)
    _validate(trajectory, start=waypoints[0])


def test_sample_interpolates_and_holds() -> None:
    trajectory = Trajectory(("a", "b"), np.array([0.0, 1.0]), np.array([[0.0, 1.0], [1.0, 3.0]]))
    assert np.allclose(trajectory.sample(0.5), [0.5, 2.0])
    assert np.allclose(trajectory.sample(5.0), [1.0, 3.0])


def test_sample_is_np_interp_per_joint_to_the_bit() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        count = int(rng.integers(2, 30))
        times = np.cumsum(rng.uniform(0.001, 0.5, count)) - 0.2
        positions = rng.normal(size=(count, 21))
        trajectory = Trajectory(tuple(f"joint_{k}" for k in range(21)), times, positions)
        for t in np.concatenate([rng.uniform(times[0] - 0.1, times[-1] + 0.1, 40), times]):
            expected = np.array([np.interp(t, times, positions[:, k]) for k in range(21)])
            assert np.array_equal(trajectory.sample(float(t)), expected)
