"""The particle belief over the object's pose (Zito et al. 2013, §III-B), ROS-free.

``ParticleBelief`` holds N weighted SE(3) particles. ``initialize`` puts a Gaussian
kernel around each perception sample; ``update`` multiplies in the tactile likelihood
(contacts and no-contacts of every observed link, plus the swept-path evidence), and
resamples (low-variance, with roughening) when the effective sample size falls below
``resample_threshold * N``; when every particle contradicts the reading, the belief is
re-seeded around the contact-consistent region instead (``recovered``). ``hypotheses``
gives p1 = the kernel-density mode and p2..pk drawn from the belief; ``estimate`` the
mean and 6x6 covariance.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from regrasp_common.core.contacts import SOURCE_ENVIRONMENT, TactileObservation
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.object_model import ObjectModel
from regrasp_common.core.se3 import FloatArray, Pose
from regrasp_common.core.symmetry import symmetric_rotation_error
from regrasp_common.core.observation import ObservationModel, object_bounds
from regrasp_belief.core.likelihood import (
    HandGeometry,
    contact_log_likelihood,
    reading_groups,
    swept_penetration,
    validate_configuration,
)
from regrasp_belief.core.particles import (ParticleSet, kernel_mode, perturb, resample, rest_upright,
                                           weighted_moments)

logger = logging.getLogger(__name__)
BoolArray = NDArray[np.bool_]

RESEED_ITERATIONS = 8
"""Projection steps that move re-seeded particles onto the contacts."""
MODE_POSITION_BANDWIDTH = 0.01
"""Kernel bandwidth of the mode (p1) search, position [m]."""
MODE_ROTATION_BANDWIDTH = 0.05
"""Kernel bandwidth of the mode (p1) search, rotation [rad]."""


def belief_observation_model() -> ObservationModel:
    """The belief's default observation model: the shared one (``regrasp_common.core.observation``),
    whose normal test is off by default since torque residuals are unsigned."""
    return ObservationModel()


@dataclass(frozen=True, kw_only=True)
class BeliefConfig:
    """Settings of the particle belief (defaults discussed in docs/belief.md)."""

    num_particles: int = 1000
    """N."""
    num_hypotheses: int = 5
    """k (p1 plus k - 1 drawn)."""
    kernel_position_std: float = 0.04
    """Std of the kernel around each perception sample, per axis [m]: wide enough to hold the
    perception bias a miscalibrated camera causes (4-7 cm here; docs/belief.md)."""
    kernel_rotation_std: float = 0.05
    """Std of the kernel's world-frame rotation vector, per axis [rad]."""
    observation: ObservationModel = field(default_factory=belief_observation_model)
    use_no_contact_evidence: bool = True
    """Observed links that reported no contact count as evidence (the paper); off = contacts only."""
    use_swept_path: bool = True
    """Poses the hand passed through along the executed path are ruled out."""
    swept_margin: float = 0.005
    """Penetration depth of a hand sphere tolerated along the swept path [m]."""
    swept_log_penalty: float = -20.0
    """Log-likelihood added to a particle the swept path passes through."""
    resample_threshold: float = 0.5
    """Resample when ESS < threshold * N."""
    roughening_position_std: float = 0.003
    """[m]"""
    roughening_rotation_std: float = 0.02
    """[rad]"""
    rest_on_table: bool = True
    """Objects stand upright on the table: every particle keeps only its yaw and sits at the
    table height (off = the full 6-D belief, roll, pitch and z included)."""
    table_height: float = 0.0
    """z of the table plane in the world frame [m] (the planner's table is at z = 0 too)."""
    degeneracy_log_likelihood: float = -12.0
    """Re-seed when the best particle's log-likelihood is below this (it contradicts
    about two readings at the floor probability of 1e-3), or when some contact is
    farther than d_max from every particle's surface."""

    def __post_init__(self) -> None:
        checks = [
            (self.num_particles >= 10, "num_particles >= 10"),
            (1 <= self.num_hypotheses <= self.num_particles, "1 <= num_hypotheses <= num_particles"),
            (self.kernel_position_std > 0 and self.kernel_rotation_std > 0, "positive kernel stds"),
            (self.swept_margin >= 0, "swept_margin >= 0"),
            (self.swept_log_penalty <= 0, "swept_log_penalty <= 0"),
            (0.0 <= self.resample_threshold <= 1.0, "0 <= resample_threshold <= 1"),
            (self.roughening_position_std >= 0 and self.roughening_rotation_std >= 0, "roughening >= 0"),
            (self.degeneracy_log_likelihood < 0, "degeneracy_log_likelihood < 0"),
        ]
        failed = [what for ok, what in checks if not ok]
        if failed:
            raise InvalidInputError(f"invalid belief config: need {', '.join(failed)}")


