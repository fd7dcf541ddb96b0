"""A private virtual X server (Xvfb) for the tests that open real windows."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest


def free_display(numbers: range) -> int:
    """The first display number of ``numbers`` that no X server holds (no lock, no socket)."""
    for number in numbers:
        if (
            not Path(f"/tmp/.X{number}-lock").exists()
            and not Path(f"/tmp/.X11-unix/X{number}").exists()
        ):
            return number
    raise RuntimeError(f"no free X display number in {numbers.start}..{numbers.stop - 1}")


@contextmanager
def private_xvfb(screen: str, numbers: range) -> Iterator[str]:
    """Run Xvfb on a free display of ``numbers`` with one ``screen`` (``WxHxDEPTH``), DISPLAY
    pointing at it meanwhile; yields the display name (``":93"``).

    Test modules that may run at the same time take disjoint ``numbers``. The test fails (it
    is not skipped) when Xvfb is missing or does not start within 10 s.
    """
    if shutil.which("Xvfb") is None:
        pytest.fail("Xvfb is required for the window tests (apt-get install xvfb)")
    number = free_display(numbers)
    proc = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", screen, "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    socket = Path(f"/tmp/.X11-unix/X{number}")
    deadline = time.monotonic() + 10.0
    while not socket.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"Xvfb :{number} did not start")
        time.sleep(0.05)
    previous = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = f":{number}"
    try:
        yield f":{number}"
    finally:
        if previous is None:
            os.environ.pop("DISPLAY", None)
        else:
            os.environ["DISPLAY"] = previous
        proc.terminate()
        proc.wait(timeout=10)
