"""Stochastic pose sampling: ``num_fits`` independent surflet-pair fits of the model to one cloud.

Per request the object's cluster is extracted once (``scene``: believed-world transform,
table plane, Euclidean clusters, camera-facing normals). Then every fit is its own model
fit, as in the authors' ``createQuery`` + ``maximum()`` repeated ``kernels`` times:

1. its own scene: a random ``fit_fraction`` of the cluster points, voxel-downsampled on a
   grid with its own random offset (so no two fits see the same surflets);
2. its own ``references_per_fit`` reference surflets, drawn from that scene and voted
   against that scene only (``ppf.vote`` with one segment per fit);
3. its own pose clustering of those candidates (rotation distance modulo the object's
   symmetry) and point-to-plane ICP of its ``clusters_per_fit`` heaviest clusters on its
   own scene; the best-scoring one is the fit. Score = ICP inlier fraction times the
   share of the model the camera did not see through.

Nothing is shared between fits but the cluster and the table plane, and no noise is
added: the fits' spread is the cloud's own ambiguity (a hidden mug handle leaves the yaw
open, a sparse, noisy or occluded view moves translation, a box's faces give its
symmetric flips). All fits' voting runs in one vectorised call and all their ICPs in one
batched ICP (``icp.refine_batch``).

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
from regrasp_perception.core.icp import DepthView, IcpConfig, IcpResult, refine_batch
from regrasp_perception.core.model import ObjectTemplate
from regrasp_perception.core.ppf import vote
from regrasp_perception.core.scene import ObjectCluster, Plane, SceneConfig, SceneError, extract_object

logger = logging.getLogger(__name__)
IntArray = NDArray[np.int64]
BORDER_MARGIN_PX = 2
"""A cluster point this close to the image border [px] means the object may be cut off."""
BORDER_MIN_POINTS = 5
"""Cluster points near the border that make the object count as cut."""


@dataclass(frozen=True)
class SamplerConfig:
    """Knobs of the fits."""

    fit_fraction: float = 0.5
    """Fraction of the cluster points each fit draws (its own random subsample)."""
    references_per_fit: int = 8
    """Reference surflets of one fit, drawn from its own subsample."""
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
    clusters_per_fit: int = 3
    """Heaviest pose clusters of a fit refined by ICP; the best-scoring one is the fit."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    icp: IcpConfig = field(default_factory=IcpConfig)

    def __post_init__(self) -> None:
        if self.references_per_fit < 1 or self.peaks < 1 or self.clusters_per_fit < 1:
            raise InvalidInputError("references_per_fit, peaks and clusters_per_fit must be >= 1")
        if not 0.0 < self.fit_fraction <= 1.0:
            raise InvalidInputError(f"fit_fraction must be in (0, 1], got {self.fit_fraction}")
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
    """Wall time per stage [s]: scene (cluster), vote (subsamples + voting), fits (clustering + ICP), total."""
    failed: int = 0
    """Fits that found no candidate or no inlier (left out of ``fits``)."""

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


def _closeness(poses: FloatArray, quats: FloatArray, groups: list[IntArray], template: ObjectTemplate,
               config: SamplerConfig) -> list[NDArray[np.bool_]]:
    """For each group of candidate indices (n_g,), the (n_g, n_g) mask of its pairs within the
    pose-clustering thresholds (translation, rotation modulo the object's symmetry), with the
    pairs of every group computed in one batch. ``quats``: the candidates' xyzw quaternions."""
    sizes = [g.size for g in groups]
    if not groups or sum(sizes) == 0:
        return [np.zeros((n, n), dtype=bool) for n in sizes]
    first = np.concatenate([np.repeat(g, g.size) for g in groups])
    second = np.concatenate([np.tile(g, g.size) for g in groups])
    close = np.linalg.norm(poses[first, :3, 3] - poses[second, :3, 3], axis=1) < config.cluster_distance
    close &= symmetric_rotation_error(quats[first], quats[second], template.symmetry) < np.radians(
        config.cluster_angle_deg)
    bounds = np.cumsum([0] + [n * n for n in sizes])
    return [close[bounds[k]:bounds[k + 1]].reshape(n, n) for k, n in enumerate(sizes)]


