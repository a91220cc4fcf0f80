"""Tactile and swept-path log-likelihoods of object poses, vectorised over particles.

Contact evidence (the paper's model, the one shared with the planner:
``regrasp_common.core.observation``): for each observed link j (phalanges, palm, last
arm links), ``d_j`` is the signed distance from the link's probe spheres to the object
(``evaluate_links``: the smallest ``field(probe) - radius``, so a touch on the tip or
side of a phalanx counts, not only at its pad centre) and the surface normal is the
field's normal there. ``log p(y_j | x, p)`` comes from the observation model, summed
over the readings (contacts *and* links that reported none; ``reading_groups``).

Swept-path evidence: the executed motion was free until it stopped, so any pose in
which a hand sphere (``regrasp_common.core.link_spheres``) penetrates the object deeper
than ``margin`` at any sampled configuration of the path is (almost) impossible: its
log-likelihood gets ``penalty`` (negative) once (``swept_penetration``).

All geometry is transformed into each particle's object frame: ``x_obj = R^T (x - t)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field as dataclass_field

import numpy as np
from numpy.typing import NDArray

from regrasp_common.core.distance_field import DistanceField
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.link_spheres import LinkSpheres, build_link_spheres, sphere_centers_from_frames
from regrasp_common.core.observation import (LinkProbes, ObservationModel, build_link_probes, evaluate_links)
from regrasp_common.core.robot_model import PALM_LINK, RobotModel

FloatArray = NDArray[np.float64]

SWEPT_PROBES_PER_LINK = 3
"""Spheres on each phalanx's capsule axis in the swept-path test."""


@dataclass(frozen=True)
class HandGeometry:
    """Everything the likelihoods need of the robot: kinematics, the observed links' probes, spheres."""

    kinematics: Kinematics
    observation: ObservationModel
    """The model the probes were built for (``contact_log_likelihood`` checks it)."""
    probes: LinkProbes
    """Probes of the observed links (``observation.build_link_probes``)."""
    spheres: LinkSpheres
    """Swept-path spheres: the palm's cover plus one sphere of the capsule radius at each
    of ``SWEPT_PROBES_PER_LINK`` points on every phalanx axis (exact on the axis, slightly
    inside the capsule between them, so they never over-report penetration there)."""
    _subsets: dict[tuple[str, ...], LinkProbes] = dataclass_field(default_factory=dict, repr=False,
                                                                  compare=False)

    @classmethod
    def build(cls, model: RobotModel, kinematics: Kinematics | None = None, *,
              observation: ObservationModel | None = None, palm_error: float = 0.015) -> HandGeometry:
        kin = kinematics if kinematics is not None else Kinematics(model)
        obs = observation if observation is not None else ObservationModel()
        r = model.hand.phalanx_radius
        palm = build_link_spheres(model, max_error=palm_error, links=(PALM_LINK,))
        index = {name: i for i, name in enumerate(model.link_names)}
        link_ids, centers = [palm.link_indices], [palm.centers]
        for link in model.hand_links:
            length = model.phalanx_length(link)
            z = np.linspace(min(r, length / 2), max(length - r, length / 2), SWEPT_PROBES_PER_LINK)
            centers.append(np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1))
            link_ids.append(np.full(len(z), index[link]))
        ids = np.concatenate(link_ids)
        radii = np.concatenate([palm.radii, np.full(len(ids) - palm.count, r)])
        order = np.argsort(ids, kind="stable")
        spheres = LinkSpheres(ids[order].astype(np.int64), np.concatenate(centers)[order], radii[order])
        return cls(kin, obs, build_link_probes(model, obs), spheres)

    @property
    def links(self) -> tuple[str, ...]:
        """The observed links."""
        return self.probes.links

    def probes_of(self, links: tuple[str, ...]) -> LinkProbes:
        """``probes.subset(links)``, memoised."""
        sub = self._subsets.get(links)
        if sub is None:
            sub = self._subsets[links] = self.probes.subset(links)
        return sub


def pose_matrices(positions: FloatArray, rotations: FloatArray) -> FloatArray:
    """(N, 4, 4) world transforms from positions (N, 3) and rotation matrices (N, 3, 3)."""
    out = np.zeros((positions.shape[0], 4, 4))
    out[:, :3, :3] = rotations
    out[:, :3, 3] = positions
    out[:, 3, 3] = 1.0
    return out


