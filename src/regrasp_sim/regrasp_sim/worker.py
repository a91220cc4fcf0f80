"""The thread that owns the pybullet world: runs queued jobs, one at a time, and nothing else.

pybullet clients are not thread-safe, so every call into ``HandSim`` happens here.
ROS callbacks submit closures with ``submit()`` and wait on the returned Future.

Simulated time is lockstep: the world steps only inside a job (a trajectory, a closing, a
set-up's settle step), so with no job queued the thread sleeps on the queue and neither
physics nor ``/clock`` moves. What a job does to the world is a function of the world and
the job alone, never of wall time or CPU speed.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

from regrasp_sim.core.world import HandSim

T = TypeVar("T")
_log = logging.getLogger(__name__)


class SimWorker:
    def __init__(self, sim: HandSim, *, after_job: Callable[[HandSim, float], None] | None = None) -> None:
        """``after_job(sim, time_before)`` runs on this thread after every job (also a failed
        one) and before its Future is resolved, with the sim time [s] the job started at: the
        node publishes the new state there."""
        self.sim = sim
        self._after_job = after_job
        self._jobs: queue.Queue[tuple[Callable[[HandSim], Any], Future[Any]] | None] = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-worker", daemon=True)
        self.busy = False
        self.jobs_done = 0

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
        while not self._stop.is_set():
            item = self._jobs.get()  # blocks: an idle world is at rest
            if item is None:
                break
            job, future = item
            if not future.set_running_or_notify_cancel():
                continue
            self.busy = True
            before = self.sim.time
            result: Any = None
            error: BaseException | None = None
            try:
                result = job(self.sim)
            except BaseException as exc:  # the caller gets every failure
                error = exc
            # The new state goes out before the reply, so a client that has the reply can
            # find the state stamped with the job's end.
            if self._after_job is not None and not self._stop.is_set():
                try:
                    self._after_job(self.sim, before)
                except Exception:  # a publisher failing (e.g. at shutdown) must not kill the world
                    _log.exception("after-job callback failed")
            self.busy = False
            self.jobs_done += 1
            if error is not None:
                future.set_exception(error)
            else:
                future.set_result(result)
