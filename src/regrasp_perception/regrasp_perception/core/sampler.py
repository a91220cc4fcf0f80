"""Stochastic pose sampling: many independent surflet-pair fits of the model to one cloud.

Per request: extract the object cluster (``scene``), then vote once for a random pool of
``num_references`` scene reference surflets (each reference's accumulator is independent
of the others, so voting once and drawing from the pool is the same as voting per fit).
Each fit draws its own random ``references_per_fit`` of them, clusters their pose
candidates (rotation distance modulo the object's symmetry), takes the cluster with the
most votes, and refines it with point-to-plane ICP. Score = ICP inlier fraction.

Upright prior (``upright``, default on): objects stand on the table, so candidates tilted
more than ``max_tilt_deg`` from the fitted table normal are discarded, the rest are
snapped upright onto the plane (object z = plane normal, origin ``rest_z`` above it), and
ICP is planar (x, y, yaw). The plane is fitted in the believed world, so a miscalibrated
extrinsic biases the fits exactly as it biases the table.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray, Pose
from regrasp_common.core.symmetry import symmetric_rotation_error
from regrasp_perception.core.icp import DepthView, IcpConfig, IcpResult, refine
from regrasp_perception.core.model import ObjectTemplate
from regrasp_perception.core.ppf import vote
from regrasp_perception.core.scene import ObjectCluster, Plane, SceneConfig, extract_object

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SamplerConfig:
    """Knobs of the fits."""

    num_references: int = 120
    """Scene reference surflets voted per request (the pool fits draw from)."""
    references_per_fit: int = 20
    """Reference surflets of one fit."""
    peaks: int = 2
    """Pose candidates kept per reference."""
    upright: bool = True
    """Use the physical prior: the object stands upright on the fitted table."""
    max_tilt_deg: float = 25.0
    """Candidates tilted more than this from the table normal are dropped (upright prior) [deg]."""
    cluster_distance: float = 0.02
    """Pose-clustering translation threshold [m]."""
    cluster_angle_deg: float = 20.0
    """Pose-clustering rotation threshold, modulo symmetry [deg]."""
    clusters_per_fit: int = 2
    """Heaviest pose clusters of a fit refined by ICP; the best-scoring one is the fit."""
    reuse_distance: float = 0.001
    """ICP starts closer than this [m] (and 1 deg) to an earlier start reuse its result."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    icp: IcpConfig = field(default_factory=IcpConfig)

    def __post_init__(self) -> None:
        if self.num_references < 1 or self.references_per_fit < 1 or self.peaks < 1:
            raise InvalidInputError("num_references, references_per_fit and peaks must be >= 1")
        if self.clusters_per_fit < 1 or self.reuse_distance < 0:
            raise InvalidInputError("clusters_per_fit >= 1 and reuse_distance >= 0")
        if not 0.0 < self.max_tilt_deg <= 180.0 or self.cluster_distance <= 0 or self.cluster_angle_deg <= 0:
            raise InvalidInputError("max_tilt_deg in (0, 180], cluster thresholds > 0")


@dataclass(frozen=True)
class PoseFit:
    pose: Pose
    """Object pose in the believed world."""
    score: float
    """Inlier fraction times (1 - see-through fraction), in [0, 1]."""
    votes: float
    """Votes of the winning pose cluster."""
    rms: float
    """Point-to-plane RMS of the inliers [m]."""


@dataclass(frozen=True)
class SampleResult:
    fits: tuple[PoseFit, ...]
    """Fits sorted by score, best first."""
    cluster: ObjectCluster
    timings: dict[str, float]
    """Wall time per stage [s]: scene, vote, fits, total."""

    @property
    def scores(self) -> FloatArray:
        return np.array([f.score for f in self.fits])

    def position_spread(self) -> float:
        """RMS distance of the fitted positions from their mean [m]."""
        positions = np.array([f.pose.position for f in self.fits])
        return float(np.sqrt(np.mean(np.sum((positions - positions.mean(axis=0)) ** 2, axis=1))))

    def rotation_spread(self, template: ObjectTemplate) -> float:
        """RMS rotation [rad] of the fits from the best one, modulo the object's symmetry."""
        quats = np.array([f.pose.quaternion for f in self.fits])
        errors = symmetric_rotation_error(quats, quats[0], template.symmetry)
        return float(np.sqrt(np.mean(errors ** 2)))


def _snap_upright(poses: FloatArray, plane: Plane, rest_z: float, max_tilt: float) -> tuple[FloatArray,
                                                                                           NDArray[np.bool_]]:
    """Rotate each pose's z onto the plane normal (smallest turn), set its height; mask of the kept ones."""
    z_axes = poses[:, :3, 2]
    cos = np.clip(z_axes @ plane.normal, -1.0, 1.0)
    keep = cos >= np.cos(max_tilt)
    axis = np.cross(z_axes, plane.normal)
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    rotvec = np.where(norm > 1e-12, axis / np.maximum(norm, 1e-12), 0.0) * np.arccos(cos)[:, None]
    turn = Rotation.from_rotvec(rotvec).as_matrix()
    out = poses.copy()
    out[:, :3, :3] = turn @ poses[:, :3, :3]
    height = plane.height(poses[:, :3, 3])
    out[:, :3, 3] = poses[:, :3, 3] - (height - rest_z)[:, None] * plane.normal
    return out, keep


