"""Batched collision checks of the arm+hand: link spheres against the table plane and the object.

The robot is the foundation's conservative sphere cover (``build_link_spheres``): a
configuration is free when every sphere clears the table top (z = 0, except the base
links ``lbr_iiwa_link_0``/``link_1`` that stand on it) by ``table_margin`` and the object's
signed distance field at the hypothesis p1 by ``object_margin``.  Everything is vectorised
over configurations; edges are checked by densifying them into configurations.

Checks are split so that the table part of the arm (which depends only on the 7 arm
joints) can be memoised across plans, while the hand and the object part are
recomputed whenever the belief (p1) or the hand interpolation changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import NUM_ARM_JOINTS, Kinematics
from regrasp_common.core.link_spheres import LinkSpheres, build_link_spheres, sphere_centers_from_frames
from regrasp_common.core.object_model import ObjectModel
from regrasp_common.core.se3 import FloatArray, Pose

BoolArray = NDArray[np.bool_]
TABLE_EXEMPT_LINKS = ("lbr_iiwa_link_0", "lbr_iiwa_link_1")
"""Links standing on the table (their spheres dip below z = 0 by construction)."""


def densify(qa: FloatArray, qb: FloatArray, resolution: float) -> tuple[FloatArray, NDArray[np.int64]]:
    """Samples along straight joint-space edges.

    Args:
        qa, qb: (E, D) edge end points.
        resolution: largest per-joint step between consecutive samples [rad].

    Returns:
        samples (M, D) including both ends of every edge, and owner (M,) the edge of each sample.
    """
    steps = np.maximum(1, np.ceil(np.abs(qb - qa).max(axis=1) / resolution).astype(np.int64))
    owner = np.repeat(np.arange(qa.shape[0]), steps + 1)
    starts = np.concatenate([[0], np.cumsum(steps + 1)[:-1]])
    t = (np.arange(owner.size) - starts[owner]) / steps[owner]
    return qa[owner] + t[:, None] * (qb[owner] - qa[owner]), owner


@dataclass(frozen=True, eq=False)
class CollisionChecker:
    """Sphere model of the robot against the table and (optionally) the object at one pose."""

    kin: Kinematics
    obj: ObjectModel
    table_margin: float = field(default=0.01, kw_only=True)
    object_margin: float = field(default=0.0, kw_only=True)
    spheres: LinkSpheres = field(init=False, repr=False)
    _arm_sphere: BoolArray = field(init=False, repr=False)
    _table_sphere: BoolArray = field(init=False, repr=False)
    _object_center: FloatArray = field(init=False, repr=False)
    _object_radius: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        model = self.kin.model
        spheres = build_link_spheres(model)
        names = model.link_names
        # Links moved by the arm joints only: the iiwa links, the palm (fixed to the flange).
        hand_links = set(model.hand_links) | set(model.fingertip_links)
        arm = np.array([names[i] not in hand_links for i in spheres.link_indices])
        table = np.array([names[i] not in TABLE_EXEMPT_LINKS for i in spheres.link_indices])
        vertices = np.asarray(self.obj.mesh.vertices, dtype=np.float64)
        center = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
        object.__setattr__(self, "spheres", spheres)
        object.__setattr__(self, "_arm_sphere", arm)
        object.__setattr__(self, "_table_sphere", table)
        object.__setattr__(self, "_object_center", center)
        object.__setattr__(self, "_object_radius", float(np.max(np.linalg.norm(vertices - center, axis=1))))

    def centers(self, q: FloatArray) -> FloatArray:
        """World sphere centres (N, S, 3) for configurations (N, 21)."""
        return sphere_centers_from_frames(self.kin.forward(q), self.spheres)

    def arm_table_free(self, centers: FloatArray) -> BoolArray:
        """(N,) the arm links and the palm clear the table (depends on the arm joints only)."""
        mask = self._arm_sphere & self._table_sphere
        return np.all(centers[:, mask, 2] - self.spheres.radii[mask] > self.table_margin, axis=1)

    def hand_table_free(self, centers: FloatArray) -> BoolArray:
        """(N,) the fingers clear the table."""
        mask = ~self._arm_sphere & self._table_sphere
        return np.all(centers[:, mask, 2] - self.spheres.radii[mask] > self.table_margin, axis=1)

    def object_free(self, centers: FloatArray, object_pose: Pose | None) -> BoolArray:
        """(N,) every sphere clears the object at ``object_pose`` (all True when None)."""
        n = centers.shape[0]
        free = np.ones(n, dtype=bool)
        if object_pose is None:
            return free
        radii = np.broadcast_to(self.spheres.radii, centers.shape[:2])
        reach = radii + self.object_margin
        # Only spheres that can touch the object's bounding sphere need a field lookup.
        center_world = object_pose.transform_points(self._object_center)
        near = np.sum((centers - center_world) ** 2, axis=2) < (reach + self._object_radius) ** 2
        if np.any(near):
            local = object_pose.inverse().transform_points(centers[near])
            bad = self.obj.field.distance(local) <= reach[near]
            rows = np.nonzero(near)[0][bad]
            free[rows] = False
        return free

    def configurations_free(self, q: FloatArray, object_pose: Pose | None) -> BoolArray:
        """(N,) configurations clear of the table and of the object at ``object_pose``."""
        q = self._checked(q)
        c = self.centers(q)
        return self.arm_table_free(c) & self.hand_table_free(c) & self.object_free(c, object_pose)

    def edges_free(self, qa: FloatArray, qb: FloatArray, object_pose: Pose | None, *,
                   resolution: float) -> tuple[BoolArray, BoolArray]:
        """Check straight edges densely.

        Returns:
            free (E,): the whole edge is clear of everything; arm_table (E,): the arm links
            alone clear the table along it (a result that holds whatever the belief or hand).
        """
        qa, qb = self._checked(qa), self._checked(qb)
        if qa.shape[0] == 0:
            return np.zeros(0, bool), np.zeros(0, bool)
        samples, owner = densify(qa, qb, resolution)
        c = self.centers(samples)
        arm = self.arm_table_free(c)
        rest = self.hand_table_free(c) & self.object_free(c, object_pose)
        edges = qa.shape[0]
        arm_ok = np.bincount(owner, weights=~arm, minlength=edges) == 0
        all_ok = np.bincount(owner, weights=~(arm & rest), minlength=edges) == 0
        return all_ok, arm_ok

    def path_free(self, path: FloatArray, object_pose: Pose | None, *, resolution: float) -> bool:
        """A waypoint path (T, 21) is clear along every straight segment."""
        path = self._checked(path)
        if path.shape[0] == 1:
            return bool(self.configurations_free(path, object_pose)[0])
        free, _ = self.edges_free(path[:-1], path[1:], object_pose, resolution=resolution)
        return bool(np.all(free))

    def _checked(self, q: FloatArray) -> FloatArray:
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.kin.model.num_joints or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"configurations must be finite (N, {self.kin.model.num_joints}), got {q.shape}")
        return q


def arm_part(q: FloatArray) -> FloatArray:
    """The 7 arm joints of configurations (..., 21)."""
    return np.asarray(q)[..., :NUM_ARM_JOINTS]
