"""A pseudo-terminal "USB port" that can be unplugged and replugged under a stable path.

The driver opens :attr:`PtyPort.path`, a symlink in a private temp folder. Plugging creates a
new pty pair (raw mode, so bytes pass unchanged) and points the symlink at its slave;
unplugging closes both ends (the driver's reads fail, as when a USB-serial bridge vanishes)
and removes the symlink (the driver's reopen attempts fail until the replug). The simulator
keeps its own slave descriptor open so the master never sees EIO while the driver is away.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import tty


class PtyPort:
    """A pty pair behind a stable symlink ``path``; the simulator uses ``master_fd``."""

    def __init__(self, name: str = "glove") -> None:
        self._dir = tempfile.mkdtemp(prefix="vhand-sim-")
        self.path = os.path.join(self._dir, name)
        self.master_fd: int | None = None
        self._slave_fd: int | None = None
        self.slave_name: str | None = None
        self.plugs = 0

    @property
    def plugged(self) -> bool:
        return self.master_fd is not None

    def plug(self) -> None:
        """Create a fresh pty pair and point :attr:`path` at its slave."""
        if self.plugged:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master_fd, self._slave_fd = master, slave
        self.slave_name = os.ttyname(slave)
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(self.slave_name, tmp)
        os.replace(tmp, self.path)  # atomic: the driver never sees a half-made link
        self.plugs += 1

    def unplug(self) -> None:
        """Remove the symlink and close both ends of the pty."""
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        for fd in (self.master_fd, self._slave_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master_fd = self._slave_fd = None
        self.slave_name = None

    def close(self) -> None:
        """Unplug and delete the temp folder."""
        self.unplug()
        shutil.rmtree(self._dir, ignore_errors=True)
