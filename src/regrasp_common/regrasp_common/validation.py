"""Checks shared by every node's validation module: headers and stamps of received messages.

Each package's ``validation`` module holds the checks of everything its node receives
(topics, service requests, action goals); they return core values or raise
InvalidInputError naming the field at fault, which the node reports on its status topic
(one log line) before serving on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from regrasp_common.core.errors import InvalidInputError

MAX_ARRAY = 100_000
"""Longest array any regrasp message may carry (a 640x480 cloud is one array of bytes and
checked on its own; weights, contacts and points stay far below this)."""
MAX_POSES = 10_000
"""Most poses a PoseArray may carry (particles are 1000, fits 50, hypotheses 5)."""


def stamp_seconds(stamp: Any, what: str) -> float:
    """A builtin_interfaces/Time as seconds; raises for a negative time or nanosec >= 1e9."""
    if stamp.sec < 0 or not 0 <= stamp.nanosec < 1_000_000_000:
        raise InvalidInputError(f"{what}: invalid stamp (sec {stamp.sec}, nanosec {stamp.nanosec})")
    return stamp.sec + stamp.nanosec * 1e-9


def checked_header(header: Any, what: str, frames: Sequence[str]) -> float:
    """The header's stamp [s]; raises unless its frame_id is one of ``frames`` ("" = unset)."""
    if header.frame_id not in frames:
        raise InvalidInputError(f"{what}: frame_id {header.frame_id!r}, expected one of {list(frames)}")
    return stamp_seconds(header.stamp, what)


def checked_length(values: Sequence[Any], what: str, *, expected: int | None = None, minimum: int = 0,
                   maximum: int = MAX_ARRAY) -> int:
    """len(values), refusing more than ``maximum``, a mismatch with ``expected`` or fewer than ``minimum``."""
    n = len(values)
    if n > maximum:
        raise InvalidInputError(f"{what}: {n} entries (at most {maximum})")
    if expected is not None and n != expected:
        raise InvalidInputError(f"{what}: {n} entries, expected {expected}")
    if n < minimum:
        raise InvalidInputError(f"{what}: {n} entries, at least {minimum} needed")
    return n


def finite_in(value: float, what: str, low: float, high: float) -> float:
    """``value`` as a float, refusing NaN/inf and anything outside [low, high]."""
    value = float(value)
    if not (math.isfinite(value) and low <= value <= high):
        raise InvalidInputError(f"{what} {value} is outside [{low}, {high}]")
    return value
