"""A fixed pinhole depth camera rendered by pybullet, and its geometry.

Frames: the optical frame has ``z`` forward, ``x`` right and ``y`` down (REP 103's
``*_optical_frame``); pybullet's OpenGL camera looks along its ``-z`` with ``y`` up.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from regrasp_common.core.camera_mount import CameraMount
from regrasp_common.core.se3 import FloatArray

CameraConfig = CameraMount
"""Mount and intrinsics of the rendered camera: one definition, in ``regrasp_common``."""


def render_depth(config: CameraConfig, client_id: int) -> NDArray[np.float32]:
    """Metric depth along the optical axis [m], shape (height, width); NaN where nothing is hit."""
    view = p.computeViewMatrix(config.eye, config.target, config.up, physicsClientId=client_id)
    aspect = config.width / config.height
    projection = p.computeProjectionMatrixFOV(config.vertical_fov_deg, aspect, config.near,
                                              config.far, physicsClientId=client_id)
    _, _, _, buffer, _ = p.getCameraImage(config.width, config.height, view, projection,
                                          renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK,
                                          physicsClientId=client_id)
    return depth_from_buffer(np.asarray(buffer, dtype=np.float64).reshape(config.height, config.width),
                             near=config.near, far=config.far)


def depth_from_buffer(buffer: FloatArray, *, near: float, far: float) -> NDArray[np.float32]:
    """OpenGL's non-linear depth buffer in [0, 1] to metric depth [m]; the far plane becomes NaN."""
    depth = far * near / (far - (far - near) * buffer)
    depth[buffer >= 1.0 - 1e-7] = np.nan
    return depth.astype(np.float32)


def depth_to_points(depth: NDArray[np.float32], config: CameraConfig) -> NDArray[np.float32]:
    """Back-project valid depth pixels to points (M, 3) in the optical frame [m]."""
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    x = (u - config.cx) * z / config.fx
    y = (v - config.cy) * z / config.fy
    return np.stack([x, y, z], axis=1).astype(np.float32)