def reading_groups(probes: LinkProbes, observed: tuple[str, ...],
                   contact: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which links each reading is about: masks (R, L) over ``probes.links`` and flags (R,).

    A finger joint's torque residual is caused by a contact anywhere distal of the
    joint, and a finger reports its most distal joint over threshold; so a contact on
    phalanx k of a finger is evidence that phalanx k *or one distal to it* touches (the
    closest of them counts). The other phalanges of a finger that reported a contact
    carry no separate evidence (their joints are loaded by it, or their residual may stay
    below threshold with a short lever). On a finger without a contact, each observed
    phalanx is a no-contact reading of its own. The palm and the arm links (localised
    from the arm's torques) are one reading each.
    """
    chains = [probes.chains[probes.index(link)] for link in observed]
    touched = {chain[0] for chain, c in zip(chains, contact) if c and chain is not None}
    masks, flags = [], []
    for link, chain, c in zip(observed, chains, contact):
        mask = np.zeros(len(probes.links), dtype=bool)
        if chain is None:
            mask[probes.index(link)] = True
        elif c:
            finger, k = chain
            mask[[i for i, other in enumerate(probes.chains)
                  if other is not None and other[0] == finger and other[1] >= k]] = True
        elif chain[0] in touched:
            continue
        else:
            mask[probes.index(link)] = True
        masks.append(mask)
        flags.append(bool(c))
    return (np.array(masks, dtype=bool).reshape(-1, len(probes.links)), np.array(flags, dtype=bool))


def contact_log_likelihood(geometry: HandGeometry, field: DistanceField, model: ObservationModel,
                           stop_q: FloatArray, observed: tuple[str, ...], contact: NDArray[np.bool_],
                           positions: FloatArray, rotations: FloatArray, *, object_box: FloatArray | None = None,
                           need_normals: bool = False) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Log-likelihood (N,) of one tactile reading per particle.

    Args:
        stop_q: (21,) configuration where the robot stopped [rad].
        observed: names of the observed links (each one of ``geometry.links``).
        contact: (L,) whether each observed link reported a contact.
        positions, rotations: (N, 3) and (N, 3, 3) particle poses in world.
        object_box: (2, 3) object-frame bounds of the object's mesh [m], to skip the
            lookups of far probes (None: every probe is looked up).
        need_normals: also return surface normals when the model's normal test is off, and
            every distance (no pruning: re-seeding moves particles by far distances too).

    Returns:
        log-likelihood (N,), per reading of ``reading_groups`` the surface distance
        (N, R) [m] of its closest link and the world surface normal (N, R, 3) there
        (for re-seeding; zeros when not needed).
    """
    if model != geometry.observation:
        raise InvalidInputError("the hand geometry's probes were built for another observation model")
    masks, flags = reading_groups(geometry.probes, observed, contact)
    n = positions.shape[0]
    if masks.shape[0] == 0:
        return np.zeros(n), np.zeros((n, 0)), np.zeros((n, 0, 3))
    used = np.flatnonzero(masks.any(axis=0))
    links = tuple(geometry.probes.links[i] for i in used)
    frames = geometry.kinematics.link_poses(stop_q, links)  # (1, U, 4, 4)
    readings = evaluate_links(model, geometry.probes_of(links), field, None if need_normals else object_box,
                              frames, pose_matrices(positions, rotations), with_normals=need_normals)
    member = masks[:, used]  # (R, U)
    masked = np.where(member[None, :, :], readings.distance[0][:, None, :], np.inf)  # (N, R, U)
    best = np.argmin(masked, axis=2)  # (N, R)
    d = np.take_along_axis(masked, best[..., None], axis=2)[..., 0]
    n_world = np.take_along_axis(readings.surface_normal[0][:, None, :, :], best[..., None, None], axis=2)[:, :, 0]
    pads = readings.pad_normal[0][best]  # (N, R, 3)
    ll = model.log_likelihood(flags[None, :], d, n_world, pads)
    return np.asarray(ll.sum(axis=1)), np.asarray(d), np.asarray(n_world)


def swept_penetration(geometry: HandGeometry, field: DistanceField, path_q: FloatArray, *, margin: float,
                      object_box: FloatArray, positions: FloatArray,
                      rotations: FloatArray) -> NDArray[np.bool_]:
    """Whether any hand sphere at any path configuration penetrates each particle's object (N,).

    Args:
        path_q: (M, 21) configurations of the executed path [rad].
        margin: penetration depth tolerated [m] (sphere-cover bulge, field error, the
            contact itself at the end of the path).
        object_box: (2, 3) axis-aligned bounds of the object in its frame [m];
            sphere/particle pairs that cannot touch it are skipped without a field query.
    """
    if path_q.shape[0] == 0:
        return np.zeros(positions.shape[0], dtype=bool)
    centers = sphere_centers_from_frames(geometry.kinematics.forward(path_q), geometry.spheres)
    radii = np.tile(geometry.spheres.radii, path_q.shape[0])
    centers = centers.reshape(-1, 3)
    box_center = 0.5 * (object_box[0] + object_box[1])
    box_half = 0.5 * (object_box[1] - object_box[0])
    box_radius = float(np.linalg.norm(box_half) + np.linalg.norm(box_center))
    hit = np.zeros(positions.shape[0], dtype=bool)
    everyone, _, _ = _near_spheres(centers, radii, positions, rotations, box_center, box_half, box_radius)
    if not np.any(everyone):
        return hit
    centers, radii = centers[everyone], radii[everyone]
    # Particles in cells of SWEPT_CLUSTER_CELL: per cell, spheres far from every member's
    # object box are dropped in one cheap test, then the members test the rest.
    cells = np.floor(positions / SWEPT_CLUSTER_CELL).astype(np.int64)
    _, labels = np.unique(cells, axis=0, return_inverse=True)
    order = np.argsort(labels.reshape(-1), kind="stable")
    bounds = np.flatnonzero(np.diff(labels.reshape(-1)[order])) + 1
    for members in np.split(order, bounds):
        hit[members] = _swept_cluster(field, centers, radii, positions[members], rotations[members],
                                      box_center, box_half, box_radius, margin)
    return hit


def _near_spheres(centers: FloatArray, radii: FloatArray, positions: FloatArray, rotations: FloatArray,
                  box_center: FloatArray, box_half: FloatArray,
                  box_radius: float) -> tuple[NDArray[np.bool_], FloatArray, float]:
    """Spheres (K,) that may touch the object box of some particle: in the frame of a
    reference particle, every particle's box lies within the reference box grown by
    ``grow``, the particles' largest offset (position + rotation angle x ``box_radius``).

    Returns the mask, the sphere centres in the reference frame (K, 3) and ``grow`` [m].
    """
    ref = int(np.argmin(np.linalg.norm(positions - positions.mean(axis=0), axis=1)))
    offset = np.linalg.norm(positions - positions[ref], axis=1)
    cos = (np.einsum("ij,nij->n", rotations[ref], rotations) - 1.0) / 2.0
    grow = float(np.max(offset + np.arccos(np.clip(cos, -1.0, 1.0)) * box_radius))
    in_ref = (centers - positions[ref]) @ rotations[ref]
    near = np.all(np.abs(in_ref - box_center) <= box_half + (radii + grow)[:, None], axis=1)
    return np.asarray(near), in_ref, grow


SWEPT_CLUSTER_CELL = 0.045
"""Cell size [m] of the particle clusters of the swept-path test."""


def _swept_cluster(field: DistanceField, centers: FloatArray, radii: FloatArray, positions: FloatArray,
                   rotations: FloatArray, box_center: FloatArray, box_half: FloatArray, box_radius: float,
                   margin: float) -> NDArray[np.bool_]:
    """``swept_penetration`` for one cluster of nearby particles (n,)."""
    hit = np.zeros(positions.shape[0], dtype=bool)
    near, in_ref, grow = _near_spheres(centers, radii, positions, rotations, box_center, box_half, box_radius)
    if not np.any(near):
        return hit
    # The field is 1-Lipschitz and every member's frame differs from the reference one
    # by at most ``grow`` at these points: a sphere farther than that from the reference
    # surface cannot penetrate any member.
    near[near] = field.distance(in_ref[near]) - radii[near] + margin < grow
    if not np.any(near):
        return hit
    centers, radii = centers[near], radii[near]
    # Fine: each near sphere in each member's frame, kept when inside the object's box
    # grown by its radius; only those query the field. float32 here: the (n, K, 3)
    # stage is memory-bound, and 1e-7 relative error is far below the field's accuracy.
    local = np.matmul(centers.astype(np.float32)[None, :, :] - positions[:, None, :].astype(np.float32),
                      rotations.astype(np.float32))  # (n, K, 3) = R^T (c - t)
    reach = (box_half + radii[:, None]).astype(np.float32)
    gap = np.abs(local - box_center.astype(np.float32))
    inside = (gap[..., 0] <= reach[:, 0]) & (gap[..., 1] <= reach[:, 1]) & (gap[..., 2] <= reach[:, 2])
    particle, sphere = np.nonzero(inside)
    if len(particle) == 0:
        return hit
    penetrating = field.distance(local[particle, sphere].astype(np.float64)) - radii[sphere] < -margin
    hit[particle[penetrating]] = True
    return hit


def validate_configuration(q: FloatArray, num_joints: int, what: str) -> FloatArray:
    array = np.asarray(q, dtype=np.float64)
    if array.shape != (num_joints,) or not np.all(np.isfinite(array)):
        raise InvalidInputError(f"{what} must be {num_joints} finite joint angles, got shape {array.shape}")
    return array
