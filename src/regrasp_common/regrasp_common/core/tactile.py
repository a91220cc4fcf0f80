"""Where each torque-sensed hand link touches, and the paper's tactile observation model.

Shared by the simulator (to localise a detected contact), the belief (likelihood of a
reading given a pose hypothesis) and the planner (expected readings h(x, p) for the
information-gain cost), so the three agree on one geometry and one model.

Pads: every hand link (a phalanx, carried by one torque-sensed joint) has an inner pad
at 60 % of its length on the side the finger closes towards. Its normal points out of
the pad (into the grasp), the direction the pad pushes.

The observation model itself (parameters, probes, per-link evaluation) lives in
``regrasp_common.core.observation``; ``ObservationModel`` is re-exported here for old imports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.observation import ObservationModel
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.se3 import FloatArray

__all__ = ["HandPads", "ObservationModel", "build_hand_pads", "pad_poses", "pads_from_frames"]

PAD_FRACTION = 0.6
"""Pad centre along the phalanx, as a fraction of its length from the joint."""


@dataclass(frozen=True)
class HandPads:
    """Pad centre and outward normal of each torque-sensed link, in that link's frame."""

    links: tuple[str, ...]
    """Link names (``model.hand_links`` order unless chosen otherwise)."""
    offsets: FloatArray
    """(L, 3) pad centres in the link frames [m]."""
    normals: FloatArray
    """(L, 3) unit outward pad normals in the link frames."""
    levers: FloatArray
    """(L,) distance from the joint axis origin to the pad centre [m] (force = torque / lever)."""

    def index(self, link: str) -> int:
        try:
            return self.links.index(link)
        except ValueError as exc:
            raise InvalidInputError(f"{link!r} is not a torque-sensed hand link; known: {self.links}") from exc

    def subset(self, links: tuple[str, ...] | list[str]) -> HandPads:
        """The pads of ``links`` (each must be known), in that order."""
        rows = [self.index(link) for link in links]
        return HandPads(tuple(links), self.offsets[rows], self.normals[rows], self.levers[rows])


def build_hand_pads(model: RobotModel) -> HandPads:
    """Pads of every link in ``model.hand_links``."""
    hand = model.hand
    offsets, normals, levers = [], [], []
    for link in model.hand_links:
        spec = model.movable_joints[model.index_of(model.joint_of_link(link))]
        # Fingers turn about -y and close towards -x of their frame; the thumb the opposite.
        inward = np.array([-1.0, 0.0, 0.0]) if spec.axis[1] < 0 else np.array([1.0, 0.0, 0.0])
        offset = np.array([0.0, 0.0, PAD_FRACTION * model.phalanx_length(link)]) + inward * hand.phalanx_radius
        offsets.append(offset)
        normals.append(inward)
        levers.append(float(np.linalg.norm(offset)))
    return HandPads(tuple(model.hand_links), np.array(offsets), np.array(normals), np.array(levers))


def pads_from_frames(frames: ArrayLike, pads: HandPads) -> tuple[FloatArray, FloatArray]:
    """Pad centres and normals in world from the pads' link frames.

    Args:
        frames: (..., L, 4, 4) world transforms of ``pads.links``.

    Returns:
        positions (..., L, 3) [m] and unit normals (..., L, 3).
    """
    frames = np.asarray(frames, dtype=np.float64)
    if frames.shape[-3:] != (len(pads.links), 4, 4):
        raise InvalidInputError(f"need frames (..., {len(pads.links)}, 4, 4), got {frames.shape}")
    rotation = frames[..., :3, :3]
    positions = np.einsum("...ij,...j->...i", rotation, pads.offsets) + frames[..., :3, 3]
    normals = np.einsum("...ij,...j->...i", rotation, pads.normals)
    return positions, normals


def pad_poses(kin: Kinematics, q: ArrayLike, pads: HandPads) -> tuple[FloatArray, FloatArray]:
    """Pad centres (N, L, 3) and normals (N, L, 3) in world for configurations q (N, 21)."""
    return pads_from_frames(kin.link_poses(q, pads.links), pads)
