"""The compiled kernels against the numpy functions they replace (``core/field_kernels.py``)."""

from __future__ import annotations

import subprocess
import sys

import numba
import numpy as np

from regrasp_common.core import field_kernels
from regrasp_common.core.object_model import ObjectModel


@numba.njit
def _distances(quads, table, shape, origin, spacing, points):  # type: ignore[no-untyped-def]
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = field_kernels.field_distance(quads, table, shape, origin, spacing,
                                              points[i, 0], points[i, 1], points[i, 2])
    return out


@numba.njit
def _grid_distances(quads, shape, origin, spacing, points):  # type: ignore[no-untyped-def]
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = field_kernels.grid_distance(quads, shape, origin, spacing, points[i, 0], points[i, 1], points[i, 2])
    return out


def test_field_distance_is_distance_xyz_inside_the_grid_and_its_extension_outside(mug: ObjectModel) -> None:
    field = mug.field
    low, high = field.bounds
    rng = np.random.default_rng(0)
    inside = rng.uniform(low, high, size=(5000, 3))
    outside = rng.uniform(low - 0.05, high + 0.05, size=(5000, 3))
    outside = outside[np.any((outside < low) | (outside > high), axis=1)]
    arguments = field_kernels.field_arguments(field)
    # Inside: the same operations in the same order, so the same doubles.
    assert np.array_equal(_distances(*arguments, inside), field.distance(inside))
    assert np.array_equal(_grid_distances(*field_kernels.grid_arguments(field), inside), field.distance(inside))
    assert outside.shape[0] > 1000
    assert np.allclose(_distances(*arguments, outside), field.distance(outside), rtol=0, atol=1e-12)


def test_modules_that_load_observation_do_not_import_numba() -> None:
    # numba costs ~0.5 s to import: the nodes that never run a kernel must not pay it.
    code = ("import sys, regrasp_common.core.observation, regrasp_belief.core.likelihood; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "False"


def test_sphere_centers_are_sphere_centers_from_frames() -> None:
    from regrasp_common.core.kinematics import Kinematics
    from regrasp_common.core.link_spheres import build_link_spheres, sphere_centers_from_frames
    from regrasp_common.core.robot_model import build_robot_model

    robot = build_robot_model()
    kin = Kinematics(robot)
    spheres = build_link_spheres(robot)
    rng = np.random.default_rng(4)
    q = robot.home + rng.normal(0.0, 0.3, size=(25, robot.num_joints))
    frames = kin.forward(q)
    compiled = field_kernels.sphere_centers(frames, spheres.link_indices, spheres.centers)
    assert compiled.shape == (25, spheres.count, 3)
    assert np.allclose(compiled, sphere_centers_from_frames(frames, spheres), rtol=0, atol=1e-14)


def test_probes_inside_grid_tells_which_grown_boxes_the_grid_holds(mug: ObjectModel) -> None:
    low, high = mug.field.bounds
    center = 0.5 * (low + high)
    half = 0.5 * (high - low)
    grown = np.array([0.5 * half, half - 1e-3, half, [half[0] + 0.01, 0.0, 0.0]])
    assert field_kernels.probes_inside_grid(mug.field, center, grown).tolist() == [True, True, False, False]
