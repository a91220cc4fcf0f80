"""Where each torque-sensed hand link touches, and the paper's tactile observation model.

Shared by the simulator (to localise a detected contact), the belief (likelihood of a
reading given a pose hypothesis) and the planner (expected readings h(x, p) for the
information-gain cost), so the three agree on one geometry and one model.

Pads: every hand link (a phalanx, carried by one torque-sensed joint) has an inner pad
at 60 % of its length on the side the finger closes towards. Its normal points out of
the pad (into the grasp), the direction the pad pushes.

Observation model (Zito et al. 2013, eq. for h): for a link at signed distance ``d``
from the object surface, ``p(contact) = η·exp(−λ·d)`` when ``d ≤ d_max`` and the pad
normal opposes the surface normal, else 0; a floor keeps one reading from zeroing a
hypothesis (sensor noise, model error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.se3 import FloatArray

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


@dataclass(frozen=True, kw_only=True)
class ObservationModel:
    """Parameters of p(y = 1 | x, p) for one link (see the module docstring).

    Defaults (the paper gives none; docs/belief.md has the measurements): our distances
    are pad-to-surface (capsule phalanges of 9 mm radius), millimetres at a contact, so
    the decay is set on that scale (λ = 200/m) instead of the authors' 1/m over 0.1 m,
    which is nearly flat over a hand's width and would make every reading uninformative.
    """

    eta: float = 1.0
    """Peak contact probability at the surface, in (0, 1]. 1: a torque guard fires on
    every firm touch (0.9 measured no better in the belief's seeded cases)."""
    lam: float = 200.0
    """Decay rate with distance [1/m]. 200/m: a link 5 mm off reads contact with p ≈ 0.37·η,
    1 cm off 0.14·η (100/m and 50/m shrank the belief's error less; docs/belief.md)."""
    d_max: float = 0.04
    """Distance beyond which a contact is impossible [m] (η·exp(−λ·d_max) ≈ 3e-4, below the
    floor: the cut-off is continuous); well inside the fields' 0.12 m padding."""
    floor: float = 1e-3
    """Lower bound on p(y = 1) and on p(y = 0), so no single reading zeroes a hypothesis
    (one contradicted reading costs log(1e-3) ≈ −6.9)."""
    normal_tolerance: float = 0.0
    """The pad normal must satisfy dot(pad normal, surface normal) < tolerance to count as
    opposing; any value above 1 disables the test (the belief does: unsigned torque
    residuals also report contacts on a phalanx's back or tip)."""

    def __post_init__(self) -> None:
        if not (0.0 < self.eta <= 1.0 and self.lam >= 0.0 and self.d_max > 0.0 and 0.0 <= self.floor < 0.5):
            raise InvalidInputError(
                f"need 0 < eta <= 1, lam >= 0, d_max > 0, 0 <= floor < 0.5; got {self}")

    def expected_contact(self, distances: ArrayLike, surface_normals: ArrayLike,
                         pad_normals: ArrayLike) -> FloatArray:
        """The paper's h: η·exp(−λ·d) where 0 ≤ d ≤ d_max and the normals oppose, else 0.

        Penetrating pads (d < 0) count as touching (d clipped to 0). Shapes broadcast:
        distances (...), normals (..., 3).
        """
        d = np.asarray(distances, dtype=np.float64)
        opposing = np.einsum("...i,...i->...", np.asarray(pad_normals, dtype=np.float64),
                             np.asarray(surface_normals, dtype=np.float64)) < self.normal_tolerance
        value = self.eta * np.exp(-self.lam * np.maximum(d, 0.0))
        return np.where((d <= self.d_max) & opposing, value, 0.0)

    def contact_probability(self, distances: ArrayLike, surface_normals: ArrayLike,
                            pad_normals: ArrayLike) -> FloatArray:
        """p(y = 1), the expected contact clipped to [floor, 1 − floor]."""
        h = self.expected_contact(distances, surface_normals, pad_normals)
        return np.clip(h, self.floor, 1.0 - self.floor)

    def log_likelihood(self, contact: ArrayLike, distances: ArrayLike, surface_normals: ArrayLike,
                       pad_normals: ArrayLike) -> FloatArray:
        """log p(y | x, p) per link: ``contact`` (bool, broadcastable to distances) is y."""
        p_contact = self.contact_probability(distances, surface_normals, pad_normals)
        return np.where(np.asarray(contact, dtype=bool), np.log(p_contact), np.log1p(-p_contact))
