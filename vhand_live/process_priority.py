"""Lowering a whole process's scheduling priority, every thread of it.

Linux schedules threads, not processes: nice and the scheduling class are per thread, and a
thread started later inherits its creator's. ``os.nice`` lowers the calling thread only, and a
Python process has threads before its ``main`` runs (numpy's import starts OpenBLAS's worker
threads), which would stay at the old priority. So these set every thread listed in
``/proc/self/task``; threads started afterwards (the renderer's, ZeroMQ's) inherit it.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def thread_ids() -> list[int]:
    """This process's threads (``[0]``, the calling thread, where ``/proc`` is not mounted)."""
    tasks = Path("/proc/self/task")
    return [int(t.name) for t in tasks.iterdir()] if tasks.is_dir() else [0]


def idle_threads() -> None:
    """Every thread into the idle scheduling class (runs only when no other work wants the
    core); raises OSError where the system refuses it."""
    for tid in thread_ids():
        with contextlib.suppress(ProcessLookupError):  # a thread that just ended
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))


def renice_threads(increment: int) -> None:
    """Every thread at this process's nice + ``increment``; raises OSError where refused."""
    target = os.getpriority(os.PRIO_PROCESS, 0) + increment
    for tid in thread_ids():
        with contextlib.suppress(ProcessLookupError):
            os.setpriority(os.PRIO_PROCESS, tid, target)
