"""Keep DDS on loopback: every regrasp entry point calls ``ensure_loopback()`` first.

Fast DDS's default discovery multicasts out of the machine's real interfaces. With
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` it stays on loopback. The variable is read
when the rmw initialises, so it must be in ``os.environ`` before ``rclpy.init()``.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import os
import random
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

DISCOVERY_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DOMAIN_VAR = "ROS_DOMAIN_ID"
PROFILES_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
"""Fast DDS's default-profile variables (2.x reads the first; 3.x the second)."""
FASTDDS_PROFILE = Path(__file__).resolve().parent / "data" / "fastdds_profile.xml"
"""regrasp's participant profile: discovery announcements every 0.5 s (the file says why)."""
SHM_CLEAN_TIMEOUT_S = 30.0
"""[s] at most for the ``fastdds shm clean`` command (0.2 s here with ~2000 files in /dev/shm;
its module in-process: 3 ms)."""

# Domains whose Fast DDS ports stay below the ephemeral port range (ROS 2 docs: 0-101
# on Linux); 0 is everyone's default, so we never pick it.
_FREE_DOMAIN_RANGE = range(1, 101)


def ensure_loopback(environ: dict[str, str] | None = None) -> None:
    """Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the user chose a range, and point
    Fast DDS at regrasp's participant profile (``FASTDDS_PROFILE``) unless the user set one."""
    env = os.environ if environ is None else environ
    if not env.get(DISCOVERY_RANGE_VAR):
        env[DISCOVERY_RANGE_VAR] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # Our participant profile, unless the user brings one (then theirs alone applies).
    if not any(env.get(var) for var in PROFILES_VARS) and FASTDDS_PROFILE.is_file():
        env[PROFILES_VARS[0]] = str(FASTDDS_PROFILE)


# RTPS well-known ports (DDSI-RTPS 2.x, 9.6.1.1): PB + DG * domain + offset + PG * participant id.
_PB, _DG, _PG = 7400, 250, 2
_D0_DISCOVERY_MULTICAST, _D1_DISCOVERY_UNICAST = 0, 10
PROBED_PARTICIPANT_IDS = range(32)
"""Participant ids whose discovery port ``domain_ports_free`` tries: rmw_fastrtps's initial
peers with LOCALHOST (maxInitialPeersRange 32), the ids a LOCALHOST graph can be found at."""
COORDINATOR_PORT_BASE = 32768
"""domain_coordinator's convention (launch_testing, our tests, ``regrasp experiment
--workers``): domain D is held by whoever has bound TCP port 32768 + D."""


def _port_free(kind: socket.SocketKind, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def domain_ports_free(domain: int) -> bool:
    """True if no participant on this machine seems to be on ``domain``: nothing bound to its
    discovery multicast port (a participant of the default SUBNET range binds it) nor to the
    discovery unicast port of participant ids 0..31. A LOCALHOST participant binds only the
    latter, so a probe of the multicast port alone took a live LOCALHOST domain for free."""
    ports = [_PB + _DG * domain + _D0_DISCOVERY_MULTICAST]
    ports += [_PB + _DG * domain + _D1_DISCOVERY_UNICAST + _PG * pid for pid in PROBED_PARTICIPANT_IDS]
    return all(_port_free(socket.SOCK_DGRAM, port) for port in ports)


def pick_free_domain(rng: random.Random | None = None, candidates: Sequence[int] = _FREE_DOMAIN_RANGE) -> int:
    """A ROS_DOMAIN_ID that no local participant seems to use and nobody holds through
    domain_coordinator (for demos and graphs started without one)."""
    shuffled = list(candidates)
    (rng or random.SystemRandom()).shuffle(shuffled)
    for domain in shuffled:
        if _port_free(socket.SOCK_STREAM, COORDINATOR_PORT_BASE + domain) and domain_ports_free(domain):
            return domain
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {min(candidates)}..{max(candidates)}")


@contextmanager
def isolated_domain() -> Iterator[int]:
    """Hold a unique domain for the duration (domain_coordinator, as launch_testing does)."""
    import domain_coordinator  # ships with the ROS wheels (ros-domain-coordinator)

    with domain_coordinator.domain_id() as domain:
        yield int(domain)


def fastdds_tool() -> str | None:
    """Fast DDS's ``fastdds`` command: the one beside this Python (the PyPI wheels install it
    in the venv's bin/), else the one on PATH (a full ROS install), else None."""
    beside = Path(sys.executable).with_name("fastdds")
    return str(beside) if beside.is_file() else shutil.which("fastdds")


@functools.cache
def _shm_clean_module(tool: str) -> Any:
    """The ``fastdds`` command's clean step, loaded once, or None. The command is a shell script
    that runs tools/fastdds/fastdds.py with a new Python (0.2-0.4 s of a graph's start-up on 2
    cores); its clean step is a stdlib-only module, run in-process when it is where the wheels
    and ROS installs put it."""
    module = Path(tool).resolve().parent.parent / "tools" / "fastdds" / "shm" / "clean.py"
    if not module.is_file():
        return None
    try:
        spec = importlib.util.spec_from_file_location("_fastdds_shm_clean", module)
        assert spec is not None and spec.loader is not None
        clean = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(clean)
    except Exception:  # a tool of another Fast DDS version: the command is run instead
        return None
    return clean


def clean_stale_shared_memory() -> bool:
    """Remove the shared-memory files of Fast DDS participants that are gone, with Fast DDS's
    own ``fastdds shm clean`` (it deletes only ports and segments whose lock file no live
    process holds, so other running DDS programs are not touched). False if there is no
    ``fastdds`` command (nothing is done then).

    Why: a participant killed by a signal leaves its shared-memory files behind, and a new
    process that gets the same participant id on the same domain opens them again. With
    ~2000 such files in /dev/shm (a day of killed nodes and tests here), a clean-clone suite
    had 5 failures, each a latched message that never arrived; after ``fastdds shm clean``,
    632 passed (docs/reliability.md, "A killed node can deafen its peers")."""
    tool = fastdds_tool()
    if tool is None:
        return False
    clean = _shm_clean_module(tool)
    if clean is not None:
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                clean.Clean().run()
            return True
        except Exception:  # a tool of another Fast DDS version: run the command instead
            pass
    try:
        subprocess.run([tool, "shm", "clean"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=SHM_CLEAN_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return True
