"""Faulty touch: false and missed contacts injected into the torque-sensed contact reports.

The sensing pipeline (``contact_sensing``: joint-torque residuals → links in contact) runs
unchanged; its output, the list of flagged links, is then altered per *reading*:

* a **missed contact**: a link that the residuals flag is not reported (for the whole
  reading: the guard does not stop on it, the result does not list it);
* a **false contact** (persistent): a link is reported although the residuals do not flag
  it, from an onset time drawn uniformly over the reading's duration to its end (a guarded
  motion stops on it like on a real contact once it has lasted the guard's debounce);
* a **spike** (transient false contact): a link is reported from an onset to onset +
  ``spike_duration``; onsets come at ``spike_rate`` per link and second of the reading. A
  spike shorter than the guard's debounce never stops a motion.

A reading is one guarded motion or one closing of the hand (``TouchFaults.begin``); a
resumed approach (``ExecuteTrajectory.resume_reading``) continues the reading it resumes,
with no new draw. Every sensed link independently is missed with probability
``missed_rate`` and falsely flagged with probability ``false_rate`` (rates per link and
reading, the belief's observation-model terms ``obs_false_negative`` /
``obs_false_positive``).

Draws. The persistent faults of a trial come from ``np.random.default_rng([seed,
trial_seed])``, three uniforms per link and reading whatever the rates. The spikes of a
reading come from a stream of their own, ``np.random.default_rng([seed, trial_seed,
SPIKE_STREAM, reading index])``: one uniform per link and time bin of ``spike_bin``, a
spike starting in the bin where it is below ``spike_rate · spike_bin``, the bins drawn in
order as the reading goes on. So a trial's faults are reproducible, and on the same trial
and seed the faults at a lower rate are a subset of those at a higher one (the same
uniforms, thresholded): paired studies compare like with like. The spike stream leaves
the persistent draws as they were before spikes existed.

Closings: the contacts of a closing are read once, at its end; spikes are drawn over a
reading's motion time, which for a closing's read is nil, so a closing sees no spike.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from regrasp_common.core.errors import InvalidInputError
from regrasp_sim.core.contact_sensing import LinkContact

SPIKE_STREAM = 1
"""Third entry of the spike generator's seed sequence: a stream apart from the persistent draws."""

SPIKE_BIN = 1.0 / 240.0
"""[s] Default width of the bins spike onsets are drawn in: the sim's physics step."""

_SPIKE_CHUNK = 256
"""Bins drawn at a time (the stream is sequential: chunks give the same uniforms as one draw)."""

_TIME_EPS = 1e-9
"""[s] Rounding slack when comparing sim times with onsets."""


