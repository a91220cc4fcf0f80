"""Independent check of planned paths with pybullet (tests and the benchmark, never the planner).

A headless pybullet world with the robot URDF, a table box whose top is z = 0 (as the
sim's) and the object's collision mesh at a given pose; ``path_clearance`` densifies a
waypoint path and returns the smallest distance pybullet's ``getClosestPoints`` finds
between the robot (links above ``lbr_iiwa_link_1``) and the table / the object.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pybullet as p

from regrasp_common.core.object_model import ObjectModel
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.se3 import FloatArray, Pose

TABLE_CENTER_XY = (0.35, 0.0)
TABLE_SIZE = (1.5, 1.6, 0.05)
_EXEMPT = ("lbr_iiwa_link_0", "lbr_iiwa_link_1")


class PybulletVerifier:
    """Owns one DIRECT client; close() when done."""

    def __init__(self, model: RobotModel, obj: ObjectModel) -> None:
        self.model = model
        self.client = p.connect(p.DIRECT)
        self._dir = tempfile.TemporaryDirectory()
        path = model.write_urdf(Path(self._dir.name) / "robot.urdf")
        self.robot = p.loadURDF(str(path), useFixedBase=True, physicsClientId=self.client)
        half = [s / 2 for s in TABLE_SIZE]
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        self.table = p.createMultiBody(0, shape, -1, [TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], -half[2]],
                                       physicsClientId=self.client)
        mesh = p.createCollisionShape(p.GEOM_MESH, fileName=str(obj.collision_mesh_path), physicsClientId=self.client)
        self.object = p.createMultiBody(0, mesh, -1, [0, 0, -5], physicsClientId=self.client)
        self.joint_index: list[int] = []
        self.links: list[int] = []
        names = {}
        for j in range(p.getNumJoints(self.robot, physicsClientId=self.client)):
            info = p.getJointInfo(self.robot, j, physicsClientId=self.client)
            names[info[1].decode()] = j
            if info[12].decode() not in _EXEMPT:
                self.links.append(j)
        self.joint_index = [names[n] for n in model.joint_names]

    def place_object(self, pose: Pose) -> None:
        p.resetBasePositionAndOrientation(self.object, pose.position.tolist(), pose.quaternion.tolist(),
                                          physicsClientId=self.client)

    def clearance(self, q: FloatArray, distance: float = 0.05) -> tuple[float, float]:
        """(table, object) smallest distances [m] at one configuration (capped at ``distance``)."""
        for index, value in zip(self.joint_index, q):
            p.resetJointState(self.robot, index, float(value), physicsClientId=self.client)
        out = []
        for body in (self.table, self.object):
            best = distance
            for link in self.links:
                points = p.getClosestPoints(self.robot, body, distance, linkIndexA=link, physicsClientId=self.client)
                if points:
                    best = min(best, min(pt[8] for pt in points))
            out.append(best)
        return out[0], out[1]

    def path_clearance(self, path: FloatArray, object_pose: Pose, *, step: float = 0.02) -> tuple[float, float]:
        """Smallest (table, object) distances [m] along a waypoint path (T, 21) densified at ``step`` [rad]."""
        self.place_object(object_pose)
        path = np.asarray(path, dtype=np.float64)
        points = [path[0]]
        for a, b in zip(path[:-1], path[1:]):
            n = max(1, int(np.ceil(np.max(np.abs(b - a)) / step)))
            points.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
        table, obj = np.inf, np.inf
        for q in points:
            t, o = self.clearance(q)
            table, obj = min(table, t), min(obj, o)
        return float(table), float(obj)

    def close(self) -> None:
        p.disconnect(self.client)
        self._dir.cleanup()
