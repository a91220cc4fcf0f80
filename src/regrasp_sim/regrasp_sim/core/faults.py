"""Faulty touch: false and missed contacts injected into the torque-sensed contact reports.

The sensing pipeline (``contact_sensing``: joint-torque residuals → links in contact) runs
unchanged; its output, the list of flagged links, is then altered per *reading*:

* a **missed contact**: a link that the residuals flag is not reported (for the whole
  reading: the guard does not stop on it, the result does not list it);
* a **false contact**: a link is reported although the residuals do not flag it, from an
  onset time drawn uniformly over the reading's duration to its end (a guarded motion
  stops on it like on a real contact once it has lasted the debounce steps).

A reading is one guarded motion or one closing of the hand (``TouchFaults.begin``); every
sensed link independently is missed with probability ``missed_rate`` and falsely flagged
with probability ``false_rate`` (rates per link and reading, the belief's observation-model
terms ``obs_false_negative`` / ``obs_false_positive``). The draws of a trial come from
``np.random.default_rng([seed, trial_seed])`` and are the same whatever the rates (uniforms
compared with the rates), so the faults at 5 % are a subset of those at 10 % on the same
trial and seed: paired studies compare like with like.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from regrasp_common.core.errors import InvalidInputError
from regrasp_sim.core.contact_sensing import LinkContact


@dataclass(frozen=True, kw_only=True)
class TouchFaultConfig:
    """Rates of the injected faults, per sensed link and reading."""

    false_rate: float = 0.0
    """P(a link not flagged by the residuals is reported in contact) per reading."""
    missed_rate: float = 0.0
    """P(a link flagged by the residuals is not reported) per reading."""
    seed: int = 0
    """Seed of the fault draws (combined with each trial's seed)."""

    def __post_init__(self) -> None:
        for name in ("false_rate", "missed_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise InvalidInputError(f"touch faults: {name} must be in [0, 1], got {value}")
        if self.seed < 0:
            raise InvalidInputError(f"touch faults: seed must be >= 0, got {self.seed}")

    @property
    def enabled(self) -> bool:
        return self.false_rate > 0.0 or self.missed_rate > 0.0


@dataclass(frozen=True)
class ReadingFaults:
    """The faults of one reading."""

    start: float
    """Sim time the reading began [s]."""
    missed: frozenset[str] = frozenset()
    """Links whose real contacts are not reported."""
    false_onsets: tuple[tuple[str, float], ...] = ()
    """(link, onset after ``start`` [s]) of each false contact."""

    def false_links(self, now: float) -> tuple[str, ...]:
        """Links falsely reported at sim time ``now`` [s]."""
        return tuple(link for link, onset in self.false_onsets if now - self.start >= onset - 1e-12)


@dataclass
class FaultCounts:
    """Faults that reached a reported reading (for status and tests)."""

    readings: int = 0
    false_contacts: int = 0
    """False links drawn (whether or not the reading lasted until their onset)."""
    missed_contacts: int = 0
    """Links drawn as missed (whether or not they touched)."""


class TouchFaults:
    """Draws and applies the faults of each reading (see the module docstring)."""

    def __init__(self, config: TouchFaultConfig, links: Sequence[str], *, trial_seed: int = 0) -> None:
        self.config = config
        self.links = tuple(links)
        self.rng = np.random.default_rng([config.seed, int(trial_seed)])
        self.current: ReadingFaults | None = None
        self.counts = FaultCounts()

    def begin(self, start: float, duration: float) -> ReadingFaults:
        """A new reading from sim time ``start`` lasting about ``duration`` [s] (false
        contacts start uniformly in [0, duration]); three uniforms per link are drawn always."""
        u = self.rng.random((3, len(self.links)))
        cfg = self.config
        missed = frozenset(link for link, x in zip(self.links, u[0]) if x < cfg.missed_rate)
        onsets = tuple((link, float(t * max(duration, 0.0)))
                       for link, x, t in zip(self.links, u[1], u[2]) if x < cfg.false_rate)
        self.current = ReadingFaults(start, missed, onsets)
        self.counts.readings += 1
        self.counts.false_contacts += len(onsets)
        self.counts.missed_contacts += len(missed)
        return self.current

    def describe(self) -> str:
        """One status line: the rates and what was drawn so far."""
        cfg, n = self.config, self.counts
        return (f"touch faults: false {cfg.false_rate:.3f}, missed {cfg.missed_rate:.3f} per link and reading "
                f"(seed {cfg.seed}); {n.readings} readings, {n.false_contacts} false and {n.missed_contacts} "
                "missed links drawn")

    def clear(self) -> None:
        """No faults until the next ``begin`` (unguarded motions, set-ups)."""
        self.current = None

    def apply(self, contacts: list[LinkContact], now: float, watched: frozenset[str] | None,
              make_false: Callable[[str], LinkContact]) -> list[LinkContact]:
        """The reported contacts: ``contacts`` (the residuals' links) without the missed ones,
        plus the false ones due by ``now`` on watched links not already flagged."""
        faults = self.current
        if faults is None:
            return contacts
        out = [c for c in contacts if c.link not in faults.missed]
        flagged = {c.link for c in contacts}
        for link in faults.false_links(now):
            if link not in flagged and (watched is None or link in watched):
                out.append(make_false(link))
        return out
