"""Surflet-pair (point-pair feature) hashing and voting, after Drost et al. (CVPR 2010).

A surflet is a point with its unit normal. The feature of the ordered pair (p1, n1),
(p2, n2) with ``d = p2 - p1`` is ``F = (|d|, angle(n1, d), angle(n2, d), angle(n1, n2))``;
it is invariant under rigid transforms. Quantised, it keys a hash table of every model
pair, stored with the pair's reference index and its angle ``alpha_m`` (the angle of p2
about the x axis once p1 is moved to the origin and n1 onto x).

Voting: a scene reference surflet s_r paired with s_i looks up the model pairs (m_r, m_i)
of the same key; each votes for (m_r, theta = alpha_m - alpha_s) in s_r's accumulator.
A peak (m_r, theta) is the object pose ``T_g(s_r)^-1 Rx(-theta) T_g(m_r)`` (model -> scene),
where ``T_g(p, n)`` moves p to the origin and n onto x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray

IntArray = NDArray[np.int64]
_X = np.array([1.0, 0.0, 0.0])
_WRAP_GUARD = 1e-9
"""Wrapped angles in bin units stay this far below ``alpha_bins`` (so ``A_m - A_s + bins < 2 bins``)."""


@dataclass(frozen=True)
class PpfQuantisation:
    """Bin sizes of the feature and of the voting angle."""

    distance_step: float = 0.006
    """[m]"""
    angle_bins: int = 15
    """Bins of each feature angle over [0, pi]."""
    alpha_bins: int = 30
    """Bins of the voting angle over [-pi, pi)."""
    max_distance: float = 0.2
    """Longest pair [m] (the model's diameter); longer pairs are not features."""

    def __post_init__(self) -> None:
        if not (self.distance_step > 0 and self.max_distance > self.distance_step):
            raise InvalidInputError("need 0 < distance_step < max_distance")
        if self.angle_bins < 2 or self.alpha_bins < 4:
            raise InvalidInputError("need angle_bins >= 2 and alpha_bins >= 4")

    @property
    def distance_bins(self) -> int:
        return int(np.floor(self.max_distance / self.distance_step)) + 1


def _angle(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle (N,) between rows of a and b (any lengths) via atan2, robust near 0 and pi."""
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    return np.asarray(np.arctan2(cross, np.sum(a * b, axis=1)))


def pair_features(p1: FloatArray, n1: FloatArray, p2: FloatArray, n2: FloatArray) -> FloatArray:
    """Point-pair features (N, 4): distance [m] and three angles [rad] in [0, pi]."""
    d = p2 - p1
    return np.stack([np.linalg.norm(d, axis=1), _angle(n1, d), _angle(n2, d), _angle(n1, n2)], axis=1)


def feature_keys(features: FloatArray, q: PpfQuantisation) -> tuple[IntArray, NDArray[np.bool_]]:
    """Integer hash keys (N,) of features and a mask of the pairs that are valid features."""
    dist = np.floor(features[:, 0] / q.distance_step).astype(np.int64)
    angles = np.minimum(np.floor(features[:, 1:] / np.pi * q.angle_bins).astype(np.int64), q.angle_bins - 1)
    valid = (features[:, 0] > 1e-9) & (dist < q.distance_bins)
    a = q.angle_bins
    keys = ((dist * a + angles[:, 0]) * a + angles[:, 1]) * a + angles[:, 2]
    return keys, valid


def align_to_x(points: FloatArray, normals: FloatArray) -> FloatArray:
    """Transforms T_g (N, 4, 4) that move each point to the origin and its normal onto +x."""
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    v = np.cross(n, _X)
    c = n @ _X
    s2 = np.sum(v * v, axis=1)
    vx = np.zeros((n.shape[0], 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    vx[:, 1, 0], vx[:, 2, 0], vx[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    safe = s2 > 1e-12
    factor = np.where(safe, (1.0 - c) / np.where(safe, s2, 1.0), 0.0)
    rot = np.eye(3) + vx + factor[:, None, None] * (vx @ vx)
    opposite = (~safe) & (c < 0)
    rot[opposite] = np.diag([-1.0, -1.0, 1.0])
    out = np.tile(np.eye(4), (n.shape[0], 1, 1))
    out[:, :3, :3] = rot
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rot, points)
    return out


def pair_alpha(aligned: FloatArray, other: FloatArray) -> FloatArray:
    """Angle (N,) about x of ``other`` points (N, 3) mapped by the reference's T_g (N, 4, 4)."""
    v = np.einsum("nij,nj->ni", aligned[:, :3, :3], other) + aligned[:, :3, 3]
    return np.asarray(np.arctan2(v[:, 2], v[:, 1]))


@dataclass(frozen=True)
class PairTable:
    """Hash table of all ordered model pairs, sorted by key."""

    keys: IntArray
    """Sorted feature keys (P,)."""
    reference: NDArray[np.int32]
    """Model reference index m_r (P,) of each pair."""
    alpha: NDArray[np.float32]
    """alpha_m (P,) [rad] of each pair."""
    quantisation: PpfQuantisation

    @classmethod
    def build(cls, points: FloatArray, normals: FloatArray, q: PpfQuantisation, *, max_bucket: int = 0,
              rng: np.random.Generator | None = None) -> PairTable:
        """All ordered pairs of the model surflets (M, 3) + normals (M, 3).

        ``max_bucket`` > 0 keeps a random ``max_bucket`` pairs of any key with more: such
        keys (e.g. coplanar pairs of a box face) say little about the pose and would
        dominate the voting time; thinning them weighs features by how discriminative
        they are.
        """
        m = points.shape[0]
        if m < 3 or normals.shape != points.shape:
            raise InvalidInputError(f"need >= 3 model surflets with normals, got {points.shape}")
        aligned = align_to_x(points, normals)
        keys, refs, alphas = [], [], []
        for start in range(0, m, 256):
            i = np.arange(start, min(start + 256, m))
            ii, jj = np.repeat(i, m), np.tile(np.arange(m), i.size)
            off = ii != jj
            ii, jj = ii[off], jj[off]
            k, valid = feature_keys(pair_features(points[ii], normals[ii], points[jj], normals[jj]), q)
            ii, jj = ii[valid], jj[valid]
            keys.append(k[valid])
            refs.append(ii.astype(np.int32))
            alphas.append(pair_alpha(aligned[ii], points[jj]).astype(np.float32))
        all_keys = np.concatenate(keys)
        if max_bucket > 0:
            rng = rng or np.random.default_rng(0)
            shuffle = rng.permutation(all_keys.size)
            order = shuffle[np.argsort(all_keys[shuffle], kind="stable")]
            sorted_keys = all_keys[order]
            starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
            rank = np.arange(sorted_keys.size) - np.repeat(starts, np.diff(np.r_[starts, sorted_keys.size]))
            order = order[rank < max_bucket]
        else:
            order = np.argsort(all_keys, kind="stable")
        return cls(keys=all_keys[order], reference=np.concatenate(refs)[order],
                   alpha=np.concatenate(alphas)[order], quantisation=q)

    def __len__(self) -> int:
        return int(self.keys.size)

    def buckets(self) -> tuple[IntArray, IntArray]:
        """The distinct keys (U,) and each one's first row in ``keys`` (U + 1,, the last = P),
        derived once: one ``searchsorted`` over them finds a key's ``[lo, hi)`` rows."""
        cached = self.__dict__.get("_buckets")
        if cached is None:
            first = np.flatnonzero(np.r_[True, self.keys[1:] != self.keys[:-1]]) if self.keys.size \
                else np.zeros(0, dtype=np.int64)
            cached = (self.keys[first], np.append(first, self.keys.size).astype(np.int64))
            object.__setattr__(self, "_buckets", cached)
        return cached

    def alpha_units(self) -> FloatArray:
        """``alpha`` in voting-bin units shifted by half a turn, ``(alpha + pi) / (2 pi) * bins``
        wrapped to ``[0, bins)`` (P,) float64, derived once: ``vote`` bins theta from it."""
        cached = self.__dict__.get("_alpha_units")
        if cached is None:
            bins = self.quantisation.alpha_bins
            cached = (self.alpha.astype(np.float64) + np.pi) * (bins / (2.0 * np.pi))
            np.mod(cached, bins, out=cached)
            np.minimum(cached, bins - _WRAP_GUARD, out=cached)
            cached.setflags(write=False)
            object.__setattr__(self, "_alpha_units", cached)
        return cached

    def reference_cells(self) -> NDArray[np.int32]:
        """``reference * alpha_bins`` (P,) int32, derived once: each pair's first accumulator cell."""
        cached = self.__dict__.get("_reference_cells")
        if cached is None:
            cached = self.reference.astype(np.int32) * np.int32(self.quantisation.alpha_bins)
            cached.setflags(write=False)
            object.__setattr__(self, "_reference_cells", cached)
        return cached


@dataclass(frozen=True)
class VoteCandidates:
    """Pose candidates from voting, ``peaks`` per scene reference."""

    poses: FloatArray
    """Object poses (R, K, 4, 4), model -> believed world."""
    votes: FloatArray
    """Votes (R, K) of each candidate."""


def scene_pair_keys(p1: FloatArray, n1: FloatArray, p2: FloatArray, n2: FloatArray,
                    q: PpfQuantisation) -> tuple[IntArray, NDArray[np.bool_]]:
    """``feature_keys(pair_features(...))`` for *unit* normals n1, n2 (N, 3), in fewer passes:
    the angles from the cosines (``arccos`` of dot products) instead of ``atan2`` of cross and
    dot products. The two differ by rounding only (1e-8 rad at most, near 0 and pi, far from
    any bin edge but the first and last), which can move a pair lying on a bin edge."""
    d = p2 - p1
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    inverse = 1.0 / np.maximum(dist, 1e-12)
    cosines = np.empty((d.shape[0], 3))
    np.multiply(np.einsum("ij,ij->i", n1, d), inverse, out=cosines[:, 0])
    np.multiply(np.einsum("ij,ij->i", n2, d), inverse, out=cosines[:, 1])
    cosines[:, 2] = np.einsum("ij,ij->i", n1, n2)
    np.clip(cosines, -1.0, 1.0, out=cosines)
    angles = np.arccos(cosines, out=cosines)
    angles *= q.angle_bins / np.pi
    bins = np.minimum(angles.astype(np.int64), q.angle_bins - 1)
    distance = np.floor(dist / q.distance_step).astype(np.int64)
    valid = (dist > 1e-9) & (distance < q.distance_bins)
    a = q.angle_bins
    keys = ((distance * a + bins[:, 0]) * a + bins[:, 1]) * a + bins[:, 2]
    return keys, valid


def vote(table: PairTable, model_points: FloatArray, model_normals: FloatArray, scene_points: FloatArray,
         scene_normals: FloatArray, reference_index: IntArray, *, peaks: int = 2,
         segments: IntArray | None = None, chunk: int = 16) -> VoteCandidates:
    """Hough voting for each scene reference point (indices into the scene), vectorised.

    ``segments`` (R, 2) gives each reference the ``[start, stop)`` range of scene points it
    pairs with (several independent scenes stacked in one array, one per fit); None pairs
    every reference with the whole scene. Every reference's pair features, alpha_s and table
    rows are found in one pass; the accumulators are filled ``chunk`` references at a time.
    The voting angle ``theta = alpha_m - alpha_s`` is binned as ``A_m - A_s`` of the angles in
    bin units, each wrapped to ``[0, bins)`` once (the table's in ``PairTable.alpha_units``):
    the same bins as ``floor(mod(theta + pi, 2 pi) / (2 pi) * bins)`` up to rounding.
    """
    q = table.quantisation
    m = model_points.shape[0]
    bins = q.alpha_bins
    if segments is None:
        segments = np.tile(np.array([0, scene_points.shape[0]], dtype=np.int64), (reference_index.size, 1))
    segments = np.asarray(segments, dtype=np.int64)
    if segments.shape != (reference_index.size, 2):
        raise InvalidInputError(f"segments must have shape ({reference_index.size}, 2), got {segments.shape}")
    reference_index = np.asarray(reference_index, dtype=np.int64)
    poses = np.tile(np.eye(4), (reference_index.size, peaks, 1, 1))
    votes = np.zeros((reference_index.size, peaks))
    unique_keys, bucket_start = table.buckets()
    if unique_keys.size == 0 or reference_index.size == 0:
        return VoteCandidates(poses=poses, votes=votes)
    scene_normals = scene_normals / np.linalg.norm(scene_normals, axis=1, keepdims=True)
    model_aligned = align_to_x(model_points, model_normals)
    scene_aligned = align_to_x(scene_points[reference_index], scene_normals[reference_index])
    alpha_m = table.alpha_units()
    reference_cells = table.reference_cells()
    wrap = np.arange(2 * bins, dtype=np.int32) % bins  # a lookup, not a mask: no branch per match
    # Every (reference, scene point) pair of every reference, grouped by reference.
    lengths = segments[:, 1] - segments[:, 0]
    pair_ref = np.repeat(np.arange(reference_index.size), lengths)
    other = np.repeat(segments[:, 0] - np.cumsum(lengths) + lengths, lengths) + np.arange(int(lengths.sum()))
    keep = reference_index[pair_ref] != other
    pair_ref, other = pair_ref[keep], other[keep]
    first = reference_index[pair_ref]
    keys, valid = scene_pair_keys(scene_points[first], scene_normals[first], scene_points[other],
                                  scene_normals[other], q)
    pair_ref, other, keys = pair_ref[valid], other[valid], keys[valid]
    # alpha_s in bin units, wrapped to [0, bins), minus bins: theta + bins = A_m - (A_s - bins) in (0, 2 bins).
    aligned = scene_aligned[pair_ref]
    v = np.einsum("nij,nj->ni", aligned[:, 1:3, :3], scene_points[other]) + aligned[:, 1:3, 3]
    alpha_s = np.arctan2(v[:, 1], v[:, 0])
    alpha_s *= bins / (2.0 * np.pi)
    np.mod(alpha_s, bins, out=alpha_s)
    np.minimum(alpha_s, bins - _WRAP_GUARD, out=alpha_s)
    alpha_s -= bins
    # Each key's [lo, hi) rows of the table (lo = hi for a key the model lacks).
    slot = np.searchsorted(unique_keys, keys, side="left")
    np.minimum(slot, unique_keys.size - 1, out=slot)
    known = unique_keys[slot] == keys
    lo = np.where(known, bucket_start[slot], 0)
    counts = np.where(known, bucket_start[slot + 1] - bucket_start[slot], 0)
    bounds = np.searchsorted(pair_ref, np.arange(0, reference_index.size + chunk, chunk), side="left")
    counter = np.arange(int(max(counts[bounds[c]:bounds[c + 1]].sum() for c in range(bounds.size - 1))))
    for c, start in enumerate(range(0, reference_index.size, chunk)):
        local = np.arange(start, min(start + chunk, reference_index.size))
        rows = slice(int(bounds[c]), int(bounds[c + 1]))
        count = counts[rows]
        total = int(count.sum())
        if total == 0:
            continue
        # Match j of pair i is table row lo_i + (j - first match of i).
        match = np.repeat(lo[rows] - (np.cumsum(count) - count), count)
        match += counter[:total]
        theta = alpha_m.take(match, mode="clip")  # (valid rows: "clip" only skips the bounds branch)
        theta -= np.repeat(alpha_s[rows], count)
        cell = np.repeat((pair_ref[rows] - start) * (m * bins), count)
        cell += reference_cells.take(match, mode="clip")
        cell += wrap.take(theta.astype(np.int32), mode="clip")  # theta + bins in [0, 2 bins) -> bin
        acc = np.bincount(cell, minlength=local.size * m * bins).reshape(local.size, m * bins)
        at = np.arange(local.size)
        top = np.zeros((local.size, peaks), dtype=np.int64)
        for k in range(peaks):  # argmax per peak: far faster than argpartition for a few peaks
            top[:, k] = np.argmax(acc, axis=1)
            votes[local, k] = acc[at, top[:, k]]
            acc[at, top[:, k]] = -1
        model_ref, theta_idx = np.divmod(top, bins)
        theta_c = -np.pi + (theta_idx + 0.5) * (2 * np.pi / bins)
        cos, sin = np.cos(-theta_c), np.sin(-theta_c)
        rx = np.tile(np.eye(4), (local.size, peaks, 1, 1))
        rx[..., 1, 1], rx[..., 1, 2], rx[..., 2, 1], rx[..., 2, 2] = cos, -sin, sin, cos
        ts_inv = _invert(scene_aligned[local])
        poses[local] = ts_inv[:, None] @ rx @ model_aligned[model_ref]
    votes = np.maximum(votes, 0.0)
    return VoteCandidates(poses=poses, votes=votes)


def _invert(t: FloatArray) -> FloatArray:
    out = np.zeros_like(t)
    rt = np.swapaxes(t[:, :3, :3], 1, 2)
    out[:, :3, :3] = rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rt, t[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out