def _best_clusters(poses: FloatArray, votes: FloatArray, template: ObjectTemplate,
                   config: SamplerConfig) -> list[tuple[FloatArray, float]]:
    """Greedy pose clustering in vote order; the ``clusters_per_fit`` heaviest clusters, each as
    its top pose with the clusters' vote-weighted mean position, and its votes."""
    order = np.argsort(votes)[::-1]
    poses, votes = poses[order], votes[order]
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    n = poses.shape[0]
    close_t = np.linalg.norm(poses[:, None, :3, 3] - poses[None, :, :3, 3], axis=2) < config.cluster_distance
    angles = symmetric_rotation_error(quats[:, None, :], quats[None, :, :], template.symmetry)
    close = close_t & (angles < np.radians(config.cluster_angle_deg))
    label = np.full(n, -1)
    for i in range(n):
        if label[i] < 0:
            members = close[i] & (label < 0)
            label[members] = i
    sums = np.bincount(label, weights=votes, minlength=n)
    out = []
    for best in np.argsort(sums)[::-1][:config.clusters_per_fit]:
        if sums[best] <= 0:
            break
        members = label == best
        pose = poses[best].copy()
        weights = votes[members] / float(votes[members].sum())
        pose[:3, 3] = weights @ poses[members, :3, 3]
        out.append((pose, float(sums[best])))
    return out


def _refine_cached(template: ObjectTemplate, initial: FloatArray, points: FloatArray, normals: FloatArray,
                   config: SamplerConfig, view: DepthView | None,
                   memo: list[tuple[FloatArray, IcpResult]]) -> IcpResult:
    """ICP from ``initial``, or the result of an earlier start within ``reuse_distance`` and 1 deg
    (ICP maps such starts to the same optimum; this only saves time)."""
    for start, result in memo:
        if (np.linalg.norm(start[:3, 3] - initial[:3, 3]) <= config.reuse_distance
                and np.trace(start[:3, :3].T @ initial[:3, :3]) >= 1.0 + 2.0 * np.cos(np.radians(1.0))):
            return result
    result = refine(template, initial, points, normals, planar=config.upright, config=config.icp, view=view)
    memo.append((initial, result))
    return result


def sample_poses(points_camera: NDArray[np.floating], extrinsic: Pose, template: ObjectTemplate, *,
                 num_fits: int, config: SamplerConfig, rng: np.random.Generator,
                 view: DepthView | None = None) -> SampleResult:
    """``num_fits`` independent fits of ``template`` to a depth cloud (optical frame, (N, 3)).

    ``view`` (the depth image rebuilt from the same cloud) enables the free-space check of
    the scores; without it the score is the inlier fraction alone.

    Raises ``SceneError`` (an ``InvalidInputError``) when the cloud shows no object, and
    ``InvalidInputError`` when no fit succeeds.
    """
    if num_fits < 1:
        raise InvalidInputError(f"num_fits must be >= 1, got {num_fits}")
    t0 = time.perf_counter()
    cluster = extract_object(points_camera, extrinsic, model_diameter=template.diameter, config=config.scene,
                             rng=rng)
    t1 = time.perf_counter()
    scene_p, scene_n = cluster.sampled_points, cluster.sampled_normals
    count = min(config.num_references, scene_p.shape[0])
    references = rng.choice(scene_p.shape[0], size=count, replace=False)
    candidates = vote(template.table, template.points, template.normals, scene_p, scene_n, references,
                      peaks=config.peaks)
    poses = candidates.poses.reshape(-1, 4, 4)
    votes = candidates.votes.reshape(-1)
    owner = np.repeat(np.arange(count), config.peaks)
    usable = votes > 0
    if config.upright:
        poses, upright = _snap_upright(poses, cluster.plane, template.rest_z, np.radians(config.max_tilt_deg))
        usable &= upright
    if not np.any(usable):
        raise InvalidInputError("no pose candidate: the cluster does not look like the model"
                                + (" standing upright" if config.upright else ""))
    t2 = time.perf_counter()
    fits: list[PoseFit] = []
    memo: list[tuple[FloatArray, IcpResult]] = []
    per_fit = min(config.references_per_fit, count)
    for _ in range(num_fits):
        chosen = np.zeros(count, dtype=bool)
        chosen[rng.choice(count, size=per_fit, replace=False)] = True
        mask = usable & chosen[owner]
        if not np.any(mask):
            mask = usable
        best: tuple[IcpResult, float] | None = None
        for initial, cluster_votes in _best_clusters(poses[mask], votes[mask], template, config):
            result = _refine_cached(template, initial, scene_p, scene_n, config, view, memo)
            if best is None or result.score > best[0].score:
                best = (result, cluster_votes)
        assert best is not None
        fits.append(PoseFit(pose=Pose.from_matrix(best[0].pose), score=best[0].score, votes=best[1],
                            rms=best[0].rms))
    t3 = time.perf_counter()
    fits.sort(key=lambda f: -f.score)
    timings = {"scene": t1 - t0, "vote": t2 - t1, "fits": t3 - t2, "total": t3 - t0}
    logger.debug("sampled %d fits in %.3f s", num_fits, timings["total"])
    return SampleResult(fits=tuple(fits), cluster=cluster, timings=timings)
