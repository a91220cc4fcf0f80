"""Point-to-plane ICP of the model onto the scene surflets, full 6-DoF or planar (x, y, yaw).

Correspondences go scene -> model: each scene point, mapped into the object frame, takes
its nearest dense model sample (KD-tree built once per object), kept if closer than the
current gate and if the normals agree (the mug's wall is 5 mm thick: its inner and outer
surfaces differ by their normals, not by distance). Each step solves the linearised
``n . (s - (q + w x q + t)) = 0`` in the object frame by damped least squares; the planar
mode keeps only ``w_z, t_x, t_y`` (the object stays on its support plane, upright).
``refine_batch`` runs many such ICPs at once, each on its own scene points (one KD-tree
query per iteration for all of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray
from regrasp_perception.core.model import ObjectTemplate

IntArray = NDArray[np.int64]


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

    def border_points(self, world_points: FloatArray, margin_px: int = 2) -> int:
        """How many of ``world_points`` (N, 3) project within ``margin_px`` of the image border."""
        p = world_points @ self.world_to_camera[:3, :3].T + self.world_to_camera[:3, 3]
        p = p[p[:, 2] > 1e-6]
        u = self.intrinsics[0, 0] * p[:, 0] / p[:, 2] + self.intrinsics[0, 2]
        v = self.intrinsics[1, 1] * p[:, 1] / p[:, 2] + self.intrinsics[1, 2]
        h, w = self.depth.shape
        near = (u < margin_px) | (v < margin_px) | (u > w - 1 - margin_px) | (v > h - 1 - margin_px)
        return int(near.sum())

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


def _to_object_frames(poses: FloatArray, owner: IntArray, points: FloatArray,
                      normals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Points and normals (P, 3) in their owner's object frame: ``R^T (p - t)``, ``R^T n``.

    Rows grouped by owner (non-decreasing, as ``refine_batch``'s callers stack them) are
    transformed one owner block at a time (a (rows, 3) @ (3, 3) product each); any other
    order per row."""
    if owner.size and np.all(owner[1:] >= owner[:-1]):
        local = np.empty(points.shape)
        local_normals = np.empty(normals.shape)
        present = np.unique(owner)
        starts = np.searchsorted(owner, present, side="left")
        stops = np.searchsorted(owner, present, side="right")
        for b, start, stop in zip(present.tolist(), starts.tolist(), stops.tolist()):
            rot = poses[b, :3, :3]
            np.matmul(points[start:stop] - poses[b, :3, 3], rot, out=local[start:stop])
            np.matmul(normals[start:stop], rot, out=local_normals[start:stop])
        return local, local_normals
    rot, pos = poses[owner, :3, :3], poses[owner, :3, 3]
    return np.einsum("pji,pj->pi", rot, points - pos), np.einsum("pji,pj->pi", rot, normals)


