"""System tests of ``regrasp experiment --workers 2``: two whole graphs, one store, a node killed mid-study."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

COMMAND = [sys.executable, "-m", "regrasp_bringup.cli", "experiment", "--strategies", "single", "--seed", "5",
           "--max-iterations", "1", "--workers", "2"]


def _rows(out: Path) -> list[dict[str, str]]:
    path = out / "trials.csv"
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines() if line.strip()]


def _proc(pid: int) -> tuple[int, bytes, list[bytes]]:
    """(parent pid, command line, environment) of a process."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    ppid = int(stat.rsplit(")", 1)[1].split()[1])
    return ppid, Path(f"/proc/{pid}/cmdline").read_bytes(), Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")


def _node_processes(*, domains: set[int] | None = None, ancestor: int | None = None) -> dict[int, bytes]:
    """Node processes (``--ros-args``) on ``domains`` or under process ``ancestor``: pid -> cmdline."""
    table: dict[int, tuple[int, bytes, list[bytes]]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                table[int(entry.name)] = _proc(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    found = {}
    for pid, (ppid, cmdline, environ) in table.items():
        if b"--ros-args" not in cmdline:
            continue
        if domains is not None and not any(f"ROS_DOMAIN_ID={d}".encode() in environ for d in domains):
            continue
        if ancestor is not None:
            chain, parent = set(), ppid
            while parent in table and parent not in chain:
                chain.add(parent)
                parent = table[parent][0]
            if ancestor not in chain:
                continue
        found[pid] = cmdline
    return found


def _worker_domains(output: str) -> set[int]:
    return {int(d) for d in re.findall(r"worker \d+ up \(ROS_DOMAIN_ID=(\d+)", output)}


def _assert_each_trial_once(out: Path, trials: int) -> None:
    rows = _rows(out)
    assert sorted((int(r["trial"]), r["strategy"]) for r in rows) == [(t, "single") for t in range(trials)]
    assert sorted((r["trial"], r["strategy"]) for r in _records(out)) == [(t, "single") for t in range(trials)]
    assert all(not r["failure_reason"].startswith("worker_died") for r in rows), rows


def _no_nodes_left(domains: set[int]) -> None:
    deadline = time.monotonic() + 30.0
    while _node_processes(domains=domains) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not _node_processes(domains=domains), "node processes outlived the study"


def test_two_workers_store_each_trial_exactly_once(tmp_path: Path) -> None:
    out = tmp_path / "study"
    done = subprocess.run(COMMAND + ["--trials", "2", "--out", str(out)], capture_output=True, text=True,
                          timeout=900.0, env=dict(os.environ))
    output = done.stdout + done.stderr
    assert done.returncode == 0, output[-4000:]
    domains = _worker_domains(output)
    assert len(domains) == 2, output[-4000:]  # two graphs, each on its own domain
    _assert_each_trial_once(out, 2)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["workers"] == 2 and meta["shard"] is None and (out / "report.md").exists()
    assert {p.name for p in (out / "logs").iterdir()} >= {"worker0", "worker1", "worker0.log", "worker1.log"}
    _no_nodes_left(domains)


def test_a_graph_killed_mid_study_loses_no_trial_and_duplicates_none(tmp_path: Path) -> None:
    out = tmp_path / "study"
    # 5 trials: single attempts now often succeed in ~6 s, so both workers may finish their
    # first trial together; with 3 trials one of them could then be idle when its sim dies.
    runner = subprocess.Popen(COMMAND + ["--trials", "5", "--out", str(out)], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
    try:
        deadline = time.monotonic() + 600.0
        while not _rows(out) and runner.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)
        assert _rows(out) and runner.poll() is None, "no trial stored in time"
        # Both workers have a trial now (each finisher took the next one): kill one graph's sim.
        sims = [pid for pid, cmd in _node_processes(ancestor=runner.pid).items() if b"regrasp_sim.node" in cmd]
        assert len(sims) == 2, sims
        os.kill(sims[0], signal.SIGKILL)
        output, _ = runner.communicate(timeout=900.0)
    finally:
        if runner.poll() is None:
            runner.kill()
    assert runner.returncode == 0, output[-4000:]
    # The worker restarts its sim (and orchestrator) and records the trial in flight as failed
    # (node_died:sim, tests/test_node_kills.py); the study goes on on the same worker.
    died = [r for r in _rows(out) if r["failure_reason"] == "node_died:sim"]
    assert len(died) == 1 and died[0]["success"] in ("False", "false", "0"), _rows(out)
    print(re.findall(r"\[experiment\] worker .*", output))
    _assert_each_trial_once(out, 5)
    _no_nodes_left(_worker_domains(output))
