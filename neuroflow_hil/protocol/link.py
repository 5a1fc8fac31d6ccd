"""Byte links to the board: one small interface over pyserial ports, sockets and USB bulk pipes.

The frame layer above only needs "write these bytes" and "give me whatever has arrived, waiting
at most this long". pyserial's own `read(n)` waits for all `n` bytes and its socket handler
reports `in_waiting` as 0 or 1, so reading a frame through it costs one call per byte; where the
port exposes a file descriptor or socket we read everything available in one system call.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import struct
from typing import Any, Protocol

import serial
import serial.serialposix

from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError

READ_CHUNK = 4096


class ByteLink(Protocol):
    """What the frame layer needs from a transport."""

    name: str

    def write(self, data: bytes) -> None: ...

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        """Return the bytes available now, waiting up to `timeout_s` for the first; b'' on timeout.
        With `timeout_s <= 0` it does not wait (beyond a port's own shortest poll).

        `want` is a hint: the link may wait (within the timeout) until that many bytes are
        there, to wake up once per frame instead of once per byte."""
        ...

    def discard_input(self) -> None: ...

    def close(self) -> None: ...


def _lost(name: str, exc: BaseException) -> ChipConnectionError:
    return ChipConnectionError(f"lost the connection to the board on {name}: {exc}")


class PortLink:
    """Any pyserial-like object (`read`, `write`, `in_waiting`, `timeout`), e.g. a fault injector.

    The port's `timeout` is set once: changing it reconfigures a real serial port.
    """

    def __init__(self, port: Any, name: str = "", poll_s: float = 0.002) -> None:
        self.port = port
        self.name = name or str(getattr(port, "port", None) or type(port).__name__)
        self._poll_s = poll_s
        port.timeout = poll_s

    def write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise _lost(self.name, exc) from None

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        from time import monotonic

        deadline = monotonic() + timeout_s
        try:
            while True:
                first = self.port.read(1)
                if first:
                    waiting = self.port.in_waiting
                    return first + self.port.read(waiting) if waiting else first
                if monotonic() >= deadline:
                    return b""
        except (serial.SerialException, OSError) as exc:
            raise _lost(self.name, exc) from None

    def discard_input(self) -> None:
        try:
            self.port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise _lost(self.name, exc) from None

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self.port.close()


class FdLink:
    """A POSIX serial port or pty opened by pyserial, read and written on its descriptor.

    pyserial still opens and configures the port (baud rate, raw mode, exclusive access); only
    the hot read/write path goes straight to the descriptor.
    """

    def __init__(self, port: Any, name: str = "") -> None:
        self.port = port
        self.name = name or str(getattr(port, "port", None) or "port")
        self._fd = port.fileno()
        self._poll = select.poll()
        self._poll.register(self._fd, select.POLLIN)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                try:
                    n = os.write(self._fd, view)
                except BlockingIOError:
                    select.select([], [self._fd], [], 1.0)
                    continue
                view = view[n:]
        except OSError as exc:
            raise _lost(self.name, exc) from None

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        try:
            if not self._poll.poll(max(0, int(timeout_s * 1000 + 0.999))):
                return b""
            data = os.read(self._fd, READ_CHUNK)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # the pty's other side closed: the firmware is gone
                raise ChipConnectionError(f"the board on {self.name} hung up") from None
            raise _lost(self.name, exc) from None
        if not data:
            raise ChipConnectionError(f"the board on {self.name} closed the connection")
        return data

    def discard_input(self) -> None:
        while self._poll.poll(0):
            try:
                if not os.read(self._fd, READ_CHUNK):
                    return
            except OSError:
                return

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self.port.close()


class SocketLink:
    """pyserial's `socket://` port (e.g. the firmware under QEMU), on its socket.

    The socket is blocking with a short kernel receive timeout (SO_RCVTIMEO), and a read for a
    known number of bytes uses MSG_WAITALL: QEMU's UART sends a reply byte by byte, and this way
    the kernel gathers it, one system call per read instead of a poll and a read per byte.
    """

    SLICE_S = 0.005  # longest single wait in the kernel; timeouts are kept in slices of this

    def __init__(self, port: Any, name: str = "") -> None:
        self.port = port
        self.name = name or str(getattr(port, "port", None) or "socket")
        sock: socket.socket = port._socket
        # Without TCP_NODELAY every small frame waits for the peer's delayed ACK (~40 ms).
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(True)
        usec = int(self.SLICE_S * 1e6)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", 0, usec))
        self._sock = sock
        self._lowat = 1

    def write(self, data: bytes) -> None:
        try:
            self._sock.sendall(data)
        except OSError as exc:
            raise _lost(self.name, exc) from None

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        from time import monotonic

        deadline = monotonic() + timeout_s
        sock = self._sock
        try:
            if timeout_s <= 0:
                try:
                    data = sock.recv(READ_CHUNK, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    return b""
                if not data:
                    raise ChipConnectionError(f"the board on {self.name} closed the connection")
                return data
            if want != self._lowat:
                # The kernel then wakes this thread once `want` bytes are there, not for every
                # segment (QEMU's UART sends a reply byte by byte): CPU, not just latency.
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVLOWAT, max(1, want))
                self._lowat = want
            while True:
                try:
                    data = sock.recv(want, socket.MSG_WAITALL) if want > 1 else sock.recv(
                        READ_CHUNK
                    )
                except BlockingIOError:  # a slice passed with nothing
                    if monotonic() >= deadline:
                        return b""
                    continue
                if not data:
                    raise ChipConnectionError(f"the board on {self.name} closed the connection")
                # on a slice timeout MSG_WAITALL hands over what it has; what came beyond
                # `want` (pipelined replies) is taken too, without waiting
                try:
                    more = sock.recv(READ_CHUNK, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    return data
                return data + more if more else data
        except ChipConnectionError:
            raise
        except OSError as exc:
            raise _lost(self.name, exc) from None

    def discard_input(self) -> None:
        while True:
            try:
                if not self._sock.recv(READ_CHUNK, socket.MSG_DONTWAIT):
                    return
            except OSError:
                return

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self.port.close()


def open_serial_link(port_url: str, baudrate: int = 115200) -> ByteLink:
    """Open a pyserial URL or device path (`/dev/ttyACM0`, `socket://host:port`, `rfc2217://...`)."""
    try:
        port = serial.serial_for_url(port_url, baudrate=baudrate, timeout=0.002, exclusive=None)
    except ValueError as exc:
        raise ConfigError(f"cannot open {port_url!r}: {exc}") from None
    except (serial.SerialException, OSError) as exc:
        raise ChipConnectionError(f"cannot open {port_url!r}: {exc}") from None
    if isinstance(port, serial.serialposix.Serial):
        return FdLink(port, port_url)
    if raw_stream(port):
        return SocketLink(port, port_url)
    return PortLink(port, port_url)


def raw_stream(port: Any) -> bool:
    """Whether the port's descriptor carries the protocol bytes as they are: a POSIX serial port
    or pty, or pyserial's plain `socket://`. Not `rfc2217://` (telnet escapes in the stream) nor
    `loop://` or wrappers, which go through their own `read`/`write`."""
    if isinstance(port, serial.serialposix.Serial):
        return True
    return type(port).__module__ == "serial.urlhandler.protocol_socket" and isinstance(
        getattr(port, "_socket", None), socket.socket
    )
