"""The thread that owns the pybullet world: runs queued jobs, else steps in real time.

pybullet clients are not thread-safe, so every call into ``HandSim`` happens here.
ROS callbacks submit closures with ``submit()`` and wait on the returned Future.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

from regrasp_sim.core.world import HandSim

T = TypeVar("T")
_log = logging.getLogger(__name__)


class SimWorker:
    def __init__(self, sim: HandSim, *, idle_real_time_factor: float = 1.0,
                 on_idle: Callable[[HandSim], None] | None = None) -> None:
        self.sim = sim
        self.idle_real_time_factor = idle_real_time_factor
        self._on_idle = on_idle
        self._jobs: queue.Queue[tuple[Callable[[HandSim], Any], Future[Any]] | None] = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-worker", daemon=True)
        self.busy = False

    def start(self) -> None:
        self._thread.start()

    def submit(self, job: Callable[[HandSim], T]) -> Future[T]:
        future: Future[T] = Future()
        self._jobs.put((job, future))
        return future

    def stop(self) -> None:
        self._stop.set()
        self._jobs.put(None)
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            try:
                item = self._jobs.get(timeout=1.0 / 120.0)
            except queue.Empty:
                item = None
            if item is not None:
                job, future = item
                if future.set_running_or_notify_cancel():
                    self.busy = True
                    try:
                        future.set_result(job(self.sim))
                    except BaseException as exc:  # the caller gets every failure
                        future.set_exception(exc)
                    finally:
                        self.busy = False
                last = time.monotonic()
                continue
            # Idle: keep physics and /clock moving at real-time pace (times the factor), so
            # nodes that wait on sim time do not time out in a racing clock.
            now = time.monotonic()
            steps = int((now - last) * self.idle_real_time_factor / self.sim.config.time_step)
            if steps > 0:
                try:
                    self.sim.step(min(steps, 240))
                except Exception:  # a publisher failing at shutdown must not kill the thread loudly
                    if self._stop.is_set():
                        break
                    _log.exception("idle step failed")
                last += steps * self.sim.config.time_step / self.idle_real_time_factor
                if now - last > 1.0:
                    last = now
            if self._on_idle is not None:
                try:
                    self._on_idle(self.sim)
                except Exception:  # an idle publisher must not kill the world
                    _log.exception("idle callback failed")
