"""The cost terms of Zito et al. (2013) eq. (5)-(7), vectorised over configurations.

* ``d_SE3``: palm-pose distance ‖Δp‖ + ρ·θ (θ the rotation angle between the palms);
* ``ψ(x, x') = ζ·d_SE3(W(x), W(x')) + (1 − ζ)·‖x − x'‖`` and ``d_bound = ψ`` inside the
  SE(3) ball B(r_l, r_a) and the joint ball B_n(r), +∞ outside;
* ``d_cfg``: joint-limit penalty, Σ_j (1 − m_j / (f·range_j))² over the arm joints with
  margin m_j to their nearest limit below f·range_j (the hand's pre-grasp shape sits near
  its opening limit by design, so hand joints are not penalised);
* ``d``: d_SE3 from the palm to the goal palm; ``d_A``: the same split into a
  translational and a rotational part, each a Mahalanobis norm with the diagonal
  covariance A normalised to unit mean (so an isotropic A gives exactly ``d``);
* ``h(x, p)``: expected contact of every observed link (phalanges, palm, last arm
  links) for the object at p: ``regrasp_common.core.observation.evaluate_links``, the
  very function and parameters the belief's likelihood uses, and ``J̄(x) = 1/(k−1) Σ_{i≥2} exp(−‖h(x, p^i) − h(x, p^1)‖)``
  (1 when k = 1: nothing to tell apart); an edge's J̄ is its mean over the edge
  densified at ``cost_resolution`` (``edge_jbar``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import NUM_ARM_JOINTS, Kinematics
from regrasp_common.core.object_model import ObjectModel
from regrasp_common.core.robot_model import PALM_LINK, RobotModel
from regrasp_common.core.se3 import FloatArray
from regrasp_common.core.observation import (LinkProbes, ObservationModel, build_link_probes, evaluate_links,
                                                object_bounds)

from regrasp_planner.core.belief import PlanningBelief
from regrasp_planner.core.collision import densify
from regrasp_planner.core.config import MODE_IG, MODE_PLAIN, PlannerConfig


H_CHUNK = 512
"""Configurations per ``evaluate_links`` call in ``expected_contacts`` (bounds the memory)."""


def fingertip_pad_links(model: RobotModel) -> tuple[str, ...]:
    """The distal (last) torque-sensed link of each finger and of the thumb."""
    distal: dict[str, str] = {}
    for link in model.hand_links:
        finger = link.rsplit("_link_", 1)[0]
        distal[finger] = link  # hand_links lists each finger proximal to distal
    return tuple(distal.values())


@dataclass(frozen=True)
class PalmPoses:
    """Palm frames of N configurations."""

    positions: FloatArray
    """(N, 3) [m]."""
    quaternions: FloatArray
    """(N, 4) xyzw."""


def se3_distance(a: PalmPoses, b: PalmPoses, rho: float) -> FloatArray:
    """(N,) ‖Δp‖ + ρ·θ between paired palm poses (b may have N or 1 rows)."""
    dp = np.linalg.norm(a.positions - b.positions, axis=1)
    dot = np.clip(np.abs(np.sum(a.quaternions * b.quaternions, axis=1)), 0.0, 1.0)
    return dp + rho * 2.0 * np.arccos(dot)


def quaternion_gap(a: PalmPoses, b: PalmPoses) -> FloatArray:
    """(N,) 1 − |<q, q'>|, the rotational measure of the paper's SE(3) ball."""
    return 1.0 - np.clip(np.abs(np.sum(a.quaternions * b.quaternions, axis=1)), 0.0, 1.0)


def limit_penalty(q: FloatArray, lower: FloatArray, upper: FloatArray, fraction: float) -> FloatArray:
    """d_cfg (N,) for configurations (N, D) with limits (D,)."""
    band = fraction * (upper - lower)
    margin = np.minimum(q - lower, upper - q)
    return np.sum(np.clip(1.0 - margin / band, 0.0, 1.0) ** 2, axis=1)


@dataclass(frozen=True)
class NodeTerms:
    """Per-configuration cost terms for one belief and one mode."""

    palm: PalmPoses
    jbar: FloatArray
    """(N,) J̄(x) in (0, 1] (all 1 in the plain mode's edge costs, but always computed)."""
    d_cfg: FloatArray
    """(N,) joint-limit penalty."""
    goal: FloatArray
    """(N,) workspace distance to the goal palm: d (plain) or d_A (IG)."""


@dataclass(frozen=True, eq=False)
class CostModel:
    """Evaluates h, J̄, d_cfg, goal distances and edge costs of one planning problem."""

    kin: Kinematics
    obj: ObjectModel
    config: PlannerConfig
    observation: ObservationModel = field(default_factory=ObservationModel, kw_only=True)
    probes: LinkProbes = field(init=False, repr=False)
    """Probes of the observation model's links (h has one entry per link)."""
    _box: FloatArray = field(init=False, repr=False)
    _center: FloatArray = field(init=False, repr=False)
    _radius: float = field(init=False, repr=False)
    _reach: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        hand = self.kin.model.hand
        # Farthest a pad can be from the palm frame origin: finger base + the whole finger.
        base = float(np.linalg.norm([hand.finger_row_x, 1.5 * hand.finger_spacing, hand.palm_size[2]]))
        reach = base + max(sum(hand.finger_lengths), sum(hand.thumb_lengths)) + 2 * hand.phalanx_radius
        probes = build_link_probes(self.kin.model, self.observation)
        rigid = [i for i, link in enumerate(probes.links) if link not in self.kin.model.hand_links]
        if rigid:
            # The palm and links 7/6 keep their distance to the palm origin (on joint 7's axis).
            home = self.kin.model.home
            palm = self.kin.link_poses(home, [PALM_LINK])[0, 0, :3, 3]
            frames = self.kin.link_poses(home, [probes.links[i] for i in rigid])[0]
            for row, i in enumerate(rigid):
                mine = probes.owner == i
                points = probes.centers[mine] @ frames[row, :3, :3].T + frames[row, :3, 3]
                reach = max(reach, float(np.max(np.linalg.norm(points - palm, axis=1) + probes.radii[mine])))
        object.__setattr__(self, "_reach", reach)
        vertices = np.asarray(self.obj.mesh.vertices, dtype=np.float64)
        center = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
        object.__setattr__(self, "probes", probes)
        object.__setattr__(self, "_box", object_bounds(vertices))
        object.__setattr__(self, "_center", center)
        object.__setattr__(self, "_radius", float(np.max(np.linalg.norm(vertices - center, axis=1))))

    # -- per configuration -------------------------------------------------------------
    def palm_poses(self, q: FloatArray) -> PalmPoses:
        frames = self.kin.link_poses(q, [PALM_LINK])[:, 0]
        return PalmPoses(frames[:, :3, 3].copy(), Rotation.from_matrix(frames[:, :3, :3]).as_quat())

    def expected_contacts(self, q: FloatArray, belief: PlanningBelief) -> FloatArray:
        """h(x, p^i): (N, k, L) expected contact of every observed link for configurations (N, 21).

        ``evaluate_links`` with the belief's model: the same numbers as the belief's
        likelihood for the same link poses. Evaluated in chunks of ``H_CHUNK`` configurations.
        """
        q = np.asarray(q, dtype=np.float64).reshape(-1, self.kin.model.num_joints)
        poses = belief.matrices()
        out = np.zeros((q.shape[0], poses.shape[0], len(self.probes.links)))
        for start in range(0, q.shape[0], H_CHUNK):
            frames = self.kin.link_poses(q[start:start + H_CHUNK], self.probes.links)
            out[start:start + H_CHUNK] = evaluate_links(self.observation, self.probes, self.obj.field, self._box,
                                                        frames, poses, reach=self.observation.informative_distance
                                                        ).expected
        return out

    def jbar(self, q: FloatArray, belief: PlanningBelief) -> FloatArray:
        """J̄(x) (N,); exactly 1 when k = 1."""
        n = np.asarray(q).reshape(-1, self.kin.model.num_joints).shape[0]
        if len(belief.hypotheses) < 2:
            return np.ones(n)
        q = np.asarray(q, dtype=np.float64).reshape(n, -1)
        out = np.ones(n)
        # A palm farther than the fingers reach from every hypothesis feels nothing: skip it.
        palm = self.kin.link_poses(q, [PALM_LINK])[:, 0, :3, 3]
        matrices = belief.matrices()
        centres = np.einsum("kij,j->ki", matrices[:, :3, :3], self._center) + matrices[:, :3, 3]
        limit = self._reach + self._radius + self.observation.d_max
        near = np.any(np.sum((palm[:, None, :] - centres[None]) ** 2, axis=2) < limit ** 2, axis=1)
        if np.any(near):
            h = self.expected_contacts(q[near], belief)
            phi = np.linalg.norm(h[:, 1:] - h[:, :1], axis=2)
            out[near] = np.mean(np.exp(-phi), axis=1)
        return out

    def edge_jbar(self, qa: FloatArray, qb: FloatArray, belief: PlanningBelief, *,
                  ends: tuple[FloatArray, FloatArray] | None = None) -> FloatArray:
        """J̄ of straight edges (E,): the mean of J̄ over each edge densified at ``cost_resolution``.

        The paper's h_t(x, x') is the sequence of expected readings from x to x'; averaging
        J̄ along it (instead of taking J̄(x') alone) keeps a long edge from collecting the
        discount of an informative end point over its whole length.  ``ends`` = (J̄(qa),
        J̄(qb)) when already known (only the interior samples are then evaluated).
        """
        if qa.shape[0] == 0:
            return np.zeros(0)
        if len(belief.hypotheses) < 2:
            return np.ones(qa.shape[0])
        samples, owner = densify(qa, qb, self.config.cost_resolution)
        counts = np.bincount(owner, minlength=qa.shape[0])
        if ends is None:
            return np.bincount(owner, weights=self.jbar(samples, belief), minlength=qa.shape[0]) / counts
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        interior = np.ones(samples.shape[0], dtype=bool)
        interior[first] = False
        interior[first + counts - 1] = False
        total = ends[0] + ends[1] + np.bincount(owner[interior], weights=self.jbar(samples[interior], belief),
                                                minlength=qa.shape[0])
        return total / counts

    def goal_distance(self, palm: PalmPoses, goal: PalmPoses, belief: PlanningBelief | None,
                      mode: str) -> FloatArray:
        """d (plain) or d_A (IG) from palm poses (N) to the goal palm (1)."""
        weights = self.mahalanobis_weights(belief) if mode == MODE_IG and belief is not None else None
        if weights is None:
            return se3_distance(palm, goal, self.config.rho)
        dp = palm.positions - goal.positions
        dr = (Rotation.from_quat(palm.quaternions) * Rotation.from_quat(goal.quaternions).inv()).as_rotvec()
        return (np.sqrt(np.sum(weights[:3] * dp ** 2, axis=1))
                + self.config.rho * np.sqrt(np.sum(weights[3:] * dr ** 2, axis=1)))

    def mahalanobis_weights(self, belief: PlanningBelief) -> FloatArray | None:
        """Per-axis 1/A_ii normalised to unit mean per block (6,), or None when A is isotropic.

        A is the belief's diagonal covariance plus ``mahalanobis_factor``² on every axis; with
        one hypothesis (k = 1) the belief carries no spread to use and A is taken as isotropic.
        """
        if len(belief.hypotheses) < 2:
            return None
        cov = belief.covariance_diagonal + self.config.mahalanobis_factor ** 2
        if np.any(cov <= 0):
            return None
        weights = np.empty(6)
        for block in (slice(0, 3), slice(3, 6)):
            inverse = 1.0 / cov[block]
            weights[block] = inverse / np.mean(inverse)
        if np.allclose(weights, 1.0, rtol=0.0, atol=1e-9):
            return None
        return weights

    def node_terms(self, q: FloatArray, belief: PlanningBelief | None, goal: PalmPoses, mode: str) -> NodeTerms:
        if mode not in (MODE_PLAIN, MODE_IG):
            raise InvalidInputError(f"unknown cost mode {mode!r}")
        model = self.kin.model
        palm = self.palm_poses(q)
        jbar = self.jbar(q, belief) if belief is not None else np.ones(q.shape[0])
        arm = slice(0, NUM_ARM_JOINTS)
        d_cfg = limit_penalty(q[:, arm], model.lower_limits[arm], model.upper_limits[arm], self.config.limit_fraction)
        return NodeTerms(palm, jbar, d_cfg, self.goal_distance(palm, goal, belief, mode))

    # -- per edge ------------------------------------------------------------------------
    def psi(self, qa: FloatArray, qb: FloatArray, pa: PalmPoses, pb: PalmPoses) -> FloatArray:
        """ψ (E,) and nothing else (no bounds)."""
        zeta = self.config.zeta
        return zeta * se3_distance(pa, pb, self.config.rho) + (1.0 - zeta) * np.linalg.norm(qb - qa, axis=1)

    def d_bound(self, qa: FloatArray, qb: FloatArray, pa: PalmPoses, pb: PalmPoses) -> FloatArray:
        """ψ inside B(r_l, r_a) × B_n(r), +∞ outside (E,)."""
        c = self.config
        psi = self.psi(qa, qb, pa, pb)
        inside = ((np.linalg.norm(pa.positions - pb.positions, axis=1) <= c.r_l)
                  & (quaternion_gap(pa, pb) <= c.r_a ** 2)
                  & (np.linalg.norm(qb - qa, axis=1) <= c.r))
        return np.where(inside, psi, np.inf)

    def edge_costs(self, d_bound: FloatArray, jbar_to: FloatArray, d_cfg_to: FloatArray, mode: str) -> FloatArray:
        """α·d_bound + γ·d_cfg(x') (plain) or α·J̄(x')·d_bound + γ·d_cfg(x') (IG), (E,)."""
        c = self.config
        factor = jbar_to if mode == MODE_IG else 1.0
        return c.alpha * factor * d_bound + c.gamma * d_cfg_to


def palm_subset(palm: PalmPoses, index: np.ndarray | slice) -> PalmPoses:
    return PalmPoses(palm.positions[index], palm.quaternions[index])
