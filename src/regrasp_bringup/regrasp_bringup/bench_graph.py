"""``regrasp bench graph``: the whole graph at rest and at work (issue #12).

Starts every node in its own process with the graph start code (``graph.Graph``), then:

* ``startup_s``: from starting the processes until every node's latched status says it
  is ready (not "starting ...");
* ``startup_cpu_<node>_s``: CPU seconds each node process used until then (imports,
  roadmap, model tables), a figure a shared machine does not inflate;
* ``idle_cpu_core_fraction`` and ``idle_cpu_<node>``: /proc utime+stime of each node
  process over a window (>= 10 s) after start-up settled, as a fraction of one core;
* ``trial_cpu_s`` (and ``trial_cpu_<node>_s``): CPU seconds per trial of the graph's
  processes (less sensitive to a shared machine than the wall time);
* ``trial_wall_s``: the median wall time of 3 runs of one seeded ``regrasp_ig`` trial
  through the orchestrator's ``run_trial`` action (the runner's ``run_one``), and
  ``trial_repeats_identical`` (1 if the 3 records agree on everything but wall times);
* ``idle_cpu_after_trials_core_fraction``: the idle figure again after the trials;
* ``workers_speedup_2``: trials per wall second of ``regrasp experiment --workers 2`` over
  ``--workers 1`` on the same few trials, if the CLI has ``--workers`` (else a note).

The machine may be shared: CPU fractions are per process and include only the graph's
nodes; wall figures are noisy.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from regrasp_common import names

REQUIRED_KEYS: tuple[str, ...] = ("startup_s", "idle_cpu_core_fraction", "trial_wall_s")

_TRIAL_SEED = 2026
_VOLATILE_KEYS = frozenset({"wall_time_s", "plan_time_s", "plan_time_mean_s", "plan_time_max_s", "plan_message",
                            "update_message"})
"""Record fields that hold wall times (also inside messages): left out of the comparison."""


def bench(*, quick: bool) -> tuple[dict[str, float], list[str]]:
    from regrasp_bringup.client import GraphClient
    from regrasp_bringup.graph import ALL_NODES, Graph
    from regrasp_common.ros_env import isolated_domain

    figures: dict[str, float] = {"nproc": float(os.cpu_count() or 0), "quick": float(quick)}
    notes: list[str] = []
    idle_window = 2.0 if quick else 12.0
    settle = 1.0 if quick else 5.0
    repeats = 1 if quick else 3
    # A domain held through domain_coordinator (as the tests do): another graph or test on
    # the machine must not talk to this one.
    with tempfile.TemporaryDirectory(prefix="regrasp_bench_graph_") as tmp, isolated_domain() as domain:
        graph = Graph(list(ALL_NODES), log_dir=Path(tmp) / "logs", domain=domain)
        started = time.perf_counter()
        graph.start()
        try:
            graph.wait_ready(timeout=180.0)
            with GraphClient("regrasp_bench_graph", domain=graph.domain) as client:
                _wait_all_ready(client, [spec.name for spec in graph.nodes], timeout=180.0)
                figures["startup_s"] = time.perf_counter() - started
                for name, seconds in _graph_cpu(graph).items():
                    figures[f"startup_cpu_{name}_s"] = seconds
                time.sleep(settle)
                _idle(graph, idle_window, figures, "idle_cpu")
                figures["idle_window_s"] = idle_window
                cpu_before = _graph_cpu(graph)
                records, walls = _trials(client, repeats)
                cpu_after = _graph_cpu(graph)
                for name in cpu_before:
                    figures[f"trial_cpu_{name}_s"] = (cpu_after[name] - cpu_before[name]) / repeats
                figures["trial_cpu_s"] = sum(figures[f"trial_cpu_{name}_s"] for name in cpu_before)
                figures["trial_wall_s"] = statistics.median(walls)
                figures["trial_wall_max_s"] = max(walls)
                figures["trial_iterations"] = float(records[0].get("iterations", 0))
                figures["trial_success"] = float(bool(records[0].get("success")))
                if len(records) > 1:
                    prints = [_fingerprint(r) for r in records]
                    figures["trial_repeats_identical"] = float(all(p == prints[0] for p in prints))
                    if figures["trial_repeats_identical"] < 1:
                        notes.append("repeats of the same seeded trial differ in: "
                                     + "; ".join(_differences(prints)))
                time.sleep(settle)
                _idle(graph, idle_window, figures, "idle_cpu_after_trials")
            graph.check_alive()
        finally:
            graph.stop()
    _workers_speedup(figures, notes, quick=quick)
    notes.append(f"idle CPU over {idle_window:.0f} s of /proc utime+stime per node process "
                 f"(a shared machine inflates nothing here: it counts only the graph's own CPU time)")
    return figures, notes


def _wait_all_ready(client: Any, nodes: list[str], *, timeout: float) -> None:
    """Until each node's latched status is past "starting" (the planner builds its roadmap first)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from regrasp_common import qos

    for node in nodes:
        client.watch(names.status_topic(node), DiagnosticArray, qos.LATCHED)
    deadline = time.monotonic() + timeout
    waiting = set(nodes)
    while waiting:
        for node in list(waiting):
            if client.count(names.status_topic(node)):
                msg = client.latest(names.status_topic(node), timeout=1.0)
                if msg.status and not msg.status[0].message.startswith("starting"):
                    waiting.discard(node)
        if waiting and time.monotonic() > deadline:
            raise TimeoutError(f"nodes not ready after {timeout:.0f} s: {sorted(waiting)}")
        time.sleep(0.05)


