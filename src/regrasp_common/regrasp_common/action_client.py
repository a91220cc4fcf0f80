"""An rclpy ActionClient without the lost-response race of ros2/rclpy#1123.

rclpy's ``ActionClient`` sends a request and only then records its sequence number; if the
server answers fast and another executor thread processes the answer in between, the
answer is dropped ("Ignoring unexpected goal response. There may be more than one action
server ...") and the future never completes. Seen here: an orchestrator trial timed out
on it. rclpy fixed it upstream (#1308, backported in #1519) with a lock; the wheels
pinned here predate it, so this subclass takes the same lock around sending and
processing.
"""

from __future__ import annotations

import threading
from typing import Any

from rclpy.action import ActionClient


class LockedActionClient(ActionClient):  # type: ignore[misc]
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._request_lock = threading.RLock()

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
