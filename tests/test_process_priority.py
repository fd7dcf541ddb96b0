"""Lowering a process's priority reaches every thread, those running before the call too."""

from __future__ import annotations

import subprocess
import sys

CHILD = """
import os, threading
from pathlib import Path
from vhand_live.process_priority import renice_threads
before = threading.Event(); done = threading.Event()
early = threading.Thread(target=lambda: (before.set(), done.wait()))
early.start(); before.wait()
renice_threads(3)
late = threading.Thread(target=done.wait); late.start()
nices = [os.getpriority(os.PRIO_PROCESS, int(t.name)) for t in Path("/proc/self/task").iterdir()]
done.set(); early.join(); late.join()
print(len(nices), sorted(set(nices)))
"""


def test_every_thread_is_lowered_not_only_the_caller() -> None:
    # a process of its own: nice cannot be raised back, and the test runner's threads stay
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, check=True, timeout=60
    ).stdout.split(maxsplit=1)
    threads, nices = int(out[0]), out[1].strip()
    assert threads >= 3  # the caller, the thread started before and the one after
    own = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpriority(os.PRIO_PROCESS, 0))"],
        capture_output=True, text=True, check=True, timeout=60,
    ).stdout.strip()  # fmt: skip
    assert nices == f"[{int(own) + 3}]"