@dataclass(frozen=True, kw_only=True)
class TouchFaultConfig:
    """Rates of the injected faults, per sensed link."""

    false_rate: float = 0.0
    """P(a link not flagged by the residuals is reported in contact) per reading (persistent)."""
    missed_rate: float = 0.0
    """P(a link flagged by the residuals is not reported) per reading."""
    seed: int = 0
    """Seed of the fault draws (combined with each trial's seed)."""
    spike_rate: float = 0.0
    """Spike onsets per sensed link and second of a guarded motion [1/s]."""
    spike_duration: float = 0.02
    """How long a spike reports its link in contact [s]: 0.02 is five physics steps, longer than
    the guard's default debounce (two), so a spike stops a guarded motion unless the debounce is
    raised above it."""
    spike_bin: float = SPIKE_BIN
    """Width of the time bins spike onsets are drawn in [s]; ``spike_rate · spike_bin`` ≤ 1."""

    def __post_init__(self) -> None:
        for name in ("false_rate", "missed_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise InvalidInputError(f"touch faults: {name} must be in [0, 1], got {value}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InvalidInputError(f"touch faults: seed must be an integer >= 0, got {self.seed!r}")
        if not (math.isfinite(self.spike_bin) and self.spike_bin > 0.0):
            raise InvalidInputError(f"touch faults: spike_bin must be > 0 [s], got {self.spike_bin}")
        highest = 1.0 / self.spike_bin
        if not (math.isfinite(self.spike_rate) and 0.0 <= self.spike_rate <= highest):
            raise InvalidInputError(f"touch faults: spike_rate must be in [0, {highest:.0f}] per link and second, "
                                    f"got {self.spike_rate}")
        if not (math.isfinite(self.spike_duration) and self.spike_duration >= 0.0):
            raise InvalidInputError(f"touch faults: spike_duration must be >= 0 [s], got {self.spike_duration}")

    @property
    def enabled(self) -> bool:
        return self.false_rate > 0.0 or self.missed_rate > 0.0 or self.spike_rate > 0.0


@dataclass
class FaultCounts:
    """Faults that reached a reported reading (for status and tests)."""

    readings: int = 0
    false_contacts: int = 0
    """Persistent false links drawn (whether or not the reading lasted until their onset)."""
    missed_contacts: int = 0
    """Links drawn as missed (whether or not they touched)."""
    spikes: int = 0
    """Spike onsets drawn (within the time the readings ran, to the next bin chunk)."""


class SpikeTrain:
    """The spikes of one reading: drawn bin by bin, in order, as far as the reading goes."""

    def __init__(self, rng: np.random.Generator, links: tuple[str, ...], config: TouchFaultConfig,
                 counts: FaultCounts | None = None) -> None:
        self._rng = rng
        self._counts = counts
        self._links = links
        self._bin = config.spike_bin
        self._threshold = config.spike_rate * config.spike_bin
        self._duration = config.spike_duration
        self._bins = 0
        self._link_of: list[int] = []
        self._onset: list[float] = []

    @property
    def onsets(self) -> tuple[tuple[str, float], ...]:
        """(link, onset after the reading's start [s]) of every spike drawn so far."""
        return tuple((self._links[j], t) for j, t in zip(self._link_of, self._onset))

    def draw_until(self, elapsed: float) -> int:
        """Draw the bins up to ``elapsed`` [s after the reading's start]; returns the new spikes."""
        needed = int(math.floor(max(elapsed, 0.0) / self._bin + _TIME_EPS)) + 1
        if needed <= self._bins:
            return 0
        rows = _SPIKE_CHUNK * math.ceil((needed - self._bins) / _SPIKE_CHUNK)
        u = self._rng.random((rows, len(self._links)))
        hit_rows, hit_links = np.nonzero(u < self._threshold)
        for row, link in zip(hit_rows.tolist(), hit_links.tolist()):
            self._link_of.append(link)
            self._onset.append((self._bins + row) * self._bin)
        self._bins += rows
        if self._counts is not None:
            self._counts.spikes += int(hit_rows.size)
        return int(hit_rows.size)

    def active(self, elapsed: float) -> tuple[str, ...]:
        """Links a spike reports at ``elapsed`` [s after the reading's start]."""
        self.draw_until(elapsed)
        out = dict.fromkeys(self._links[j] for j, t in zip(self._link_of, self._onset)
                            if t - _TIME_EPS <= elapsed <= t + self._duration + _TIME_EPS)
        return tuple(out)


@dataclass(frozen=True)
class ReadingFaults:
    """The faults of one reading."""

    start: float
    """Sim time the reading began [s]."""
    missed: frozenset[str] = frozenset()
    """Links whose real contacts are not reported."""
    false_onsets: tuple[tuple[str, float], ...] = ()
    """(link, onset after ``start`` [s]) of each persistent false contact."""
    spikes: SpikeTrain | None = field(default=None, compare=False)
    """The reading's spikes (None: no spike rate)."""

    def false_links(self, now: float) -> tuple[str, ...]:
        """Links falsely reported at sim time ``now`` [s]: persistent ones, then spikes."""
        elapsed = now - self.start
        links = [link for link, onset in self.false_onsets if elapsed >= onset - 1e-12]
        if self.spikes is not None:
            links += [link for link in self.spikes.active(elapsed) if link not in links]
        return tuple(links)


class TouchFaults:
    """Draws and applies the faults of each reading (see the module docstring)."""

    def __init__(self, config: TouchFaultConfig, links: Sequence[str], *, trial_seed: int = 0) -> None:
        self.config = config
        self.links = tuple(links)
        self.trial_seed = int(trial_seed)
        self.rng = np.random.default_rng([config.seed, self.trial_seed])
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
        spikes = None
        if cfg.spike_rate > 0.0:
            stream = np.random.default_rng([cfg.seed, self.trial_seed, SPIKE_STREAM, self.counts.readings])
            spikes = SpikeTrain(stream, self.links, cfg, self.counts)
        self.current = ReadingFaults(start, missed, onsets, spikes)
        self.counts.readings += 1
        self.counts.false_contacts += len(onsets)
        self.counts.missed_contacts += len(missed)
        return self.current

    def describe(self) -> str:
        """One status line: the rates and what was drawn so far."""
        cfg, n = self.config, self.counts
        return (f"touch faults: false {cfg.false_rate:.3f}, missed {cfg.missed_rate:.3f} per link and reading, "
                f"spikes {cfg.spike_rate:.3f} per link and second lasting {cfg.spike_duration:.3f} s "
                f"(seed {cfg.seed}); {n.readings} readings, {n.false_contacts} false and {n.missed_contacts} "
                f"missed links, {n.spikes} spikes drawn")

    def clear(self) -> None:
        """No faults until the next ``begin`` (unguarded motions, set-ups)."""
        self.current = None

    def apply(self, contacts: list[LinkContact], now: float, watched: frozenset[str] | None,
              make_false: Callable[[str], LinkContact]) -> list[LinkContact]:
        """The reported contacts: ``contacts`` (the residuals' links) without the missed ones,
        plus the false ones (persistent or spikes) due at ``now`` on watched links not already
        flagged."""
        faults = self.current
        if faults is None:
            return contacts
        out = [c for c in contacts if c.link not in faults.missed]
        flagged = {c.link for c in contacts}
        for link in faults.false_links(now):
            if link not in flagged and (watched is None or link in watched):
                out.append(make_false(link))
        return out
