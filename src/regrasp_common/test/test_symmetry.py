"""Symmetry-aware orientation errors (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import quaternion_distance
from regrasp_common.core.symmetry import (
    Symmetry,
    symmetric_quaternion_distance,
    symmetric_rotation_error,
)

Z = np.array([0.0, 0.0, 1.0])
NONE = Symmetry()
SQUARE = Symmetry(kind="discrete", axis=Z, order=4)
ROUND = Symmetry(kind="continuous", axis=Z)


def _random_quaternions(seed: int, count: int) -> np.ndarray:
    return Rotation.random(count, random_state=np.random.default_rng(seed)).as_quat()


def test_no_symmetry_is_the_geodesic_angle() -> None:
    a, b = _random_quaternions(0, 50), _random_quaternions(1, 50)
    expected = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    assert np.allclose(symmetric_rotation_error(a, b, NONE), expected)
    assert np.allclose(symmetric_quaternion_distance(a, b, NONE), quaternion_distance(a, b))


def test_discrete_symmetry_forgives_its_rotations_only() -> None:
    true = Rotation.from_quat(_random_quaternions(2, 20))
    for k in range(4):
        est = true * Rotation.from_rotvec(Z * k * np.pi / 2)
        assert np.allclose(symmetric_rotation_error(est.as_quat(), true.as_quat(), SQUARE), 0.0, atol=1e-7)
    est = true * Rotation.from_rotvec(Z * np.radians(50.0))
    assert np.allclose(symmetric_rotation_error(est.as_quat(), true.as_quat(), SQUARE), np.radians(40.0))
    tilted = true * Rotation.from_rotvec([np.radians(30.0), 0.0, 0.0])
    assert np.allclose(symmetric_rotation_error(tilted.as_quat(), true.as_quat(), SQUARE), np.radians(30.0))


def test_continuous_symmetry_is_the_angle_between_the_axes() -> None:
    true = Rotation.from_quat(_random_quaternions(3, 20))
    spun = true * Rotation.from_rotvec(Z * 1.234)
    assert np.allclose(symmetric_rotation_error(spun.as_quat(), true.as_quat(), ROUND), 0.0, atol=1e-7)
    tilt = true * Rotation.from_rotvec([0.0, 0.4, 0.0]) * Rotation.from_rotvec(Z * 2.0)
    assert np.allclose(symmetric_rotation_error(tilt.as_quat(), true.as_quat(), ROUND), 0.4)
    assert np.allclose(symmetric_quaternion_distance(tilt.as_quat(), true.as_quat(), ROUND),
                       1.0 - np.cos(0.2))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_continuous_error_is_the_minimum_over_spins(seed: int) -> None:
    """Brute force over 3600 spins about the axis agrees with the closed form, for a
    random (not necessarily z) axis; and the error is never above the plain angle."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    symmetry = Symmetry(kind="continuous", axis=axis)
    q_est, q_true = Rotation.random(2, random_state=rng).as_quat()
    spins = Rotation.from_rotvec(np.linspace(0, 2 * np.pi, 3600, endpoint=False)[:, None] * symmetry.axis)
    brute = ((Rotation.from_quat(q_true).inv() * Rotation.from_quat(q_est)) * spins).magnitude().min()
    closed = float(symmetric_rotation_error(q_est, q_true, symmetry))
    assert closed <= brute + 1e-9
    assert closed == pytest.approx(brute, abs=2e-3)
    assert closed <= float(symmetric_rotation_error(q_est, q_true, NONE)) + 1e-12


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), order=st.integers(1, 8))
def test_errors_are_symmetric_invariant_and_bounded(seed: int, order: int) -> None:
    """Swapping the arguments, applying a world rotation to both, a group element to
    either, or flipping quaternion signs leaves the error unchanged."""
    rng = np.random.default_rng(seed)
    symmetry = Symmetry(kind="discrete", axis=rng.normal(size=3), order=order)
    est, true, world = Rotation.random(3, random_state=rng)
    element = Rotation.from_rotvec(symmetry.axis * 2 * np.pi * int(rng.integers(order)) / order)
    error = float(symmetric_rotation_error(est.as_quat(), true.as_quat(), symmetry))
    assert 0.0 <= error <= np.pi + 1e-12
    for a, b in ((true, est), (world * est, world * true), (est * element, true), (est, true * element)):
        assert float(symmetric_rotation_error(a.as_quat(), b.as_quat(), symmetry)) == pytest.approx(error, abs=1e-9)
    assert float(symmetric_rotation_error(-est.as_quat(), true.as_quat(), symmetry)) == pytest.approx(error, abs=1e-9)
    distance = float(symmetric_quaternion_distance(est.as_quat(), true.as_quat(), symmetry))
    assert distance == pytest.approx(1.0 - np.cos(error / 2.0), abs=1e-12)


def test_broadcasting_shapes() -> None:
    est = _random_quaternions(4, 12).reshape(3, 4, 4)
    true = _random_quaternions(5, 1)[0]
    for symmetry in (NONE, SQUARE, ROUND):
        assert symmetric_rotation_error(est, true, symmetry).shape == (3, 4)
        assert symmetric_quaternion_distance(est, true, symmetry).shape == (3, 4)


def test_bad_inputs_raise() -> None:
    with pytest.raises(InvalidInputError):
        Symmetry(kind="helical")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError):
        Symmetry(kind="discrete", axis=np.zeros(3), order=2)
    with pytest.raises(InvalidInputError):
        Symmetry(kind="discrete", axis=Z, order=0)
    with pytest.raises(InvalidInputError):
        symmetric_rotation_error(np.zeros(4), np.array([0, 0, 0, 1.0]), NONE)
    with pytest.raises(InvalidInputError):
        symmetric_rotation_error(np.ones(3), np.array([0, 0, 0, 1.0]), NONE)
    with pytest.raises(InvalidInputError):
        ROUND.elements()
    assert SQUARE == Symmetry(kind="discrete", axis=2 * Z, order=4)
