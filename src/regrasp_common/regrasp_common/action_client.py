"""An rclpy ActionClient without the lost-response race of ros2/rclpy#1123.

rclpy's ``ActionClient`` sends a request and only then records its sequence number; if the
server answers fast and another executor thread processes the answer in between, the
answer is dropped ("Ignoring unexpected goal response. There may be more than one action
server ...") and the future never completes. Seen here: an orchestrator trial timed out
on it. rclpy fixed it upstream (ros2/rclpy#1308, backported in ros2/rclpy#1519) with a lock; the wheels
pinned here predate it, so this subclass takes the same lock around sending and
processing.

``destroy_actions``: rclpy's ``Node.destroy_node`` leaves a node's action servers and
clients alive, and with them the node on the graph; every node with actions calls it first.

It can also be *retired* before it is destroyed: rclpy's ``destroy`` frees the handle first
and only then takes the client out of the node's waitables, so an executor thread building
its wait set at that moment fails ("action client pointer is invalid"; twice in 12 trials
of one worker's log) or could wait on freed memory.
"""

from __future__ import annotations

import threading
from typing import Any

from rclpy.action import ActionClient, ActionServer
from rclpy.node import Node


def destroy_actions(node: Node) -> None:
    """Destroy every action server and client of ``node``; call it before ``destroy_node``.
    rclpy's ``destroy_node`` destroys publishers, subscriptions, services, clients and timers,
    not these (waitables), and they keep the node and its participant alive: every orchestrator
    an in-process test had destroyed stayed on the graph as a ``run_trial`` server nobody
    spins (docs/reliability.md, "In-process nodes that outlived their test")."""
    for waitable in list(node.waitables):  # destroy() takes each out of node.waitables
        if isinstance(waitable, (ActionServer, ActionClient)):
            waitable.destroy()


class LockedActionClient(ActionClient):  # type: ignore[misc]
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._request_lock = threading.RLock()
        self._retired = False

    def retire(self) -> None:
        """Leave the node's wait sets (the executor is woken, and its next wait set is built
        without this client); ``destroy`` it later, once the executor has moved on."""
        if not self._retired:
            self._node.remove_waitable(self)
            self._retired = True

    def destroy(self) -> None:
        if self._retired:
            self._client_handle.destroy_when_not_in_use()
        else:
            super().destroy()

    def send_goal_async(self, *args: Any, **kwargs: Any) -> Any:
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, goal_handle: Any) -> Any:
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle: Any) -> Any:
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    async def execute(self, taken_data: Any) -> None:
        # Our feedback callbacks are plain functions: the awaited call does not yield, so
        # holding a thread lock across it cannot block the event loop.
        with self._request_lock:
            await super().execute(taken_data)
