"""Weighted particle sets over SE(3): sampling, resampling, averaging (modes: ``core.modes``).

A particle is an object pose in world: a position (3,) [m] and a unit quaternion (4,)
xyzw. Weights live in log space, normalised so that ``logsumexp(log_weights) == 0``.
Rotation perturbations are applied on the left (world frame): ``q' = exp(δ) q``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class ParticleSet:
    """N weighted object poses in world (immutable; arrays are read-only)."""

    positions: FloatArray
    """(N, 3) object positions in world [m]."""
    quaternions: FloatArray
    """(N, 4) unit quaternions xyzw, w >= 0 (hemisphere-canonical)."""
    log_weights: FloatArray
    """(N,) normalised log-weights (logsumexp = 0), all finite."""

    def __post_init__(self) -> None:
        positions = np.array(self.positions, dtype=np.float64)
        quaternions = np.array(self.quaternions, dtype=np.float64)
        log_weights = np.array(self.log_weights, dtype=np.float64)
        n = positions.shape[0] if positions.ndim == 2 else -1
        if n < 1 or positions.shape != (n, 3) or quaternions.shape != (n, 4) or log_weights.shape != (n,):
            raise InvalidInputError(
                f"need positions (N, 3), quaternions (N, 4), log_weights (N,) with N >= 1; got "
                f"{positions.shape}, {quaternions.shape}, {log_weights.shape}")
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(quaternions))):
            raise InvalidInputError("particle poses must be finite")
        norms = np.linalg.norm(quaternions, axis=1, keepdims=True)
        if np.any(norms < 1e-9):
            raise InvalidInputError("particle quaternions must be non-zero")
        quaternions = canonical(quaternions / norms)
        if not np.all(np.isfinite(log_weights) | (log_weights == -np.inf)) or np.all(log_weights == -np.inf):
            raise InvalidInputError("log-weights must be finite or -inf, and not all -inf")
        log_weights = log_weights - _logsumexp(log_weights)
        log_weights = np.maximum(log_weights, np.finfo(np.float64).min)
        for array in (positions, quaternions, log_weights):
            array.setflags(write=False)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "quaternions", quaternions)
        object.__setattr__(self, "log_weights", log_weights)

    @classmethod
    def uniform(cls, positions: ArrayLike, quaternions: ArrayLike) -> ParticleSet:
        n = np.asarray(positions).shape[0]
        return cls(np.asarray(positions, dtype=np.float64), np.asarray(quaternions, dtype=np.float64),
                   np.zeros(n))

    @property
    def size(self) -> int:
        return int(self.positions.shape[0])

    @property
    def weights(self) -> FloatArray:
        """(N,) normalised weights, summing to 1."""
        w = np.exp(self.log_weights)
        return np.asarray(w / w.sum())

    @property
    def effective_sample_size(self) -> float:
        """1 / sum(w^2), in [1, N]."""
        return float(1.0 / np.sum(self.weights ** 2))

    def rotations(self) -> Rotation:
        return Rotation.from_quat(np.array(self.quaternions))

    def rotation_matrices(self) -> FloatArray:
        """(N, 3, 3) rotation matrices of the (unit) quaternions."""
        return quaternion_matrices(self.quaternions)

    def reweighted(self, log_likelihood: ArrayLike) -> ParticleSet:
        """Posterior weights ``w_i * exp(log_likelihood_i)`` (not resampled)."""
        ll = np.asarray(log_likelihood, dtype=np.float64)
        if ll.shape != (self.size,) or np.any(np.isnan(ll)):
            raise InvalidInputError(f"log-likelihood must be ({self.size},) without NaN")
        log_weights = self.log_weights + ll
        if not np.all(np.isfinite(log_weights) | (log_weights == -np.inf)) or np.all(log_weights == -np.inf):
            raise InvalidInputError("log-weights must be finite or -inf, and not all -inf")
        # The poses are this set's (already checked and canonical): only the weights are new.
        out = object.__new__(ParticleSet)
        log_weights = np.maximum(log_weights - _logsumexp(log_weights), np.finfo(np.float64).min)
        log_weights.setflags(write=False)
        object.__setattr__(out, "positions", self.positions)
        object.__setattr__(out, "quaternions", self.quaternions)
        object.__setattr__(out, "log_weights", log_weights)
        return out


def _logsumexp(values: FloatArray) -> float:
    """log(sum(exp(values))) of a 1-D array with some finite entry (max-shifted)."""
    top = float(np.max(values))
    return top + float(np.log(np.sum(np.exp(values - top))))


def quaternion_matrices(quaternions: FloatArray) -> FloatArray:
    """(N, 3, 3) rotation matrices of unit quaternions (N, 4) xyzw."""
    x, y, z, w = np.asarray(quaternions, dtype=np.float64).T
    out = np.empty((x.shape[0], 3, 3))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    out[:, 0, 0] = 1.0 - 2.0 * (yy + zz)
    out[:, 0, 1] = 2.0 * (xy - wz)
    out[:, 0, 2] = 2.0 * (xz + wy)
    out[:, 1, 0] = 2.0 * (xy + wz)
    out[:, 1, 1] = 1.0 - 2.0 * (xx + zz)
    out[:, 1, 2] = 2.0 * (yz - wx)
    out[:, 2, 0] = 2.0 * (xz - wy)
    out[:, 2, 1] = 2.0 * (yz + wx)
    out[:, 2, 2] = 1.0 - 2.0 * (xx + yy)
    return out


def quaternion_product(left: FloatArray, right: FloatArray) -> FloatArray:
    """Hamilton products (N, 4) xyzw of quaternions (N, 4): the rotation ``right`` then ``left``."""
    x1, y1, z1, w1 = np.asarray(left, dtype=np.float64).T
    x2, y2, z2, w2 = np.asarray(right, dtype=np.float64).T
    return np.stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                     w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2], axis=1)


def rotvec_quaternions(rotvecs: FloatArray) -> FloatArray:
    """Unit quaternions (N, 4) xyzw of rotation vectors (N, 3) [rad] (the exponential map)."""
    v = np.asarray(rotvecs, dtype=np.float64)
    angle = np.linalg.norm(v, axis=1)
    # sin(angle / 2) / angle, continuous at 0 (np.sinc(x) = sin(pi x) / (pi x)).
    scale = 0.5 * np.sinc(angle / (2.0 * np.pi))
    return np.concatenate([v * scale[:, None], np.cos(0.5 * angle)[:, None]], axis=1)


def canonical(quaternions: FloatArray) -> FloatArray:
    """Quaternions (..., 4) flipped to w >= 0 (q and -q are one rotation)."""
    q = np.array(quaternions, dtype=np.float64)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def perturb(positions: FloatArray, quaternions: FloatArray, *, position_std: float, rotation_std: float,
            rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Gaussian noise on position (std [m]) and rotation (world-frame rotation vector, std [rad])."""
    n = positions.shape[0]
    new_positions = positions + rng.normal(0.0, position_std, size=(n, 3))
    delta = rotvec_quaternions(rng.normal(0.0, rotation_std, size=(n, 3)))
    q = np.asarray(quaternions, dtype=np.float64)
    new_quaternions = quaternion_product(delta, q / np.linalg.norm(q, axis=1, keepdims=True))
    return new_positions, canonical(new_quaternions)


