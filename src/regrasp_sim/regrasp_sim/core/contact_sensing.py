"""Contacts from joint-torque residuals: which hand links touch something.

The residual of a joint is ``|tau_measured - tau_model(q, qd, qdd)|``: the motor torque
pybullet applied under position control minus the torque the rigid-body model needs for
the measured motion (inverse dynamics, no contact). A contact force on a phalanx loads
its own joint and every joint proximal to it, so the contact is put on the *most distal*
joint of the finger whose residual exceeds its threshold. Two simultaneous contacts on
one finger are reported as the distal one (documented limitation).

The palm and the last arm links have no joint of their own between them and the hand:
a contact there shows in the arm's seven residuals only. When an arm residual exceeds
its threshold, ``fit_point_contact`` finds the candidate point (on the palm, link 7,
link 6, or a flagged finger's pad) whose single contact force best explains the signed
residual vector; a finger candidate means the fingers' contacts explain it, an arm-link
candidate becomes a contact on that link.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from regrasp_common.core.observation import LinkProbes
from regrasp_common.core.se3 import FloatArray


@dataclass(frozen=True)
class FingerChain:
    """One finger: its joint indices (into the 21) and links, proximal first."""

    name: str
    joint_indices: tuple[int, ...]
    links: tuple[str, ...]


@dataclass(frozen=True)
class LinkContact:
    """A link the residuals flag, with the residual of the joint that carries it."""

    link: str
    joint_index: int
    residual: float
    """[N m]"""
    point: FloatArray | None = None
    """Localised contact point in world [m] (arm-torque contacts; None: the link's pad)."""
    normal: FloatArray | None = None
    """Outward surface normal at ``point`` (world)."""
    force: float = 0.0
    """Estimated contact force [N] (arm-torque contacts; 0: from the residual and lever)."""


def detect_link_contacts(residuals: FloatArray, thresholds: FloatArray,
                         fingers: tuple[FingerChain, ...],
                         watched: frozenset[str] | None = None) -> list[LinkContact]:
    """Links in contact, one per finger at most.

    Args:
        residuals: |tau_measured - tau_model| of all joints, shape (21,) [N m].
        thresholds: per-joint thresholds, shape (21,) [N m].
        fingers: the finger chains.
        watched: links whose contacts are reported (None: all).
    """
    over = np.asarray(residuals) > np.asarray(thresholds)
    contacts: list[LinkContact] = []
    for finger in fingers:
        for joint, link in reversed(list(zip(finger.joint_indices, finger.links))):
            if over[joint]:
                if watched is None or link in watched:
                    contacts.append(LinkContact(link, joint, float(residuals[joint])))
                break
    return contacts


# ----------------------------------------------------------------- palm and wrist (arm torques)


@dataclass(frozen=True)
class SurfacePoints:
    """Candidate contact points on the arm-sensed links, in their link frames."""

    links: tuple[str, ...]
    points: FloatArray
    """(Q, 3) points on the surface of each link's probe-sphere union [m]."""
    normals: FloatArray
    """(Q, 3) outward unit normals there."""
    owner: NDArray[np.int64]
    """(Q,) index into ``links``."""


def surface_points(probes: LinkProbes) -> SurfacePoints:
    """Points on the union of each link's probe spheres (26 directions per sphere; points
    inside another sphere of the same link are dropped), with their outward normals."""
    grid = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)],
                    dtype=np.float64)
    directions = grid / np.linalg.norm(grid, axis=1, keepdims=True)
    points, normals, owner = [], [], []
    for row in range(len(probes.links)):
        mine = probes.owner == row
        centers, radii = probes.centers[mine], probes.radii[mine]
        candidates = (centers[:, None, :] + radii[:, None, None] * directions[None]).reshape(-1, 3)
        outward = np.tile(directions, (len(radii), 1))
        source = np.repeat(np.arange(len(radii)), len(directions))
        gap = np.linalg.norm(candidates[:, None, :] - centers[None], axis=2) - radii[None]  # (q, s)
        gap[np.arange(len(source)), source] = np.inf
        keep = np.all(gap >= -1e-9, axis=1)
        points.append(candidates[keep])
        normals.append(outward[keep])
        owner.append(np.full(int(keep.sum()), row, dtype=np.int64))
    return SurfacePoints(probes.links, np.concatenate(points), np.concatenate(normals), np.concatenate(owner))