def _correspond(template: ObjectTemplate, poses: FloatArray, points: FloatArray, normals: FloatArray,
                owner: IntArray, gate: float, agreement: float, *, exact: bool = True
                ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Scene points (P, 3) in their owner's object frame (``poses[owner]``), their nearest dense
    model samples and normals (the kept ones), and the mask of kept points. ``exact`` False
    uses the template's lookup grid (``ObjectTemplate.nearest_approx``)."""
    local, local_normals = _to_object_frames(poses, owner, points, normals)
    if exact:
        dist, index = template.tree.query(local, k=1, distance_upper_bound=gate)
    else:
        dist, index = template.nearest_approx(local, upper_bound=gate)
        dist = np.where(dist <= gate, dist, np.inf)
    found = np.isfinite(dist)
    index = np.where(found, index, 0)
    model_normals = template.dense_normals[index]
    ok = found & (np.sum(local_normals * model_normals, axis=1) >= agreement)
    return local[ok], template.dense_points[index[ok]], model_normals[ok], ok


def _segment_sums(values: FloatArray, owner: IntArray, count: int) -> FloatArray:
    """Per-owner sums (count, ...) of ``values`` (K, ...) (rows of any owner order)."""
    flat = values.reshape(values.shape[0], -1)
    out = np.stack([np.bincount(owner, weights=flat[:, c], minlength=count) for c in range(flat.shape[1])], axis=1)
    return out.reshape((count,) + values.shape[1:])


def refine_batch(template: ObjectTemplate, poses: FloatArray, points: FloatArray, normals: FloatArray,
                 owner: IntArray, *, planar: bool, config: IcpConfig,
                 view: DepthView | None = None) -> list[IcpResult]:
    """Refine B poses (B, 4, 4) at once, pose b on the scene surflets ``points[owner == b]``
    (with ``normals``): B independent ICPs, vectorised (one KD-tree query per iteration)."""
    current = np.array(poses, dtype=np.float64).reshape(-1, 4, 4)
    count = current.shape[0]
    owner = np.asarray(owner, dtype=np.int64)
    columns = [2, 3, 4] if planar else [0, 1, 2, 3, 4, 5]
    active = np.ones(count, dtype=bool)
    eye = np.eye(len(columns))
    for it in range(config.iterations):
        if not np.any(active):
            break
        ratio = it / max(config.iterations - 1, 1)
        gate = config.max_distance * (config.min_distance / config.max_distance) ** ratio
        rows = active[owner]
        s, q, n, ok = _correspond(template, current, points[rows], normals[rows], owner[rows], gate,
                                  config.normal_agreement, exact=False)
        who = owner[rows][ok]
        found = np.bincount(who, minlength=count)
        active &= found >= 6
        jac = np.concatenate([np.cross(q, n), n], axis=1)[:, columns]
        residual = np.sum(n * (s - q), axis=1)
        h = _segment_sums(jac[:, :, None] * jac[:, None, :], who, count)
        g = _segment_sums(jac * residual[:, None], who, count)
        trace = np.maximum(np.trace(h, axis1=1, axis2=2), 1e-12)
        h += config.damping * trace[:, None, None] * eye
        solved = np.linalg.solve(h[active], g[active][:, :, None])[:, :, 0]
        delta = np.zeros((int(active.sum()), 6))
        delta[:, columns] = solved
        step = np.tile(np.eye(4), (delta.shape[0], 1, 1))
        step[:, :3, :3] = Rotation.from_rotvec(delta[:, :3]).as_matrix()
        step[:, :3, 3] = delta[:, 3:]
        current[active] = current[active] @ step
        still = (np.linalg.norm(delta[:, :3], axis=1) >= 1e-5) | (np.linalg.norm(delta[:, 3:], axis=1) >= 1e-6)
        active[np.flatnonzero(active)] = still
    return score_batch(template, current, points, normals, owner, config=config, view=view)


def refine(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray, *,
           planar: bool, config: IcpConfig, view: DepthView | None = None) -> IcpResult:
    """Refine ``pose`` (4, 4) so the model fits the scene surflets (N, 3) + normals (N, 3)."""
    owner = np.zeros(points.shape[0], dtype=np.int64)
    return refine_batch(template, np.asarray(pose)[None], points, normals, owner, planar=planar, config=config,
                        view=view)[0]


def score_batch(template: ObjectTemplate, poses: FloatArray, points: FloatArray, normals: FloatArray,
                owner: IntArray, *, config: IcpConfig, view: DepthView | None = None) -> list[IcpResult]:
    """Inlier fraction and RMS of each pose's scene surflets (``owner``) against the posed model,
    and the free-space check against ``view`` (the model's sparse ``points``/``normals`` samples)."""
    count = poses.shape[0]
    s, q, n, ok = _correspond(template, poses, points, normals, owner, config.inlier_threshold,
                              config.normal_agreement)
    who = owner[ok]
    inliers = np.bincount(who, minlength=count)
    total = np.bincount(owner, minlength=count)
    squared = np.bincount(who, weights=np.sum(n * (s - q), axis=1) ** 2, minlength=count)
    out = []
    for b in range(count):
        fraction = float(inliers[b]) / max(int(total[b]), 1)
        rms = float(np.sqrt(squared[b] / inliers[b])) if inliers[b] else float("inf")
        see_through = 0.0 if view is None else view.see_through_fraction(template.points, template.normals,
                                                                         poses[b])
        out.append(IcpResult(pose=poses[b].copy(), inlier_fraction=fraction, see_through=see_through, rms=rms))
    return out


def score(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray, *,
          config: IcpConfig, view: DepthView | None = None) -> IcpResult:
    """``score_batch`` of one pose (4, 4) on all of ``points``."""
    owner = np.zeros(points.shape[0], dtype=np.int64)
    return score_batch(template, np.asarray(pose)[None], points, normals, owner, config=config, view=view)[0]
