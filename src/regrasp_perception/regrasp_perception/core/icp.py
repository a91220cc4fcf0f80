"""Point-to-plane ICP of the model onto the scene surflets, full 6-DoF or planar (x, y, yaw).

Correspondences go scene -> model: each scene point, mapped into the object frame, takes
its nearest dense model sample (KD-tree built once per object), kept if closer than the
current gate and if the normals agree (the mug's wall is 5 mm thick: its inner and outer
surfaces differ by their normals, not by distance). Each step solves the linearised
``n . (s - (q + w x q + t)) = 0`` in the object frame by damped least squares; the planar
mode keeps only ``w_z, t_x, t_y`` (the object stays on its support plane, upright).
``refine_batch`` runs many such ICPs at once, each on its own scene points: one padded block
per ICP, one lookup-grid query per iteration for all of them (``ObjectTemplate.nearest_approx``;
the final score uses the exact KD-tree).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray
from regrasp_perception.core.model import GRID_EXACT_BOUND, ObjectTemplate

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
        return float(self.see_through_fractions(model_points, model_normals, np.asarray(pose)[None])[0])

    def see_through_fractions(self, model_points: FloatArray, model_normals: FloatArray, poses: FloatArray, *,
                              chunk: int = 64) -> FloatArray:
        """``see_through_fraction`` of each pose (B, 4, 4) at once (B,), ``chunk`` poses per pass."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        out = np.zeros(poses.shape[0])
        h, w = self.depth.shape
        for start in range(0, poses.shape[0], chunk):
            t = self.world_to_camera @ poses[start:start + chunk]
            rot_t = np.swapaxes(t[:, :3, :3], 1, 2)
            p = model_points @ rot_t + t[:, None, :3, 3]
            n = model_normals @ rot_t
            facing = (np.einsum("bmi,bmi->bm", n, p) < 0) & (p[..., 2] > 1e-3)
            owner, row = np.nonzero(facing)
            p = p[owner, row]
            u = np.rint(self.intrinsics[0, 0] * p[:, 0] / p[:, 2] + self.intrinsics[0, 2]).astype(np.int64)
            v = np.rint(self.intrinsics[1, 1] * p[:, 1] / p[:, 2] + self.intrinsics[1, 2]).astype(np.int64)
            inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
            observed = self.depth[v[inside], u[inside]]
            valid = np.isfinite(observed)
            owner = owner[inside][valid]
            through = observed[valid] > p[inside][valid, 2] + self.margin
            count = np.bincount(owner, minlength=t.shape[0])
            hits = np.bincount(owner, weights=through, minlength=t.shape[0])
            out[start:start + t.shape[0]] = np.where(count > 0, hits / np.maximum(count, 1), 0.0)
        return out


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
                owner: IntArray, gate: float, agreement: float
                ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Scene points (P, 3) in their owner's object frame (``poses[owner]``), their nearest dense
    model samples (exact, KD-tree) and normals (the kept ones: within ``gate``, normals
    agreeing), and the mask of kept points."""
    local, local_normals = _to_object_frames(poses, owner, points, normals)
    dist, index = template.tree.query(local, k=1, distance_upper_bound=gate)
    found = np.isfinite(dist)
    index = np.where(found, index, 0)
    model_normals = template.dense_normals[index]
    ok = found & (np.sum(local_normals * model_normals, axis=1) >= agreement)
    return local[ok], template.dense_points[index[ok]], model_normals[ok], ok


def _pad_by_owner(points: FloatArray, normals: FloatArray, owner: IntArray,
                  count: int) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Rows (P, 3) regrouped as (count, K, 3) blocks, block b holding ``owner == b``'s rows in
    their order, K the largest block; the padding repeats the block's first row (or is zero
    for an empty block). Returns points, normals and the (count, K) mask of real rows."""
    sizes = np.bincount(owner, minlength=count)
    width = max(int(sizes.max(initial=0)), 1)
    order = np.argsort(owner, kind="stable")
    sorted_owner = owner[order]
    firsts = np.cumsum(sizes) - sizes
    slot = np.arange(owner.size) - firsts[sorted_owner]
    real = np.zeros((count, width), dtype=bool)
    real[sorted_owner, slot] = True
    source = np.zeros((count, width), dtype=np.int64)
    source[sorted_owner, slot] = order
    source[~real] = np.broadcast_to(source[:, :1], real.shape)[~real]  # the block's first row
    if owner.size == 0:
        return np.zeros((count, width, 3)), np.zeros((count, width, 3)), real
    return points[source], normals[source], real


