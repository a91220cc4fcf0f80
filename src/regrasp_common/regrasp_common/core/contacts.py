"""Tactile observations as values: what the hand felt, and which links were watching."""

from __future__ import annotations

from dataclasses import dataclass

from regrasp_common.core.se3 import FloatArray

SOURCE_UNKNOWN = 0
SOURCE_OBJECT = 1
SOURCE_ENVIRONMENT = 2
"""The table or anything but the object: the one ground-truth bit the robot is allowed."""


@dataclass(frozen=True)
class SensedContact:
    """A link that the joint-torque residuals flag as touching something."""

    link: str
    position: FloatArray
    """Estimated contact point (the link's pad centre) in world [m], shape (3,)."""
    normal: FloatArray
    """Outward pad normal of the link in world (unit), shape (3,)."""
    torque_residual: float
    """[N m]"""
    force_estimate: float
    """[N]"""
    source: int = SOURCE_UNKNOWN


@dataclass(frozen=True)
class TactileObservation:
    """Contacts at one instant plus the links whose guard was active (no-contact evidence)."""

    contacts: tuple[SensedContact, ...]
    observed_links: tuple[str, ...]
    stamp: float = 0.0
    """[s]"""

    @property
    def touched_environment(self) -> bool:
        return any(c.source == SOURCE_ENVIRONMENT for c in self.contacts)