def _cpu_seconds(pid: int) -> float:
    """utime + stime [s] of a process (children excluded) from /proc/<pid>/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _graph_cpu(graph: Any) -> dict[str, float]:
    return {name: _cpu_seconds(proc.pid) for name, proc in graph.processes.items()}


def _idle(graph: Any, window: float, figures: dict[str, float], prefix: str) -> None:
    pids = {name: proc.pid for name, proc in graph.processes.items()}
    before = {name: _cpu_seconds(pid) for name, pid in pids.items()}
    t0 = time.perf_counter()
    time.sleep(window)
    elapsed = time.perf_counter() - t0
    total = 0.0
    for name, pid in pids.items():
        fraction = (_cpu_seconds(pid) - before[name]) / elapsed
        figures[f"{prefix}_{name}"] = fraction
        total += fraction
    figures[f"{prefix}_core_fraction"] = total


def _trials(client: Any, repeats: int) -> tuple[list[dict[str, Any]], list[float]]:
    from regrasp_bringup.core.trials import trial_seed
    from regrasp_bringup.runner import run_one

    records, walls = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        records.append(run_one(client, trial=0, strategy="regrasp_ig", seed=trial_seed(_TRIAL_SEED, 0),
                               max_iterations=10))
        walls.append(time.perf_counter() - t0)
    return records, walls


def _fingerprint(record: dict[str, Any]) -> str:
    def strip(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in _VOLATILE_KEYS}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return json.dumps(strip(record), sort_keys=True, default=str)


def _differences(prints: list[str]) -> list[str]:
    """``key: value per repeat`` of every top-level field that differs (long values cut)."""
    records = [json.loads(p) for p in prints]
    keys = sorted({k for r in records for k in r if any(r.get(k) != records[0].get(k) for r in records)})
    return [f"{k}: " + " | ".join(json.dumps(r.get(k))[:80] for r in records) for k in keys]


def _workers_speedup(figures: dict[str, float], notes: list[str], *, quick: bool) -> None:
    """Throughput of ``regrasp experiment --workers 2`` over ``--workers 1``."""
    help_text = subprocess.run([sys.executable, "-m", "regrasp_bringup.cli", "experiment", "--help"],
                               capture_output=True, text=True).stdout
    if "--workers" not in help_text:
        notes.append("workers_speedup_2 left out: `regrasp experiment` has no --workers option in this tree")
        return
    trials = 2 if quick else 4
    throughput = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix=f"regrasp_bench_workers{workers}_") as out:
            command = [sys.executable, "-m", "regrasp_bringup.cli", "experiment", "--trials", str(trials),
                       "--strategies", "regrasp_ig", "--seed", str(_TRIAL_SEED), "--workers", str(workers),
                       "--out", str(Path(out) / "study")]
            t0 = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if done.returncode != 0:
                notes.append(f"workers_speedup_2 left out: --workers {workers} exited {done.returncode}: "
                             f"{(done.stderr or done.stdout)[-300:]}")
                return
            throughput[workers] = trials / wall
            figures[f"experiment_workers{workers}_wall_s"] = wall
    figures["workers_speedup_2"] = throughput[2] / throughput[1]
    notes.append(f"workers_speedup_2 from {trials} regrasp_ig trials per run, whole command wall time "
                 f"(graph start-up included)")