def refine_batch(template: ObjectTemplate, poses: FloatArray, points: FloatArray, normals: FloatArray,
                 owner: IntArray, *, planar: bool, config: IcpConfig,
                 view: DepthView | None = None) -> list[IcpResult]:
    """Refine B poses (B, 4, 4) at once, pose b on the scene surflets ``points[owner == b]``
    (with ``normals``): B independent ICPs, vectorised. The rows are regrouped into one
    padded (B, K, 3) block per pose (``_pad_by_owner``), so an iteration is a batched
    transform, one grid lookup for every row and batched normal equations (the padding
    weighs nothing)."""
    current = np.array(poses, dtype=np.float64).reshape(-1, 4, 4)
    count = current.shape[0]
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    owner = np.asarray(owner, dtype=np.int64)
    block_p, block_n, real = _pad_by_owner(points, normals, owner, count)
    width = real.shape[1]
    columns = [2, 3, 4] if planar else [0, 1, 2, 3, 4, 5]
    active = np.ones(count, dtype=bool)
    eye = np.eye(len(columns))
    for it in range(config.iterations):
        live = np.flatnonzero(active)
        if live.size == 0:
            break
        ratio = it / max(config.iterations - 1, 1)
        gate = config.max_distance * (config.min_distance / config.max_distance) ** ratio
        rot = current[live, :3, :3]
        rows_p, rows_n = (block_p, block_n) if live.size == count else (block_p[live], block_n[live])
        local = np.matmul(rows_p - current[live, None, :3, 3], rot).reshape(-1, 3)
        local_n = np.matmul(rows_n, rot).reshape(-1, 3)
        if gate <= GRID_EXACT_BOUND:  # the grid alone (ObjectTemplate.grid_lookup)
            index = template.grid_lookup(local)
            ok = index >= 0
            np.maximum(index, 0, out=index)
        else:
            dist, index = template.nearest_approx(local, upper_bound=gate)
            ok = dist <= gate
        model_n = template.dense_normals.take(index, axis=0, mode="clip")
        model_p = template.dense_points.take(index, axis=0, mode="clip")
        diff = local - model_p
        ok &= np.einsum("ij,ij->i", diff, diff) <= gate * gate
        ok &= real.reshape(-1) if live.size == count else real[live].reshape(-1)
        ok &= np.einsum("ij,ij->i", local_n, model_n) >= config.normal_agreement
        found = ok.reshape(live.size, width).sum(axis=1)
        residual = np.einsum("ij,ij->i", model_n, diff)
        if planar:  # w_z, t_x, t_y: (q x n)_z, n_x, n_y
            jac = np.stack([model_p[:, 0] * model_n[:, 1] - model_p[:, 1] * model_n[:, 0],
                            model_n[:, 0], model_n[:, 1]], axis=1)
        else:
            jac = np.concatenate([np.cross(model_p, model_n), model_n], axis=1)
        jac = jac.reshape(live.size, width, len(columns))
        weighted = jac * ok.reshape(live.size, width, 1)
        h = np.matmul(np.swapaxes(weighted, 1, 2), jac)
        g = np.matmul(np.swapaxes(weighted, 1, 2), residual.reshape(live.size, width, 1))[:, :, 0]
        keep = found >= 6
        active[live[~keep]] = False
        live, h, g = live[keep], h[keep], g[keep]
        if live.size == 0:
            break
        trace = np.maximum(np.trace(h, axis1=1, axis2=2), 1e-12)
        h += config.damping * trace[:, None, None] * eye
        solved = np.linalg.solve(h, g[:, :, None])[:, :, 0]
        delta = np.zeros((live.size, 6))
        delta[:, columns] = solved
        step = np.tile(np.eye(4), (live.size, 1, 1))
        step[:, :3, :3] = Rotation.from_rotvec(delta[:, :3]).as_matrix()
        step[:, :3, 3] = delta[:, 3:]
        current[live] = current[live] @ step
        still = (np.linalg.norm(delta[:, :3], axis=1) >= 1e-5) | (np.linalg.norm(delta[:, 3:], axis=1) >= 1e-6)
        active[live] = still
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
    see_through = np.zeros(count) if view is None else view.see_through_fractions(template.points,
                                                                                  template.normals, poses)
    out = []
    for b in range(count):
        fraction = float(inliers[b]) / max(int(total[b]), 1)
        rms = float(np.sqrt(squared[b] / inliers[b])) if inliers[b] else float("inf")
        out.append(IcpResult(pose=poses[b].copy(), inlier_fraction=fraction, see_through=float(see_through[b]),
                             rms=rms))
    return out


def score(template: ObjectTemplate, pose: FloatArray, points: FloatArray, normals: FloatArray, *,
          config: IcpConfig, view: DepthView | None = None) -> IcpResult:
    """``score_batch`` of one pose (4, 4) on all of ``points``."""
    owner = np.zeros(points.shape[0], dtype=np.int64)
    return score_batch(template, np.asarray(pose)[None], points, normals, owner, config=config, view=view)[0]
