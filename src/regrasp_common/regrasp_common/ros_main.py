"""The one ``main()`` of every regrasp node: loopback DDS, init, spin, clean shutdown."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node

from regrasp_common.ros_env import ensure_loopback


def run_node(make_node: Callable[[], Node], args: list[str] | None = None, *, num_threads: int = 4) -> None:
    """Create the node and spin it in a MultiThreadedExecutor until Ctrl-C/SIGTERM/shutdown.

    Explicit ``rclpy.init`` + ``try/finally`` (``with rclpy.init()`` exists on rolling only);
    the node is destroyed before the context is shut down, so nothing publishes on an
    invalid context.
    """
    ensure_loopback()
    rclpy.init(args=args)
    node = None
    executor = MultiThreadedExecutor(num_threads=num_threads)
    try:
        node = make_node()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
