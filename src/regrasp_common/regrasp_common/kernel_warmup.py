"""Warm the compiled distance-field kernels (``core/field_kernels``) beside a node's start-up."""

from __future__ import annotations

import threading


def start_kernel_warm_up() -> threading.Thread:
    """Import numba and load (or compile) the kernels in a daemon thread, now.

    numba costs ~0.45 s to import and the cached kernels ~0.5 s to load: a node that runs
    them (the belief's update, the planner's one-configuration checks against its
    hypotheses) starts this at the end of its start-up, so that neither the start-up nor
    its first request pays it. A request that comes first waits on the import lock.
    """

    def warm_up() -> None:
        from regrasp_common.core import field_kernels

        field_kernels.warm_up()

    thread = threading.Thread(target=warm_up, name="kernel-warm-up", daemon=True)
    thread.start()
    return thread
