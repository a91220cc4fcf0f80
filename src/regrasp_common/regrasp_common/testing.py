"""In-process node tests: nodes under test and a client node on one private rclpy Context.

The pattern of rclpy's own ``test_executor.py``: a per-test ``Context``, a
``MultiThreadedExecutor`` spinning in a background thread, and waits with deadlines.
Test files subclass ``InProcessGraph`` and add their own conveniences.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from regrasp_common.action_client import destroy_actions
from regrasp_common.ros_env import isolated_domain


def graph_report(node: Node, name: str = "") -> str:
    """What ``node`` sees of the ROS graph, for the message of a failed wait: the nodes, and the
    servers, clients, publishers and subscribers of every service and topic under ``name``."""
    nodes = sorted(_node_names(node))
    services = [f"{s} ({node.count_services(s)} servers, {node.count_clients(s)} clients)"
                for s, _ in sorted(node.get_service_names_and_types()) if s.startswith(name)]
    topics = [f"{t} ({node.count_publishers(t)} pub, {node.count_subscribers(t)} sub)"
              for t, _ in sorted(node.get_topic_names_and_types()) if t.startswith(name)]
    return f"nodes {nodes}; services {services}; topics {topics}"


class InProcessGraph:
    def __init__(self, make_nodes: Callable[[Context], Sequence[Node]], *, client_name: str = "test_client",
                 num_threads: int = 4, domain_id: int | None = None) -> None:
        """``domain_id`` None: a ROS domain of the graph's own (held through domain_coordinator
        until ``close``), which no other participant of the suite shares: not a graph another
        test started, nor what its killed nodes left behind. A node tested alone must not hear,
        nor be counted beside, another test's node of the same name."""
        self._domain = contextlib.ExitStack()
        self.domain_id = self._domain.enter_context(isolated_domain()) if domain_id is None else domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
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
        assert client.wait_for_service(timeout_sec=10.0), f"no service {name}: {graph_report(self.client, name)}"
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"a reply from {name}")
        return future.result()

    def close(self) -> None:
        self._spinning = False
        # Until the spin loop has returned: an executor, context or action client destroyed
        # under it fails its next wait-set build.
        self._thread.join(timeout=10.0)
        destroy_actions(self.client)  # a test's own action clients
        self.executor.shutdown()
        for node in (*self.nodes, self.client):
            node.destroy_node()
        self.context.try_shutdown()
        self._domain.close()


def _node_names(node: Node) -> list[str]:
    return [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]


def node_leaves_the_graph(make_node: Callable[[Context], Node], timeout: float = 10.0) -> bool:
    """Make a node beside a control node on one participant, destroy it, and tell whether another
    participant then sees the control node without it. rclpy's ``destroy_node`` leaves action
    servers and clients alive, and with them the node: an in-process test's orchestrator stayed
    on the graph as a second ``run_trial`` server after its test. Both nodes' names travel in one
    discovery message of their participant, so seeing the control node means seeing the state
    after the destruction."""
    with isolated_domain() as domain:
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        node = make_node(context)
        name = node.get_fully_qualified_name()
        control = rclpy.create_node("destroy_control", context=context)
        node.destroy_node()
        probe = InProcessGraph(lambda _context: [], client_name="destroy_probe", domain_id=domain)
        try:
            probe.wait_for(lambda: "/destroy_control" in _node_names(probe.client), timeout, "the control node")
            return name not in _node_names(probe.client)
        finally:
            probe.close()
            control.destroy_node()
            context.try_shutdown()


def start_up_refusal(node_class: Callable[..., Node], parameters: Sequence[Any]) -> str:
    """The one-line reason ``node_class`` refuses to start with ``parameters`` (rclpy
    ``Parameter`` overrides), on a domain of its own; AssertionError if it starts."""
    from regrasp_common.core.errors import InvalidInputError

    with isolated_domain() as domain:
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node_class(context=context, parameter_overrides=list(parameters))
        except InvalidInputError as exc:
            return str(exc)
        finally:
            context.try_shutdown()
    raise AssertionError(f"{getattr(node_class, '__name__', node_class)} started with {parameters}")