@dataclass(frozen=True)
class UpdateOutcome:
    """What one ``update`` did."""

    updated: bool
    """False when the reading was skipped (the belief is unchanged)."""
    reason: str
    """Human-readable summary (why it was skipped, or what changed)."""
    effective_sample_size: float
    """ESS after weighting, before any resampling [particles] (N when skipped)."""
    resampled: bool = False
    recovered: bool = False
    """Every particle was inconsistent: the belief was re-seeded."""
    max_log_likelihood: float = 0.0
    swept_rejected: int = 0
    """Particles the swept path passed through."""


@dataclass(frozen=True)
class Estimate:
    """Belief mean and covariance."""

    mean: Pose
    covariance: FloatArray
    """(6, 6) over (x, y, z, rotX, rotY, rotZ), world-frame rotation vectors [m, rad]."""

    @property
    def position_spread(self) -> float:
        """sqrt of the position covariance's trace [m]."""
        return float(np.sqrt(np.trace(self.covariance[:3, :3])))

    @property
    def rotation_spread(self) -> float:
        """sqrt of the rotation covariance's trace [rad]."""
        return float(np.sqrt(np.trace(self.covariance[3:, 3:])))


def pose_error(estimate: Pose, truth: Pose, obj: ObjectModel) -> tuple[float, float]:
    """Linear error [m] and angular error modulo the object's symmetry [rad]."""
    angle = symmetric_rotation_error(estimate.quaternion, truth.quaternion, obj.symmetry)
    return float(np.linalg.norm(estimate.position - truth.position)), float(angle)


