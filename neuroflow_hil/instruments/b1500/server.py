"""Serve a simulated instrument (`SimulatedB1500`, `SimulatedB2201`) on a local TCP socket,
reachable as a VISA SOCKET resource.

Commands end with LF (CR/LF accepted); replies end with the instrument's own terminator
(CR/LF for the B1500A, LF for the B2201A). Every connection talks to the same
instrument state, one command line at a time.
"""

from __future__ import annotations

import socket
import socketserver
import threading
from collections.abc import Callable
from types import TracebackType
from typing import Protocol

MAX_LINE = 1 << 20


class LineInstrument(Protocol):
    """A simulated instrument: one command line in, the reply (or None) out."""

    reply_end: bytes  # the instrument's output terminator

    def handle(self, line: str) -> str | None: ...


def resource_string(host: str, port: int) -> str:
    return f"TCPIP0::{host}::{port}::SOCKET"


def _quick_ack(sock: socket.socket) -> None:
    """ACK at once: a client that writes a command and then a query (FLEX's "command, then
    ERRX?") with Nagle on would otherwise wait for the delayed ACK, ~40 ms per command."""
    if hasattr(socket, "TCP_QUICKACK"):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)


class _Handler(socketserver.BaseRequestHandler):
    server: _Server

    def handle(self) -> None:
        sock: socket.socket = self.request
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        instrument = self.server.instrument
        pending = b""
        while True:
            _quick_ack(sock)
            try:
                chunk = sock.recv(65536)
            except OSError:
                return
            if not chunk:
                return
            pending += chunk
            if len(pending) > MAX_LINE and b"\n" not in pending:
                return  # no instrument takes a megabyte without a terminator: drop the client
            while b"\n" in pending:
                raw, pending = pending.split(b"\n", 1)
                line = raw.decode("ascii", errors="replace").strip()
                if not line:
                    continue
                reply = instrument.handle(line)
                if self.server.log is not None:
                    self.server.log(line, reply)
                if reply is not None:
                    sock.sendall(reply.encode("ascii") + instrument.reply_end)


class _Server(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(
        self, addr: tuple[str, int], instrument: LineInstrument,
        log: Callable[[str, str | None], None] | None,
    ) -> None:
        self.instrument = instrument
        self.log = log
        super().__init__(addr, _Handler)


class B1500Server:
    """A running simulated instrument: `with B1500Server(sim) as srv: open(srv.resource)`."""

    def __init__(
        self, instrument: LineInstrument, host: str = "127.0.0.1", port: int = 0,
        log: Callable[[str, str | None], None] | None = None,
    ):
        """`log(command, reply)` is called for every command line served."""
        self.instrument = instrument
        self._server = _Server((host, port), instrument, log)
        self.host, self.port = self._server.server_address[:2]
        self._thread: threading.Thread | None = None

    @property
    def resource(self) -> str:
        return resource_string(str(self.host), int(self.port))

    def start(self) -> B1500Server:
        # A short poll interval keeps stop() quick (shutdown waits for the next poll).
        self._thread = threading.Thread(
            target=self._server.serve_forever, args=(0.05,), name="b1500-sim", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._thread is not None:  # shutdown() waits for a serve_forever that is running
            self._server.shutdown()
            self._thread.join(timeout=5)
            self._thread = None
        self._server.server_close()

    def __enter__(self) -> B1500Server:
        return self.start()

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()
