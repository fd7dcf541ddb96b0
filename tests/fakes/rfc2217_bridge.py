"""A minimal RFC 2217 server (pyserial's PortManager) in front of a pty: serial over telnet."""

from __future__ import annotations

import contextlib
import socket
import threading

import serial
import serial.rfc2217


class _PtySerial(serial.Serial):
    """A pty has no modem lines: report them low and ignore DTR/RTS changes."""

    cts = dsr = ri = cd = property(lambda self: False)  # type: ignore[assignment]

    def _update_dtr_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass


class _SocketWriter:
    def __init__(self, conn: socket.socket) -> None:
        self.conn = conn

    def write(self, data: bytes) -> None:
        self.conn.sendall(data)


class Rfc2217Bridge:
    """Serves the serial device at ``path`` on ``rfc2217://127.0.0.1:<port>`` (one client)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self._server = socket.socket()
        self._server.bind(("127.0.0.1", 0))
        self._server.listen(1)
        self._server.settimeout(0.1)
        self.url = f"rfc2217://127.0.0.1:{self._server.getsockname()[1]}"
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self) -> Rfc2217Bridge:
        t = threading.Thread(target=self._serve, daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._server.accept()
            except TimeoutError:
                continue
            closed = threading.Event()
            with conn, _PtySerial(self.path, timeout=0.05) as ser:
                manager = serial.rfc2217.PortManager(ser, _SocketWriter(conn))
                args = (ser, conn, manager, closed)
                up = threading.Thread(target=self._to_client, args=args)
                up.start()
                conn.settimeout(0.05)
                while not self._stop.is_set():
                    try:
                        data = conn.recv(1024)
                    except TimeoutError:
                        continue
                    except OSError:
                        break
                    if not data:
                        break
                    ser.write(b"".join(manager.filter(data)))
                closed.set()
                up.join()

    def _to_client(
        self, ser: serial.Serial, conn: socket.socket, manager: object, closed: threading.Event
    ) -> None:
        while not closed.is_set():
            with contextlib.suppress(OSError, serial.SerialException):
                data = ser.read(max(1, ser.in_waiting))
                if data:
                    conn.sendall(b"".join(manager.escape(data)))  # type: ignore[attr-defined]

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self._server.close()
