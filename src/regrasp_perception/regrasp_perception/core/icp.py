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
class DepthView:
    """What the camera saw, for the free-space check: a depth image rebuilt from the cloud."""

    depth: FloatArray
    """Depth [m] (H, W) along the optical axis; NaN = no return."""
    intrinsics: FloatArray
    """K (3, 3)."""
    world_to_camera: FloatArray
    """Inverse of the believed extrinsic (4, 4)."""
    margin: float = 0.01
    """A model point this much in front of the observed surface is seen through [m]."""

    @classmethod
    def from_cloud(cls, points_camera: FloatArray, intrinsics: FloatArray, width: int, height: int,
                   extrinsic: FloatArray, *, margin: float = 0.01) -> DepthView:
        """Project the finite cloud points (N, 3) (optical frame) into a (height, width) depth image."""
        pts = np.asarray(points_camera, dtype=np.float64)
        pts = pts[np.all(np.isfinite(pts), axis=1) & (pts[:, 2] > 1e-6)] if pts.size else pts.reshape(0, 3)
        depth = np.full((height, width), np.inf)
        u = np.rint(intrinsics[0, 0] * pts[:, 0] / pts[:, 2] + intrinsics[0, 2]).astype(np.int64)
        v = np.rint(intrinsics[1, 1] * pts[:, 1] / pts[:, 2] + intrinsics[1, 2]).astype(np.int64)
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        np.minimum.at(depth, (v[inside], u[inside]), pts[inside, 2])
        depth[np.isinf(depth)] = np.nan
        inverse = np.linalg.inv(np.asarray(extrinsic, dtype=np.float64))
        return cls(depth=depth, intrinsics=np.asarray(intrinsics, dtype=np.float64), world_to_camera=inverse,
                   margin=margin)

    def see_through_fraction(self, model_points: FloatArray, model_normals: FloatArray, pose: FloatArray) -> float:
        """Fraction of the posed model's camera-facing points (object frame (M, 3)) in the
        image with a valid depth that lie more than ``margin`` in front of the observed
        surface: the camera looked through where the model says there is material."""
        t = self.world_to_camera @ pose
        p = model_points @ t[:3, :3].T + t[:3, 3]
        n = model_normals @ t[:3, :3].T
        facing = (np.sum(n * p, axis=1) < 0) & (p[:, 2] > 1e-3)
        p = p[facing]
        u = np.rint(self.intrinsics[0, 0] * p[:, 0] / p[:, 2] + self.intrinsics[0, 2]).astype(np.int64)
        v = np.rint(self.intrinsics[1, 1] * p[:, 1] / p[:, 2] + self.intrinsics[1, 2]).astype(np.int64)
        h, w = self.depth.shape
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        observed = self.depth[v[inside], u[inside]]
        valid = np.isfinite(observed)
        if not np.any(valid):
            return 0.0
        return float(np.mean(observed[valid] > p[inside][valid, 2] + self.margin))


@dataclass(frozen=True)
class IcpResult:
    pose: FloatArray
    """Refined object pose (4, 4), model -> world."""
    inlier_fraction: float
    """Fraction of scene points that are inliers, in [0, 1]."""
    see_through: float
    """Fraction of the model's camera-facing points the camera saw through (0 without a view)."""
    rms: float
    """RMS point-to-plane residual of the inliers [m] (inf without inliers)."""

    @property
    def score(self) -> float:
        """Fit score in [0, 1]: inlier fraction times the share of the model not contradicted."""
        return self.inlier_fraction * (1.0 - self.see_through)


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
           planar: bool, config: IcpConfig, view: DepthView | None = None) -> IcpResult:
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
    return score(template, current, points, normals, config=config, view=view)


def score(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray, *,
          config: IcpConfig, view: DepthView | None = None) -> IcpResult:
    """Inlier fraction and RMS of the scene surflets against the posed model, and the
    free-space check against ``view`` (the model's sparse ``points``/``normals`` samples)."""
    s, q, n, ok = _correspond(template, pose, points, normals, config.inlier_threshold, config.normal_agreement)
    fraction = float(ok.sum()) / max(points.shape[0], 1)
    rms = float(np.sqrt(np.mean(np.sum(n * (s - q), axis=1) ** 2))) if s.shape[0] else float("inf")
    see_through = 0.0 if view is None else view.see_through_fraction(template.points, template.normals, pose)
    return IcpResult(pose=pose, inlier_fraction=fraction, see_through=see_through, rms=rms)
