"""Tactile and swept-path log-likelihoods of object poses, vectorised over particles.

Contact evidence (the paper's model, ``regrasp_common.core.tactile.ObservationModel``):
for each observed link j, ``d_j`` is the signed distance from the link's capsule surface
to the object (the smallest ``field(axis point) - radius`` over a few points on the
capsule axis, so a touch on the tip or side of a phalanx counts, not only at its pad
centre) and the surface normal is the field's normal at that point; the pad normal is
the link's pad normal. ``log p(y_j | x, p)`` comes from the observation model, summed
over the observed links (contacts *and* links that reported none).

Swept-path evidence: the executed motion was free until it stopped, so any pose in
which a hand sphere (``regrasp_common.core.link_spheres``) penetrates the object deeper
than ``margin`` at any sampled configuration of the path is (almost) impossible: its
log-likelihood gets ``penalty`` (negative) once.

All geometry is transformed into each particle's object frame: ``x_obj = R^T (x - t)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from regrasp_common.core.distance_field import DistanceField
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.link_spheres import LinkSpheres, build_link_spheres, sphere_centers_from_frames
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.tactile import HandPads, ObservationModel, build_hand_pads, pads_from_frames

FloatArray = NDArray[np.float64]

PROBES_PER_LINK = 3
"""Points on each phalanx's capsule axis at which the link's distance is sampled."""


@dataclass(frozen=True)
class LinkProbes:
    """Capsule-axis sample points of the torque-sensed hand links, in their link frames."""

    links: tuple[str, ...]
    """Link names (``model.hand_links`` order)."""
    points: FloatArray
    """(L, P, 3) points on each capsule's axis [m]."""
    radius: float
    """Capsule radius [m]; surface distance = field(point) - radius."""


def build_link_probes(model: RobotModel, *, per_link: int = PROBES_PER_LINK) -> LinkProbes:
    """Probes along every hand link's capsule axis, from ``z = r`` to ``z = length - r``."""
    hand = model.hand
    r = hand.phalanx_radius
    points = []
    for link in model.hand_links:
        length = model.phalanx_length(link)
        z = np.linspace(min(r, length / 2), max(length - r, length / 2), per_link)
        points.append(np.stack([np.zeros(per_link), np.zeros(per_link), z], axis=1))
    return LinkProbes(tuple(model.hand_links), np.array(points), r)


@dataclass(frozen=True)
class HandGeometry:
    """Everything the likelihoods need of the robot: kinematics, pads, probes, spheres."""

    kinematics: Kinematics
    pads: HandPads
    probes: LinkProbes
    spheres: LinkSpheres
    """Swept-path spheres: the palm's cover plus one sphere of the capsule radius at each
    phalanx probe (exact on the axis, slightly inside the capsule between probes, so
    they never over-report penetration there)."""

    @classmethod
    def build(cls, model: RobotModel, kinematics: Kinematics | None = None, *,
              palm_error: float = 0.015) -> HandGeometry:
        kin = kinematics if kinematics is not None else Kinematics(model)
        probes = build_link_probes(model)
        palm = build_link_spheres(model, max_error=palm_error, links=("hand_palm",))
        index = {name: i for i, name in enumerate(model.link_names)}
        per = probes.points.shape[1]
        link_ids = np.concatenate([palm.link_indices] + [np.full(per, index[link]) for link in probes.links])
        centers = np.concatenate([palm.centers, probes.points.reshape(-1, 3)])
        radii = np.concatenate([palm.radii, np.full(len(probes.links) * per, probes.radius)])
        order = np.argsort(link_ids, kind="stable")
        spheres = LinkSpheres(link_ids[order].astype(np.int64), centers[order], radii[order])
        return cls(kin, build_hand_pads(model), probes, spheres)

    @property
    def links(self) -> tuple[str, ...]:
        return self.pads.links


def _to_object_frames(points: FloatArray, positions: FloatArray, rotations: FloatArray) -> FloatArray:
    """World points (K, 3) into every particle's object frame -> (N, K, 3)."""
    return np.einsum("nji,nkj->nki", rotations, points[None, :, :] - positions[:, None, :])


