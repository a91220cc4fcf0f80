"""The perception benchmark runs in quick mode and writes every required figure."""

from __future__ import annotations

import math

from regrasp_perception import bench


def test_quick_bench_has_every_required_key() -> None:
    figures, notes = bench.bench(quick=True)
    missing = [k for k in bench.REQUIRED_KEYS if not (k in figures and math.isfinite(figures[k]) and figures[k] > 0)]
    assert missing == []
    assert all(math.isfinite(v) for v in figures.values())
    assert figures["quick"] == 1.0 and notes