def rest_upright(positions: FloatArray, quaternions: FloatArray, *, rest_z: float,
                 table_height: float) -> tuple[FloatArray, FloatArray]:
    """Poses (N, 3), (N, 4) moved to the nearest upright pose standing on the table plane.

    The rotation keeps only its twist about the world z axis (swing-twist decomposition:
    the yaw is kept, roll and pitch go), and z becomes ``table_height + rest_z``: an object
    that stands on a table can be neither tilted nor sunk into it nor floating.
    """
    q = np.array(quaternions, dtype=np.float64)
    twist = np.zeros_like(q)
    twist[:, 2], twist[:, 3] = q[:, 2], q[:, 3]
    norm = np.linalg.norm(twist, axis=1, keepdims=True)
    # A rotation by pi about a horizontal axis has no defined twist: keep identity yaw.
    twist = np.where(norm > 1e-9, twist / np.maximum(norm, 1e-12), np.array([0.0, 0.0, 0.0, 1.0]))
    p = np.array(positions, dtype=np.float64)
    p[:, 2] = table_height + rest_z
    return p, canonical(twist)


def low_variance_indices(weights: ArrayLike, count: int, rng: np.random.Generator) -> IntArray:
    """Systematic (low-variance) resampling: ``count`` indices drawn by ``weights`` (N,)."""
    w = np.asarray(weights, dtype=np.float64)
    cumulative = np.cumsum(w / w.sum())
    cumulative[-1] = 1.0
    points = (rng.uniform(0.0, 1.0 / count) + np.arange(count) / count)
    return np.asarray(np.searchsorted(cumulative, points, side="right").clip(0, len(w) - 1), dtype=np.int64)


def resample(particles: ParticleSet, *, position_std: float, rotation_std: float,
             rng: np.random.Generator) -> ParticleSet:
    """Low-variance resampling to the same N, equal weights, with roughening noise."""
    index = low_variance_indices(particles.weights, particles.size, rng)
    positions, quaternions = perturb(particles.positions[index], particles.quaternions[index],
                                     position_std=position_std, rotation_std=rotation_std, rng=rng)
    return ParticleSet.uniform(positions, quaternions)


def mean_quaternion(quaternions: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted quaternion average (4,): principal eigenvector of sum w q q^T (Markley 2007)."""
    m = np.einsum("n,ni,nj->ij", weights, quaternions, quaternions)
    _, vectors = np.linalg.eigh(m)
    mean = vectors[:, -1]
    return np.asarray(canonical(mean / np.linalg.norm(mean)))


def weighted_moments(particles: ParticleSet) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean position (3,), mean quaternion (4,) and 6x6 covariance of (x, y, z, rotX, rotY, rotZ).

    Rotational deviations are world-frame rotation vectors of ``q_i q_mean^-1``.
    """
    w = particles.weights
    mean_p = w @ particles.positions
    mean_q = mean_quaternion(particles.quaternions, w)
    deviation = np.empty((particles.size, 6))
    deviation[:, :3] = particles.positions - mean_p
    deviation[:, 3:] = (particles.rotations() * Rotation.from_quat(mean_q).inv()).as_rotvec()
    covariance = np.einsum("n,ni,nj->ij", w, deviation, deviation)
    return mean_p, mean_q, 0.5 * (covariance + covariance.T)