def reading_groups(probes: LinkProbes, observed: tuple[str, ...],
                   contact: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which links each reading is about: masks (R, L) over ``probes.links`` and flags (R,).

    A joint's torque residual is caused by a contact anywhere distal of the joint, and a
    finger reports its most distal joint over threshold; so a contact on link k of a
    finger is evidence that link k *or a link distal to it* touches (the closest of
    them counts). The other links of a finger that reported a contact carry no separate
    evidence (their joints are loaded by it, or their residual may stay below threshold
    with a short lever). On a finger without a contact, each observed link is a
    no-contact reading of its own.
    """
    fingers = [link.rsplit("_link_", 1) for link in probes.links]
    index = {link: i for i, link in enumerate(probes.links)}
    touched = {link.rsplit("_link_", 1)[0] for link, c in zip(observed, contact) if c}
    masks, flags = [], []
    for link, c in zip(observed, contact):
        finger, k = link.rsplit("_link_", 1)
        mask = np.zeros(len(probes.links), dtype=bool)
        if c:
            mask[[i for i, (f, j) in enumerate(fingers) if f == finger and int(j) >= int(k)]] = True
        elif finger in touched:
            continue
        else:
            mask[index[link]] = True
        masks.append(mask)
        flags.append(bool(c))
    return (np.array(masks, dtype=bool).reshape(-1, len(probes.links)), np.array(flags, dtype=bool))


def contact_log_likelihood(geometry: HandGeometry, field: DistanceField, model: ObservationModel,
                           stop_q: FloatArray, observed: tuple[str, ...], contact: NDArray[np.bool_],
                           positions: FloatArray, rotations: FloatArray, *,
                           need_normals: bool = False) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Log-likelihood (N,) of one tactile reading per particle.

    Args:
        stop_q: (21,) configuration where the robot stopped [rad].
        observed: names of the observed links (each a hand link).
        contact: (L,) whether each observed link reported a contact.
        positions, rotations: (N, 3) and (N, 3, 3) particle poses in world.
        need_normals: also return surface normals when the model's normal test is off.

    Returns:
        log-likelihood (N,), per reading of ``reading_groups`` the surface distance
        (N, R) [m] of its closest link and the world surface normal (N, R, 3) there
        (for re-seeding; zeros when not needed).
    """
    masks, flags = reading_groups(geometry.probes, observed, contact)
    n = positions.shape[0]
    if masks.shape[0] == 0:
        return np.zeros(n), np.zeros((n, 0)), np.zeros((n, 0, 3))
    used = np.flatnonzero(masks.any(axis=0))
    links = tuple(geometry.probes.links[i] for i in used)
    frames = geometry.kinematics.link_poses(stop_q, links)[0]  # (U, 4, 4)
    _, pad_normals = pads_from_frames(frames[None], geometry.pads.subset(links))
    probes = geometry.probes.points[used]  # (U, P, 3)
    world = np.einsum("lij,lpj->lpi", frames[:, :3, :3], probes) + frames[:, None, :3, 3]
    count, per = len(links), probes.shape[1]
    local = _to_object_frames(world.reshape(-1, 3), positions, rotations)
    with_normals = need_normals or model.normal_tolerance <= 1.0
    if with_normals:
        dist, normals = field.query(local)
        normals = normals.reshape(n, count * per, 3)
    else:  # the normal test cannot fail: distances alone (a quarter of the lookups)
        dist = field.distance(local)
    dist = dist.reshape(n, count * per) - geometry.probes.radius
    member = np.repeat(masks[:, used], per, axis=1)  # (R, U * P)
    masked = np.where(member[None, :, :], dist[:, None, :], np.inf)  # (N, R, U * P)
    best = np.argmin(masked, axis=2)  # (N, R)
    d = np.take_along_axis(masked, best[..., None], axis=2)[..., 0]
    pad_of_probe = np.repeat(pad_normals[0], per, axis=0)  # (U * P, 3)
    if with_normals:
        n_obj = np.take_along_axis(normals[:, None, :, :], best[..., None, None], axis=2)[:, :, 0]
        n_world = np.einsum("nij,nrj->nri", rotations, n_obj)
        pads = pad_of_probe[best]  # (N, R, 3)
    else:
        n_world = np.zeros((n, masks.shape[0], 3))
        pads = -n_world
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