def _best_clusters(poses: FloatArray, votes: FloatArray, template: ObjectTemplate,
                   config: SamplerConfig, quats: FloatArray | None = None,
                   close: NDArray[np.bool_] | None = None) -> list[tuple[FloatArray, float]]:
    """Greedy pose clustering in vote order; the ``clusters_per_fit`` heaviest clusters, each as
    its top pose with the clusters' vote-weighted mean position, and its votes. ``quats``: the
    poses' rotations as quaternions (N, 4) xyzw, when the caller has them; ``close``: the
    (N, N) mask of the pairs within the thresholds *in vote order* (``_closeness`` of the
    poses in ``np.argsort(votes)[::-1]`` order), when the caller has it."""
    order = np.argsort(votes)[::-1]
    poses, votes = poses[order], votes[order]
    n = poses.shape[0]
    if close is None:
        quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat() if quats is None else quats[order]
        close = _closeness(poses, quats, [np.arange(n)], template, config)[0]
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


def _fit_scenes(cluster: ObjectCluster, num_fits: int, fraction: float, voxel: float,
                rng: np.random.Generator) -> tuple[FloatArray, FloatArray, IntArray]:
    """Each fit's own scene: a random ``fraction`` of the cluster points, voxel-averaged on a
    grid shifted by a random offset. Returns the stacked surflets (S, 3), normals (S, 3) and
    each fit's ``[start, stop)`` rows (num_fits, 2)."""
    n = cluster.points.shape[0]
    fit, point = np.nonzero(rng.random((num_fits, n)) < fraction)
    offsets = rng.uniform(0.0, voxel, size=(num_fits, 3))
    cells = np.floor((cluster.points[point] + offsets[fit]) / voxel).astype(np.int64)
    # (fit, cell) as one integer, in the lexicographic order of the rows (fit first): the
    # surflets come out in the same order as a row-wise unique would give them.
    cells -= cells.min(axis=0, initial=0)
    extent = cells.max(axis=0, initial=0) + 1
    keys = ((fit * extent[0] + cells[:, 0]) * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]
    unique_keys, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    cell_fit = unique_keys // (extent[0] * extent[1] * extent[2])
    sums = np.stack([np.bincount(inverse, weights=cluster.points[point, c], minlength=counts.size)
                     for c in range(3)], axis=1)
    nsums = np.stack([np.bincount(inverse, weights=cluster.normals[point, c], minlength=counts.size)
                      for c in range(3)], axis=1)
    norms = np.linalg.norm(nsums, axis=1)
    keep = norms > 1e-6
    owner = cell_fit[keep]
    points, normals = sums[keep] / counts[keep, None], nsums[keep] / norms[keep, None]
    stops = np.searchsorted(owner, np.arange(num_fits), side="right")
    starts = np.searchsorted(owner, np.arange(num_fits), side="left")
    return points, normals, np.stack([starts, stops], axis=1)


