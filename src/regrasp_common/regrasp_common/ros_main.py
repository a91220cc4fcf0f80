"""The one ``main()`` of every regrasp node: loopback DDS, init, spin, clean shutdown."""

from __future__ import annotations

import faulthandler
import signal
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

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
    try:
        _init_spin_shutdown(make_node, args, num_threads)
    except KeyboardInterrupt:
        pass


_RCLError = _rclpy.RCLError

STACK_DUMP_SIGNAL = signal.SIGUSR1
"""``kill -USR1 <pid>`` of a node writes every thread's Python stack to its stderr (its log)."""


def install_stack_dump() -> None:
    """Let a node that stopped answering be asked where its threads are, without stopping it.

    Why: once, in a 300-trial study, an orchestrator answered no goal for 30 min and logged
    nothing (docs/reliability.md, "An orchestrator that stopped answering"). The worker now
    restarts such a node, and sends this signal first, so the next occurrence leaves the
    stacks of its threads in the log instead of nothing. ``faulthandler`` writes from its
    C signal handler: it works even when every Python thread is blocked on a lock."""
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True, chain=False)


def _init_spin_shutdown(make_node: Callable[[], Node], args: list[str] | None, num_threads: int) -> None:
    rclpy.init(args=args)
    node = None
    executor = MultiThreadedExecutor(num_threads=num_threads)
    try:
        node = make_node()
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