class ParticleBelief:
    """A particle filter over one object's pose (state: the particles; not thread-safe)."""

    def __init__(self, obj: ObjectModel, geometry: HandGeometry, *, config: BeliefConfig,
                 rng: np.random.Generator) -> None:
        self.object = obj
        self.geometry = geometry
        self.config = config
        self.rng = rng
        self.particles: ParticleSet | None = None
        self.version = 0
        """Bumped on every change of the particles."""
        self._samples: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self.object_box = object_bounds(obj.mesh.vertices)
        """(2, 3) object-frame bounds of the mesh [m]."""

    @property
    def initialized(self) -> bool:
        return self.particles is not None

    def reset(self) -> None:
        self.particles = None
        self._samples = None
        self.version += 1

    # -- initialisation -----------------------------------------------------------------
    def initialize(self, samples: list[Pose], scores: ArrayLike | None = None, *,
                   seed: int | None = None) -> ParticleSet:
        """N particles from kernels around ``samples``, drawn in proportion to ``scores``.

        Scores (one per sample, higher is better; empty/None = equal) must be finite and
        non-negative with a positive sum. A ``seed`` restarts the random generator (the draw
        and every later update's), so a trial is reproducible whatever ran before it.
        """
        if not samples:
            raise InvalidInputError("need at least one pose sample")
        positions = np.array([s.position for s in samples])
        quaternions = np.array([s.quaternion for s in samples])
        weights = self._sample_weights(len(samples), scores)
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._samples = (positions, quaternions, weights)
        self.particles = self._draw_from_samples(self.config.num_particles)
        self.version += 1
        return self.particles

    def same_samples(self, samples: list[Pose], scores: ArrayLike | None = None) -> bool:
        """Whether the last initialisation used exactly these samples and scores."""
        if self._samples is None or not samples:
            return False
        positions, quaternions, weights = self._samples
        try:
            new_weights = self._sample_weights(len(samples), scores)
        except InvalidInputError:
            return False
        return (len(samples) == len(weights)
                and bool(np.array_equal(positions, np.array([s.position for s in samples])))
                and bool(np.array_equal(quaternions, np.array([s.quaternion for s in samples])))
                and bool(np.allclose(weights, new_weights)))

    @staticmethod
    def _sample_weights(count: int, scores: ArrayLike | None) -> FloatArray:
        s = np.asarray([] if scores is None else scores, dtype=np.float64).reshape(-1)
        if s.size == 0:
            return np.full(count, 1.0 / count)
        if s.shape != (count,):
            raise InvalidInputError(f"need one score per sample ({count}), got {s.size}")
        if not np.all(np.isfinite(s)) or np.any(s < 0) or s.sum() <= 0:
            raise InvalidInputError("scores must be finite, non-negative, with a positive sum")
        return np.asarray(s / s.sum())

    def _draw_from_samples(self, count: int) -> ParticleSet:
        assert self._samples is not None
        positions, quaternions, weights = self._samples
        index = self.rng.choice(len(weights), size=count, p=weights)
        p, q = perturb(positions[index], quaternions[index], position_std=self.config.kernel_position_std,
                       rotation_std=self.config.kernel_rotation_std, rng=self.rng)
        return self._on_table(ParticleSet.uniform(p, q))

    def _on_table(self, particles: ParticleSet) -> ParticleSet:
        """``particles`` standing upright on the table (weights kept), when ``rest_on_table``."""
        if not self.config.rest_on_table:
            return particles
        p, q = rest_upright(particles.positions, particles.quaternions, rest_z=self.object.rest_z,
                            table_height=self.config.table_height)
        return ParticleSet(p, q, particles.log_weights)

    # -- update -------------------------------------------------------------------------
    def validate(self, observation: TactileObservation, stop_q: ArrayLike,
                 swept_q: ArrayLike | None) -> tuple[tuple[str, ...], BoolArray, FloatArray, FloatArray]:
        """Checked (observed links, contact flags (L,), stop_q (21,), swept_q (M, 21))."""
        known = set(self.geometry.links)
        contact_links = [c.link for c in observation.contacts]
        unknown = sorted((set(contact_links) | set(observation.observed_links)) - known)
        if unknown:
            raise InvalidInputError(f"unknown links {unknown}: not observed links of the belief's model")
        for c in observation.contacts:
            if not (np.all(np.isfinite(c.position)) and np.all(np.isfinite(c.normal))):
                raise InvalidInputError(f"contact on {c.link!r} has a non-finite position or normal")
        n = self.geometry.kinematics.model.num_joints
        q = validate_configuration(np.asarray(stop_q, dtype=np.float64), n, "stop_q")
        path = np.zeros((0, n)) if swept_q is None else np.asarray(swept_q, dtype=np.float64)
        if path.size == 0:
            path = np.zeros((0, n))
        if path.ndim != 2 or path.shape[1] != n or not np.all(np.isfinite(path)):
            raise InvalidInputError(f"swept_q must be (M, {n}) finite joint angles, got {path.shape}")
        observed = tuple(dict.fromkeys([*observation.observed_links, *contact_links]))
        touched = set(contact_links)
        flags = np.array([link in touched for link in observed], dtype=bool)
        return observed, flags, q, path

    def update(self, observation: TactileObservation, stop_q: ArrayLike,
               swept_q: ArrayLike | None = None) -> UpdateOutcome:
        """Weight the particles by one tactile reading (see the module docstring).

        Raises InvalidInputError (belief unchanged) for an uninitialised belief, unknown
        links, non-finite values or wrong-size configurations.
        """
        if self.particles is None:
            raise InvalidInputError("the belief is not initialised: send pose samples first")
        observed, flags, q, path = self.validate(observation, stop_q, swept_q)
        particles = self.particles
        if observation.touched_environment:
            links = ", ".join(c.link for c in observation.contacts if c.source == SOURCE_ENVIRONMENT)
            return UpdateOutcome(False, f"contact of {links} with the environment: belief update skipped",
                                 particles.effective_sample_size)
        cfg = self.config
        if not cfg.use_no_contact_evidence:
            observed = tuple(link for link, f in zip(observed, flags) if f)
            flags = np.ones(len(observed), dtype=bool)
        use_path = cfg.use_swept_path and path.shape[0] > 0
        if not observed and not use_path:
            return UpdateOutcome(False, "no evidence: no observed link and no swept path",
                                 particles.effective_sample_size)

        ll, swept_hits, explained = self._log_likelihood(particles, observed, flags, q,
                                                          path if use_path else None)
        best = float(np.max(ll))
        if not explained:
            return self._recover(particles, observed, flags, q, path if use_path else None, best)
        posterior = particles.reweighted(ll)
        ess = posterior.effective_sample_size
        resampled = ess < cfg.resample_threshold * posterior.size
        if resampled:
            posterior = self._on_table(resample(posterior, position_std=cfg.roughening_position_std,
                                                rotation_std=cfg.roughening_rotation_std, rng=self.rng))
        self.particles = posterior
        self.version += 1
        contacts = int(flags.sum())
        reason = (f"updated with {contacts} contact(s), {len(observed) - contacts} no-contact link(s), "
                  f"{path.shape[0] if use_path else 0} path samples; ESS {ess:.0f}"
                  + ("; resampled" if resampled else ""))
        return UpdateOutcome(True, reason, ess, resampled=resampled, max_log_likelihood=best,
                             swept_rejected=int(swept_hits))

    def _log_likelihood(self, particles: ParticleSet, observed: tuple[str, ...], flags: BoolArray,
                        q: FloatArray, path: FloatArray | None) -> tuple[FloatArray, int, bool]:
        """Log-likelihood (N,), swept-path hits, and whether some particle explains the
        reading (every contact within the model's informative distance of it, where p(contact)
        is above the floor; log-likelihood above the degeneracy bound)."""
        rotations = particles.rotations().as_matrix()
        ll = np.zeros(particles.size)
        explained = True
        if observed:
            contact = np.asarray(flags, dtype=bool)
            part, gaps, _ = contact_log_likelihood(self.geometry, self.object.field, self.config.observation, q,
                                                   observed, contact, particles.positions, rotations,
                                                   object_box=self.object_box)
            ll += part
            _, reading_contact = reading_groups(self.geometry.probes, observed, contact)
            explained = bool(np.all(np.any(gaps[:, reading_contact] <= self.config.observation.informative_distance,
                                           axis=0)))
        hits = 0
        if path is not None:
            hit = swept_penetration(self.geometry, self.object.field, path, margin=self.config.swept_margin,
                                    object_box=self.object_box, positions=particles.positions,
                                    rotations=rotations,
                                    contact_links=tuple(link for link, f in zip(observed, flags) if f))
            ll += np.where(hit, self.config.swept_log_penalty, 0.0)
            hits = int(hit.sum())
        ll = np.where(np.isnan(ll), -np.inf, ll)
        explained = explained and bool(np.max(ll) >= self.config.degeneracy_log_likelihood)
        return ll, hits, explained

    def _recover(self, particles: ParticleSet, observed: tuple[str, ...], flags: BoolArray, q: FloatArray,
                 path: FloatArray | None, best: float) -> UpdateOutcome:
        """Re-seed: shift every particle so the contacted links touch its surface; if that
        is still inconsistent, fall back to fresh kernels around the initial samples."""
        cfg = self.config
        candidates = [particles]
        contact = np.asarray(flags, dtype=bool)
        if contact.any():
            touched = tuple(link for link, f in zip(observed, contact) if f)
            rotations = particles.rotations().as_matrix()
            positions = particles.positions.copy()
            for _ in range(RESEED_ITERATIONS):
                # Move each object along its surface normal by the mean gap, so the surface
                # meets the contacted links (a few projection steps: far from the object
                # the field's normals are coarse, and several contacts pull different ways).
                _, d, normals = contact_log_likelihood(self.geometry, self.object.field, cfg.observation, q,
                                                       touched, np.ones(len(touched), dtype=bool), positions,
                                                       rotations, object_box=self.object_box, need_normals=True)
                positions = positions + np.mean(d[:, :, None] * normals, axis=1)
            p, quat = perturb(positions, particles.quaternions, position_std=cfg.roughening_position_std,
                              rotation_std=cfg.roughening_rotation_std, rng=self.rng)
            candidates.insert(0, self._on_table(ParticleSet.uniform(p, quat)))
        if self._samples is not None:
            candidates.append(self._draw_from_samples(particles.size))
        chosen, ll, how = None, None, "kept (no consistent re-seed found)"
        labels = ["shifted onto the contacts", "redrawn from the pose samples"]
        labels = labels if contact.any() else labels[1:]
        for candidate, label in zip([c for c in candidates if c is not particles], labels):
            candidate_ll, _, candidate_explained = self._log_likelihood(candidate, observed, flags, q, path)
            if candidate_explained:
                chosen, ll, how = candidate, candidate_ll, label
                break
        if chosen is None or ll is None:
            chosen = candidates[0]
            ll = np.zeros(chosen.size)
        posterior = chosen.reweighted(ll)
        ess = posterior.effective_sample_size
        if ess < cfg.resample_threshold * posterior.size:
            posterior = self._on_table(resample(posterior, position_std=cfg.roughening_position_std,
                                                rotation_std=cfg.roughening_rotation_std, rng=self.rng))
        self.particles = posterior
        self.version += 1
        logger.warning("belief degenerate (best log-likelihood %.1f): re-seeded, %s", best, how)
        return UpdateOutcome(True, f"no particle explained the reading (best log-likelihood {best:.1f}); "
                             f"re-seeded: {how}", ess, resampled=True, recovered=True,
                             max_log_likelihood=best)

    # -- outputs ------------------------------------------------------------------------
    def _require(self) -> ParticleSet:
        if self.particles is None:
            raise InvalidInputError("the belief is not initialised")
        return self.particles

    def estimate(self) -> Estimate:
        mean_p, mean_q, covariance = weighted_moments(self._require())
        return Estimate(Pose(mean_p, mean_q), covariance)

    def hypotheses(self, k: int | None = None) -> list[Pose]:
        """p1 = the kernel-density mode, then k - 1 particles drawn by weight (distinct when possible)."""
        particles = self._require()
        count = self.config.num_hypotheses if k is None else int(k)
        if count < 1:
            raise InvalidInputError(f"need k >= 1, got {count}")
        mode = kernel_mode(particles, position_bandwidth=MODE_POSITION_BANDWIDTH,
                           rotation_bandwidth=MODE_ROTATION_BANDWIDTH, rng=self.rng)
        weights = particles.weights.copy()
        weights[mode] = 0.0
        rest = count - 1
        drawn: list[int] = []
        if rest > 0 and weights.sum() > 0:
            available = int(np.count_nonzero(weights))
            drawn = list(self.rng.choice(particles.size, size=min(rest, available), replace=False,
                                         p=weights / weights.sum()))
            while len(drawn) < rest:  # fewer distinct particles than hypotheses: repeat by weight
                drawn.append(int(self.rng.choice(particles.size, p=particles.weights)))
        index = [mode, *drawn]
        return [Pose(particles.positions[i], particles.quaternions[i]) for i in index]