def point_jacobians(link_jacobians: FloatArray, origins: FloatArray, points: FloatArray) -> FloatArray:
    """Linear Jacobians (Q, 3, J) of world points rigidly attached to links.

    Args:
        link_jacobians: (Q, 6, J) geometric Jacobians of each point's link frame origin
            (rows 0-2 linear, 3-5 angular, world frame).
        origins: (Q, 3) world positions of those link frame origins [m].
        points: (Q, 3) world points [m].
    """
    linear, angular = link_jacobians[:, :3], link_jacobians[:, 3:]
    lever = points - origins  # v_p = v_o + w x (p - o) = v_o - (p - o) x w
    return linear - np.cross(lever[:, :, None], angular, axisa=1, axisb=1, axisc=1)


@dataclass(frozen=True)
class WrenchFit:
    """The candidate point whose single contact force best explains the arm's residual."""

    index: int
    """Row of the chosen candidate."""
    force: FloatArray
    """(3,) estimated external force on the robot there, world [N]."""
    error: float
    """||J^T F + r|| of the fit [N m] (0: explained exactly)."""
    explained: float
    """1 − error / ||r||: share of the residual the contact explains."""
    closest: int = -1
    """Row of the candidate with the smallest misfit (``index`` when no line-of-action choice
    was made)."""


MIN_INWARD_COSINE = 0.5
"""A candidate counts only if its fitted force points into the robot's surface there
within 60° (cos ≥ 0.5): the world pushes, it cannot pull."""


LINE_OF_ACTION_TOLERANCE = 0.015
"""[m] A candidate whose misfit per newton of force is within this of the best one lies on
the force's line of action as far as the residual can tell (a single force on one rigid
chain fixes its line of action, not the point along it; the candidate points are a
sphere cover of the links, about this coarse)."""


def fit_point_contact(residual: FloatArray, jacobians: FloatArray, normals: FloatArray,
                      points: FloatArray | None = None, *,
                      line_tolerance: float = LINE_OF_ACTION_TOLERANCE) -> WrenchFit:
    """Isolate one contact from a signed joint-torque residual (a contact particle filter's
    measurement model, over a fixed set of candidate points).

    The residual is ``r = tau_measured − tau_model = −J_p^T F`` for an external force F at
    the contact point p; for each candidate the least-squares F is solved. Candidates whose
    force pushes into the surface (``MIN_INWARD_COSINE``) are kept (all when none pushes).
    Among those, every candidate whose misfit ``||J_p^T F + r||`` per newton is within
    ``line_tolerance`` of the best lies on the same line of action; with ``points`` given, the
    contact is the first of them the force meets coming from outside (smallest ``p · F̂``:
    a palm pressed from below, not the wrist link behind it on the same line). Without
    ``points`` the smallest misfit wins.

    Args:
        residual: (J,) signed residual [N m].
        jacobians: (Q, 3, J) linear Jacobians of the candidate points.
        normals: (Q, 3) outward surface normals at the candidates (world).
        points: (Q, 3) the candidates' world positions [m], optional.
        line_tolerance: [m], see above.
    """
    r = np.asarray(residual, dtype=np.float64)
    gram = jacobians @ np.swapaxes(jacobians, 1, 2) + 1e-9 * np.eye(3)  # (Q, 3, 3)
    force = -np.linalg.solve(gram, (jacobians @ r)[..., None])[..., 0]  # (Q, 3)
    misfit = np.linalg.norm(np.einsum("qij,qi->qj", jacobians, force) + r, axis=1)
    size = np.linalg.norm(force, axis=1)
    inward = -np.einsum("qi,qi->q", force, normals) >= MIN_INWARD_COSINE * np.maximum(size, 1e-12)
    usable = inward if np.any(inward) else np.ones_like(inward)
    score = np.where(usable, misfit, np.inf)
    best = closest = int(np.argmin(score))
    if points is not None:
        per_newton = misfit / np.maximum(size, 1e-12)
        on_line = usable & (per_newton <= per_newton[best] + line_tolerance)
        direction = force[best] / max(float(size[best]), 1e-12)
        upstream = np.where(on_line, np.asarray(points, dtype=np.float64) @ direction, np.inf)
        best = int(np.argmin(upstream))
    total = float(np.linalg.norm(r))
    return WrenchFit(best, force[best], float(misfit[best]), 1.0 - float(misfit[best]) / max(total, 1e-12),
                     closest)
