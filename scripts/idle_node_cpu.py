"""CPU a single regrasp node costs while idle: ``python scripts/idle_node_cpu.py MODULE``.

Starts ``python -m MODULE`` alone in a ROS domain of its own (loopback only), waits for it
to settle, then reads its CPU time from ``/proc/<pid>/stat`` over a window. Prints the
percentage of one core. CPU time, not wall time, so a loaded machine skews it little.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import domain_coordinator


def _cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("module", help="e.g. regrasp_bringup.orchestrator_node")
    parser.add_argument("--warmup", type=float, default=15.0, help="settle time before measuring [s]")
    parser.add_argument("--window", type=float, default=20.0, help="measured window [s]")
    args = parser.parse_args()
    with domain_coordinator.domain_id() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        node = subprocess.Popen([sys.executable, "-m", args.module, "--ros-args", "-p", "use_sim_time:=true"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            time.sleep(args.warmup)
            cpu0, wall0 = _cpu_seconds(node.pid), time.monotonic()
            time.sleep(args.window)
            cpu1, wall1 = _cpu_seconds(node.pid), time.monotonic()
        finally:
            node.terminate()
            node.wait(timeout=10.0)
    print(f"{args.module} idle: {100.0 * (cpu1 - cpu0) / (wall1 - wall0):.2f} % of one core "
          f"({cpu1 - cpu0:.2f} CPU s in {wall1 - wall0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
