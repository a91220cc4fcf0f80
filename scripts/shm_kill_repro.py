"""Reproduce Fast DDS 2.14's shared-memory deafness: a process killed with SIGKILL can leave a
*live* peer's shared-memory port unusable, and that peer then hears nobody, for good.

Three processes on a domain of their own (loopback only, as every regrasp process):
a long-lived subscriber, a steady publisher (10 Hz), and a victim publisher that publishes
small messages in a tight loop and is killed with SIGKILL and started again, up to
``--kills`` times. After each kill the subscriber must hear both publishers again within
a few seconds; if it stops hearing *both* (the steady one was never touched), it is deaf.
The script then starts a fresh subscriber beside the deaf one (does a new participant
hear?), and finally all-new processes on the same domain (are the same ports usable?).

Why it matters: regrasp's worker revives a graph after a node dies (docs/reliability.md,
"A killed node can deafen its peers"). It happened in CI (5c62941: the test's long-lived
client never heard the revived orchestrator, while a fresh participant did); here one
run went deaf after 26 kills, others not in 150 or 400. Not a test: it is random and
slow, and the bug is upstream's.

    .venv/bin/python scripts/shm_kill_repro.py --kills 300
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import subprocess
import sys
import time

from regrasp_common.ros_env import DOMAIN_VAR, ensure_loopback, pick_free_domain

PUBLISHER = r"""
import sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8MultiArray
from regrasp_common.ros_env import ensure_loopback
ensure_loopback()
rclpy.init()
node = rclpy.create_node(sys.argv[1])
publisher = node.create_publisher(UInt8MultiArray, sys.argv[1], QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
message = UInt8MultiArray(data=bytes(int(sys.argv[2])))
while rclpy.ok():
    publisher.publish(message)
    rclpy.spin_once(node, timeout_sec=float(sys.argv[3]))
"""

SUBSCRIBER = r"""
import json, sys, threading, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8MultiArray
from regrasp_common.ros_env import ensure_loopback
ensure_loopback()
rclpy.init()
node = rclpy.create_node(sys.argv[1])
last = {}
for topic in ("steady", "victim"):
    node.create_subscription(UInt8MultiArray, topic, lambda _m, t=topic: last.__setitem__(t, time.monotonic()),
                             QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
def report():  # every 0.3 s: how long ago each topic was last heard
    while True:
        time.sleep(0.3)
        now = time.monotonic()
        print(json.dumps({t: now - last.get(t, -1e9) for t in ("steady", "victim")}), flush=True)
threading.Thread(target=report, daemon=True).start()
rclpy.spin(node)
"""

FRESH_S = 1.0
"""[s] a topic heard within this is heard."""


def _start(env: dict[str, str], *args: str, out: bool = False) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", *args], env=env, text=True, bufsize=1,
                            stdout=subprocess.PIPE if out else subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _ages(subscriber: subprocess.Popen[str], wait: float) -> dict[str, float]:
    """The subscriber's last report within ``wait`` seconds ({} if it said nothing)."""
    assert subscriber.stdout is not None
    deadline, line = time.monotonic() + wait, ""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([subscriber.stdout], [], [], 0.2)
        if ready:
            line = subscriber.stdout.readline().strip() or line
    return json.loads(line) if line else {}


def _hears(ages: dict[str, float], *topics: str) -> bool:
    return all(ages.get(t, 1e9) < FRESH_S for t in topics)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0, help="seeds the pauses between kills")
    args = parser.parse_args(argv)
    env = dict(os.environ)
    ensure_loopback(env)
    env[DOMAIN_VAR] = str(pick_free_domain())
    rng = random.Random(args.seed)
    subscriber = _start(env, SUBSCRIBER, "listener", out=True)
    steady = _start(env, PUBLISHER, "steady", "10", "0.1")
    victim = _start(env, PUBLISHER, "victim", "100", "0.001")
    everyone = [subscriber, steady, victim]
    result: dict[str, object] = {"domain": int(env[DOMAIN_VAR]), "kills": 0, "deaf_after_kill": None}
    try:
        if not _hears(_ages(subscriber, 5.0), "steady", "victim"):
            print("the subscriber never heard both publishers: nothing to reproduce", file=sys.stderr)
            return 2
        for kill in range(1, args.kills + 1):
            time.sleep(rng.uniform(0.2, 0.5))
            victim.kill()
            victim.wait()
            victim = _start(env, PUBLISHER, "victim", "100", "0.001")
            everyone.append(victim)
            result["kills"] = kill
            ages = _ages(subscriber, 1.5)
            if not _hears(ages, "steady", "victim"):
                ages = _ages(subscriber, 3.0)  # a slow restart is not deafness
            if not _hears(ages, "steady") and not _hears(ages, "victim") and subscriber.poll() is None:
                result["deaf_after_kill"] = kill
                break
        if result["deaf_after_kill"] is not None:
            fresh = _start(env, SUBSCRIBER, "fresh_listener", out=True)
            everyone.append(fresh)
            result["fresh_subscriber_hears"] = _hears(_ages(fresh, 5.0), "steady", "victim")
            result["deaf_subscriber_hears"] = _hears(_ages(subscriber, 1.0), "steady", "victim")
            for process in everyone:
                process.kill()
                process.wait()
            subscriber = _start(env, SUBSCRIBER, "listener", out=True)
            everyone += [subscriber, _start(env, PUBLISHER, "steady", "10", "0.1"),
                         _start(env, PUBLISHER, "victim", "100", "0.001")]
            result["all_new_processes_hear"] = _hears(_ages(subscriber, 6.0), "steady", "victim")
    finally:
        for process in everyone:
            process.kill()
            process.wait()
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
