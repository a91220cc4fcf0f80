"""The depth camera's fixed mount and pinhole intrinsics: facts the sim renders with and the
evaluator (the orchestrator) knows as the true extrinsic.

Frames: the optical frame has ``z`` forward, ``x`` right and ``y`` down (REP 103's
``*_optical_frame``). Pure numpy: rendering lives in ``regrasp_sim.core.camera``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray, Pose


@dataclass(frozen=True)
class CameraMount:
    """Mount and intrinsics of the depth camera."""

    eye: tuple[float, float, float] = (1.25, 0.45, 0.6)
    """Optical centre in world [m]."""
    target: tuple[float, float, float] = (0.6, 0.0, 0.05)
    """World point on the optical axis [m]."""
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    width: int = 320
    height: int = 240
    vertical_fov_deg: float = 45.0
    near: float = 0.1
    """Near clipping plane [m]."""
    far: float = 3.0
    """Far clipping plane [m]; returns beyond it are invalid (NaN)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise InvalidInputError("camera width and height must be positive")
        if not 0 < self.near < self.far:
            raise InvalidInputError("camera planes need 0 < near < far")
        if not 1.0 < self.vertical_fov_deg < 170.0:
            raise InvalidInputError("vertical_fov_deg must be in (1, 170)")

    @property
    def fy(self) -> float:
        return self.height / (2.0 * math.tan(math.radians(self.vertical_fov_deg) / 2.0))

    @property
    def fx(self) -> float:
        return self.fy  # square pixels

    # Principal point of pybullet's ER_TINY_RENDERER, measured (not the textbook (w-1)/2):
    # with it the back-projected table lands on z = 0 to 0.01 mm and model fits on noise-free
    # clouds are 0.05 mm off, against 2 mm and 2.4 mm with ((w-1)/2, (h-1)/2).
    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0 - 1.0

    def intrinsic_matrix(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def optical_pose(self) -> Pose:
        """Pose of the optical frame in world."""
        eye = np.asarray(self.eye, float)
        forward = np.asarray(self.target, float) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, float))
        if np.linalg.norm(right) < 1e-9:
            raise InvalidInputError("camera up vector is parallel to the optical axis")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, forward, eye
        return Pose.from_matrix(m)
