"""Contacts from joint-torque residuals: which hand links touch something.

The residual of a joint is ``|tau_measured - tau_model(q, qd, qdd)|``: the motor torque
pybullet applied under position control minus the torque the rigid-body model needs for
the measured motion (inverse dynamics, no contact). A contact force on a phalanx loads
its own joint and every joint proximal to it, so the contact is put on the *most distal*
joint of the finger whose residual exceeds its threshold. Two simultaneous contacts on
one finger are reported as the distal one (documented limitation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
