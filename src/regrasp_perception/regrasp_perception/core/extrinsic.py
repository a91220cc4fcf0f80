"""The camera extrinsic perception believes: the optical frame's pose in world.

The defaults are the sim's true mount (``regrasp_sim.core.camera.CameraConfig()``: eye
(1.25, 0.45, 0.6), target (0.6, 0, 0.05), up z), computed once; a test checks they
still equal the sim's optical pose. A trial perturbs them to simulate miscalibration.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import Pose

DEFAULT_CAMERA_XYZ: tuple[float, float, float] = (1.25, 0.45, 0.6)
"""Optical-frame origin in world [m]."""
DEFAULT_CAMERA_QUAT_XYZW: tuple[float, float, float, float] = (
    0.4113424849960582, 0.7850752399900333, -0.41019733905736855, -0.21492410433014128)
"""Optical-frame orientation in world (x, y, z, w)."""


def extrinsic_from_params(xyz: Sequence[float], quat_xyzw: Sequence[float]) -> Pose:
    """Validate and build the extrinsic: 3 finite coordinates, 4 finite quaternion entries
    with norm > 0.5 (then normalised). Raises ``InvalidInputError`` with the reason."""
    position = np.asarray(list(xyz), dtype=np.float64)
    quaternion = np.asarray(list(quat_xyzw), dtype=np.float64)
    if position.shape != (3,) or not np.all(np.isfinite(position)):
        raise InvalidInputError(f"camera_xyz must be 3 finite numbers, got {list(xyz)}")
    if quaternion.shape != (4,) or not np.all(np.isfinite(quaternion)):
        raise InvalidInputError(f"camera_quat_xyzw must be 4 finite numbers, got {list(quat_xyzw)}")
    norm = float(np.linalg.norm(quaternion))
    if norm <= 0.5:
        raise InvalidInputError(f"camera_quat_xyzw has norm {norm:.3f} <= 0.5: not a rotation")
    return Pose(position, quaternion / norm)
