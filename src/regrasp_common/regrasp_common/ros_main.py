"""The one ``main()`` of every regrasp node: loopback DDS, init, spin, clean shutdown."""

from __future__ import annotations

import faulthandler
import signal
import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from regrasp_common.core.errors import RegraspError
from regrasp_common.ros_env import ensure_loopback


def run_node(make_node: Callable[[], Node], args: list[str] | None = None, *, num_threads: int = 4) -> None:
    """Create the node and spin it in a MultiThreadedExecutor until Ctrl-C/SIGTERM/shutdown.

    Explicit ``rclpy.init`` + ``try/finally`` (``with rclpy.init()`` exists on rolling only);
    the node is destroyed before the context is shut down, so nothing publishes on an
    invalid context.

    A SIGINT reaches a node twice: rclpy's handler shuts the context down (``spin`` raises
    ExternalShutdownException) and Python's pending KeyboardInterrupt may be raised a moment
    later, inside the clean-up. Both mean "stop", so the clean-up runs to its end either way
    and the exit code stays 0 (on a loaded machine the late interrupt used to exit -2).
    """
    ensure_loopback()
    install_stack_dump()
    short_gil_switch_interval()
    try:
        _init_spin_shutdown(make_node, args, num_threads)
    except KeyboardInterrupt:
        pass


_RCLError = _rclpy.RCLError

GIL_SWITCH_INTERVAL_S = 0.0001
"""How long a thread that wants the GIL waits before the holder must hand it over (CPython's
default is 5 ms). rclpy's MultiThreadedExecutor runs its wait loop in Python on one thread and
each callback on a pool thread; they pass the GIL back and forth several times per message,
and at 5 ms a turn one message in and one out took 3-21 ms (median) and up to 5 s on an idle
machine, against 0.6 ms with a SingleThreadedExecutor. At 0.1 ms: 1.2 ms median, 28 ms at most
(docs/architecture.md, "Executors and the GIL"). A thread that no other thread waits for is not interrupted."""


def short_gil_switch_interval() -> None:
    """Lower this process's GIL switch interval to ``GIL_SWITCH_INTERVAL_S`` (never raise it):
    every process that spins a MultiThreadedExecutor calls it (each node, ``GraphClient``)."""
    if sys.getswitchinterval() > GIL_SWITCH_INTERVAL_S:
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)

STACK_DUMP_SIGNAL = signal.SIGUSR1
"""``kill -USR1 <pid>`` of a node writes every thread's Python stack to its stderr (its log)."""


def install_stack_dump() -> None:
    """Let a node that stopped answering be asked where its threads are, without stopping it.

    Why: once, in a 300-trial study, an orchestrator answered no goal for 30 min and logged
    nothing (docs/reliability.md, "An orchestrator that stopped answering"). The worker
    restarts such a node, and sends this signal first, so the next occurrence leaves the
    stacks of its threads in the log instead of nothing. ``faulthandler`` writes from its
    C signal handler: it works even when every Python thread is blocked on a lock."""
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True, chain=False)


def _init_spin_shutdown(make_node: Callable[[], Node], args: list[str] | None, num_threads: int) -> None:
    rclpy.init(args=args)
    node = None
    executor = MultiThreadedExecutor(num_threads=num_threads)
    try:
        try:
            node = make_node()
        except RegraspError as exc:
            # A configuration the node refuses at start-up (a bad parameter value, an object that
            # does not load): the reason in one line and exit code 2, not a traceback.
            print(str(exc), file=sys.stderr, flush=True)
            raise SystemExit(2) from None
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _RCLError:
        # SIGINT's shutdown can invalidate the context while the executor builds its wait set
        # ("failed to initialize wait set: the given context is not valid"): a stop like the
        # others (seen once in the suite as exit code 1). With the context still valid it is a real error.
        if rclpy.ok():
            raise
    finally:
        _uninterrupted(executor.shutdown)
        if node is not None:
            _uninterrupted(node.destroy_node)
        _uninterrupted(rclpy.try_shutdown)


def _uninterrupted(step: Callable[[], object]) -> None:
    """Run a clean-up step to its end even if a late KeyboardInterrupt lands inside it."""
    for _attempt in range(3):
        try:
            step()
            return
        except KeyboardInterrupt:
            continue