def sample_poses(points_camera: NDArray[np.floating], extrinsic: Pose, template: ObjectTemplate, *,
                 num_fits: int, config: SamplerConfig, rng: np.random.Generator,
                 view: DepthView | None = None) -> SampleResult:
    """``num_fits`` independent fits of ``template`` to a depth cloud (optical frame, (N, 3)).

    ``view`` (the depth image rebuilt from the same cloud) enables the free-space check of
    the scores and the image-border check; without it the score is the inlier fraction alone.
    A fit that finds no candidate or no inlier fails and is left out (``SampleResult.failed``).

    Raises ``SceneError`` (an ``InvalidInputError``) when the cloud shows no object or the
    object is cut by the image border, and ``InvalidInputError`` when every fit fails.
    """
    if num_fits < 1:
        raise InvalidInputError(f"num_fits must be >= 1, got {num_fits}")
    t0 = time.perf_counter()
    cluster = extract_object(points_camera, extrinsic, model_diameter=template.diameter, config=config.scene,
                             rng=rng)
    if view is not None:
        cut = view.border_points(cluster.points, BORDER_MARGIN_PX)
        if cut >= BORDER_MIN_POINTS:
            raise SceneError(f"the object cluster is cut by the image border ({cut} of {cluster.points.shape[0]} "
                             f"points within {BORDER_MARGIN_PX} px of it): the camera sees only part of it")
    t1 = time.perf_counter()
    scene_p, scene_n, segments = _fit_scenes(cluster, num_fits, config.fit_fraction, config.scene.voxel_size, rng)
    sizes = segments[:, 1] - segments[:, 0]
    per_fit = np.minimum(config.references_per_fit, sizes)
    references = np.concatenate([segments[f, 0] + rng.choice(sizes[f], size=per_fit[f], replace=False)
                                 for f in range(num_fits)]).astype(np.int64)
    reference_fit = np.repeat(np.arange(num_fits), per_fit)
    candidates = vote(template.table, template.points, template.normals, scene_p, scene_n, references,
                      peaks=config.peaks, segments=segments[reference_fit])
    poses = candidates.poses.reshape(-1, 4, 4)
    votes = candidates.votes.reshape(-1)
    candidate_fit = np.repeat(reference_fit, config.peaks)
    usable = votes > 0
    if config.upright:
        poses, upright = _snap_upright(poses, cluster.plane, template.rest_z, np.radians(config.max_tilt_deg))
        usable &= upright
    t2 = time.perf_counter()
    starts: list[FloatArray] = []
    start_votes: list[float] = []
    start_fit: list[int] = []
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # every candidate's, once
    groups = [np.flatnonzero(usable & (candidate_fit == f)) for f in range(num_fits)]
    ordered = [g[np.argsort(votes[g])[::-1]] for g in groups]  # each fit's candidates in vote order
    closeness = _closeness(poses, quats, ordered, template, config)
    for f, mask in enumerate(groups):
        if mask.size == 0:
            continue
        for initial, cluster_votes in _best_clusters(poses[mask], votes[mask], template, config,
                                                     close=closeness[f]):
            starts.append(initial)
            start_votes.append(cluster_votes)
            start_fit.append(f)
    if not starts:
        raise InvalidInputError(f"all {num_fits} fits failed: no pose candidate, the cluster of "
                                f"{cluster.points.shape[0]} points does not look like the model"
                                + (" standing upright" if config.upright else ""))
    rows = [np.arange(*segments[f]) for f in start_fit]
    icp_owner = np.repeat(np.arange(len(starts)), [r.size for r in rows])
    icp_rows = np.concatenate(rows)
    results = refine_batch(template, np.array(starts), scene_p[icp_rows], scene_n[icp_rows], icp_owner,
                           planar=config.upright, config=config.icp, view=view)
    best: dict[int, tuple[IcpResult, float]] = {}
    for f, result, cluster_votes in zip(start_fit, results, start_votes):
        if f not in best or result.score > best[f][0].score:
            best[f] = (result, cluster_votes)
    kept = [(r, v) for r, v in best.values() if r.score > 0 and np.isfinite(r.rms)]
    kept_quats = Rotation.from_matrix(np.array([r.pose[:3, :3] for r, _ in kept]).reshape(-1, 3, 3)).as_quat()
    fits = [PoseFit(pose=Pose(r.pose[:3, 3].copy(), quat), score=r.score, votes=v, rms=r.rms)
            for (r, v), quat in zip(kept, kept_quats)]
    if not fits:
        raise InvalidInputError(f"all {num_fits} fits failed: no fit has an inlier within "
                                f"{config.icp.inlier_threshold * 1000:.1f} mm of the cluster")
    t3 = time.perf_counter()
    fits.sort(key=lambda fit: -fit.score)
    timings = {"scene": t1 - t0, "vote": t2 - t1, "fits": t3 - t2, "total": t3 - t0}
    logger.debug("sampled %d fits in %.3f s", num_fits, timings["total"])
    return SampleResult(fits=tuple(fits), cluster=cluster, timings=timings, failed=num_fits - len(fits))
