"""In-process node tests: nodes under test and a client node on one private rclpy Context.

The pattern of rclpy's own ``test_executor.py``: a per-test ``Context``, a
``MultiThreadedExecutor`` spinning in a background thread, and waits with deadlines.
Test files subclass ``InProcessGraph`` and add their own conveniences.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node


class InProcessGraph:
    def __init__(self, make_nodes: Callable[[Context], Sequence[Node]], *, client_name: str = "test_client",
                 num_threads: int = 4) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=num_threads, context=self.context)
        self.nodes: list[Node] = list(make_nodes(self.context))
        self.client: Node = rclpy.create_node(client_name, context=self.context)
        for node in (*self.nodes, self.client):
            self.executor.add_node(node)
        self.messages: dict[str, list[Any]] = {}
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # Not executor.spin(): executor.shutdown() from close() destroys the executor's guard
        # condition while spin() may be building its next wait set ("'NoneType' object has no
        # attribute 'handle'", a thread exception in a clean-clone suite). This loop ends first.
        while self._spinning:
            self.executor.spin_once(timeout_sec=0.05)

    def watch(self, topic: str, msg_type: Any, profile: Any) -> list[Any]:
        """Every message on ``topic`` from now on (also kept in ``messages[topic]``)."""
        box: list[Any] = []
        self.messages[topic] = box
        self.client.create_subscription(msg_type, topic, box.append, profile)
        return box

    def wait_for(self, predicate: Callable[[], Any], timeout: float = 30.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}")

    def result(self, future: Any, timeout: float = 120.0) -> Any:
        self.wait_for(future.done, timeout, "a future")
        return future.result()

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 60.0) -> Any:
        client = self.client.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=10.0), f"no service {name}"
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"a reply from {name}")
        return future.result()

    def close(self) -> None:
        self._spinning = False
        # Until the spin loop has returned: an executor or context shut down under it fails its
        # next wait-set build.
        self._thread.join(timeout=10.0)
        self.executor.shutdown()
        for node in (*self.nodes, self.client):
            node.destroy_node()
        self.context.try_shutdown()
