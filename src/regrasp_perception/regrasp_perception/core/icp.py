"""Point-to-plane ICP of the model onto the scene surflets, full 6-DoF or planar (x, y, yaw).

Correspondences go scene -> model: each scene point, mapped into the object frame, takes
its nearest dense model sample (KD-tree built once per object), kept if closer than the
current gate and if the normals agree (the mug's wall is 5 mm thick: its inner and outer
surfaces differ by their normals, not by distance). Each step solves the linearised
``n . (s - (q + w x q + t)) = 0`` in the object frame by damped least squares; the planar
mode keeps only ``w_z, t_x, t_y`` (the object stays on its support plane, upright).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray
from regrasp_perception.core.model import ObjectTemplate


@dataclass(frozen=True)
class IcpConfig:
    iterations: int = 20
    max_distance: float = 0.015
    """Initial correspondence gate [m]; it shrinks geometrically to ``min_distance``."""
    min_distance: float = 0.005
    """Final correspondence gate [m]."""
    inlier_threshold: float = 0.004
    """A scene point within this of the posed model (normals agreeing) is an inlier [m]."""
    normal_agreement: float = 0.5
    """Smallest cosine between scene and model normals of a correspondence."""
    damping: float = 1e-6
    """Levenberg damping (keeps unobservable directions, e.g. a cylinder's yaw, still)."""

    def __post_init__(self) -> None:
        if self.iterations < 0 or not (0 < self.min_distance <= self.max_distance) or self.inlier_threshold <= 0:
            raise InvalidInputError("ICP needs iterations >= 0 and 0 < min_distance <= max_distance")


@dataclass(frozen=True)
class IcpResult:
    pose: FloatArray
    """Refined object pose (4, 4), model -> world."""
    inlier_fraction: float
    """Fraction of scene points that are inliers, in [0, 1]."""
    rms: float
    """RMS point-to-plane residual of the inliers [m] (inf without inliers)."""


def _correspond(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray,
                gate: float, agreement: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    rot, pos = pose[:3, :3], pose[:3, 3]
    local = (points - pos) @ rot
    local_normals = normals @ rot
    dist, index = template.tree.query(local, k=1, distance_upper_bound=gate)
    found = np.isfinite(dist)
    index = np.where(found, index, 0)
    model_normals = template.dense_normals[index]
    ok = found & (np.sum(local_normals * model_normals, axis=1) >= agreement)
    return local[ok], template.dense_points[index[ok]], model_normals[ok], ok


def refine(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray, *,
           planar: bool, config: IcpConfig) -> IcpResult:
    """Refine ``pose`` (4, 4) so the model fits the scene surflets (N, 3) + normals (N, 3)."""
    current = np.array(pose, dtype=np.float64)
    columns = [2, 3, 4] if planar else [0, 1, 2, 3, 4, 5]
    for it in range(config.iterations):
        ratio = it / max(config.iterations - 1, 1)
        gate = config.max_distance * (config.min_distance / config.max_distance) ** ratio
        s, q, n, _ = _correspond(template, current, points, normals, gate, config.normal_agreement)
        if s.shape[0] < 6:
            break
        jac = np.concatenate([np.cross(q, n), n], axis=1)[:, columns]
        residual = np.sum(n * (s - q), axis=1)
        h = jac.T @ jac
        h += config.damping * np.eye(len(columns)) * max(float(np.trace(h)), 1e-12)
        delta = np.zeros(6)
        delta[columns] = np.linalg.solve(h, jac.T @ residual)
        step = np.eye(4)
        step[:3, :3] = Rotation.from_rotvec(delta[:3]).as_matrix()
        step[:3, 3] = delta[3:]
        current = current @ step
        if np.linalg.norm(delta[:3]) < 1e-5 and np.linalg.norm(delta[3:]) < 1e-6:
            break
    return score(template, current, points, normals, config=config)


def score(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray, *,
          config: IcpConfig) -> IcpResult:
    """Inlier fraction and RMS of the scene surflets against the posed model."""
    s, q, n, ok = _correspond(template, pose, points, normals, config.inlier_threshold, config.normal_agreement)
    fraction = float(ok.sum()) / max(points.shape[0], 1)
    rms = float(np.sqrt(np.mean(np.sum(n * (s - q), axis=1) ** 2))) if s.shape[0] else float("inf")
    return IcpResult(pose=pose, inlier_fraction=fraction, rms=rms)
