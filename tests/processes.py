"""Child processes of the tests (``vhand serve``, ``vhand bridge``, ...) whose output cannot
block them: their stdout and stderr go to files, never to pipes.

A pipe holds 64 KiB (Linux's default); a child that writes more into a pipe the test reads only
at the end blocks on its next write, and the test hangs or times out (a daemon logs a line per
refused request, per lost device, ...: under load a flake). A file never fills. The test reads
what the child wrote so far whenever it likes (:meth:`Child.stderr`), or all of it once the
child has exited (:meth:`Child.finish`, what ``Popen.communicate`` gave).

When a test fails, the last lines of each of its children's stdout and stderr are added to
the failure's report (a section per stream, beside pytest's captured output), and a child
still running when the test ends is killed. ``tests/conftest.py`` loads this module as a
pytest plugin.
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Generator, Sequence
from pathlib import Path
from typing import Any

import pytest

TAIL_LINES = 40  # how much of each stream a failure's report shows


class Child:
    """A started child process and the two files its stdout and stderr go to."""

    def __init__(self, proc: subprocess.Popen[bytes], name: str, folder: Path) -> None:
        self.proc = proc
        self.name = name
        self.stdout_path = folder / f"{name}.stdout"
        self.stderr_path = folder / f"{name}.stderr"

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode

    def poll(self) -> int | None:
        return self.proc.poll()

    def send_signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def terminate(self) -> None:
        self.proc.terminate()

    def kill(self) -> None:
        self.proc.kill()

    def stdout(self) -> str:
        """What the child wrote to stdout so far."""
        return self.stdout_path.read_text(encoding="utf-8", errors="replace")

    def stderr(self) -> str:
        """What the child wrote to stderr so far."""
        return self.stderr_path.read_text(encoding="utf-8", errors="replace")

    def finish(self, timeout: float = 120.0) -> tuple[str, str]:
        """``(stdout, stderr)`` once the child has exited; killed (and ``TimeoutExpired``
        raised) if it has not within ``timeout`` s: a hang detector, not a measured time."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill_all()
            raise
        return self.stdout(), self.stderr()

    def stop(self, timeout: float = 30.0) -> tuple[str, str]:
        """SIGTERM, then :meth:`finish` (killed if it does not exit within ``timeout`` s)."""
        if self.proc.poll() is None:
            self.proc.terminate()
        return self.finish(timeout)

    def kill_all(self) -> None:
        """SIGKILL the child (its whole session when it was started in one) and reap it."""
        if self.proc.poll() is None:
            try:
                if os.getpgid(self.proc.pid) == self.proc.pid:  # start_new_session=True
                    os.killpg(self.proc.pid, signal.SIGKILL)
                else:
                    self.proc.kill()
            except ProcessLookupError:
                pass
        self.proc.wait()

    def tail(self, lines: int = TAIL_LINES) -> str:
        """The last ``lines`` lines of stdout and of stderr, labelled, for an assert message."""
        return "\n".join(
            f"--- {self.name} {stream} (last {lines} lines) ---\n{_tail(text, lines)}"
            for stream, text in (("stdout", self.stdout()), ("stderr", self.stderr()))
        )


def _tail(text: str, lines: int) -> str:
    return "\n".join(text.splitlines()[-lines:])


# the children started by the test that runs now (tests run one at a time in a process)
_children: list[Child] = []


def spawn(args: Sequence[str], *, logs: Path, name: str = "child", **popen: Any) -> Child:
    """Start ``args`` with stdout and stderr written to ``logs/NAME.stdout`` and
    ``logs/NAME.stderr`` (a test's ``tmp_path``: the files outlive a failed run);
    ``popen`` are further :class:`subprocess.Popen` arguments (``env``, ``cwd``, ...)."""
    if "stdout" in popen or "stderr" in popen:
        raise TypeError("spawn writes stdout and stderr to files; read them from the Child")
    logs.mkdir(parents=True, exist_ok=True)
    # a second child of one name in one test gets NAME-2, NAME-3, ...: each its own files
    taken = {c.name for c in _children}
    child_name = next(
        n for n in (name, *(f"{name}-{i}" for i in range(2, len(taken) + 2))) if n not in taken
    )
    with (
        (logs / f"{child_name}.stdout").open("wb") as out,
        (logs / f"{child_name}.stderr").open("wb") as err,
    ):
        # the child holds its own descriptors of the files; the test's copies close here
        proc = subprocess.Popen(list(args), stdout=out, stderr=err, **popen)
    child = Child(proc, child_name, logs)
    _children.append(child)
    return child


# ---------------------------------------------------------------------------- pytest plugin
@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    _children.clear()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    report = yield
    if report.failed:
        for child in _children:
            for stream, path in (("stdout", child.stdout_path), ("stderr", child.stderr_path)):
                text = path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""
                if text:
                    title = f"{child.name} {stream} (pid {child.pid}, last {TAIL_LINES} lines)"
                    report.sections.append((title, _tail(text, TAIL_LINES)))
    return report


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item: pytest.Item) -> None:
    for child in _children:
        child.kill_all()


__all__ = ["Child", "spawn"]
