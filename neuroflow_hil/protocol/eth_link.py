"""The emulated board's Ethernet link: QEMU's `-netdev stream` (Unix socket) or `-nic socket`.

Under QEMU the firmware may speak the protocol through the mps2 image's LAN9118 Ethernet
controller instead of UART0 (firmware/ports/qemu-mps2/eth.c). Both QEMU backends carry
each Ethernet frame as a 4-byte big-endian length and the frame; a frame of EtherType 0x88B5
carries a piece of the protocol byte stream, so the frame layer above is the same as on a
serial port. QEMU hands a whole frame to the emulated controller at once, where its UART takes
one byte per guest read: that is what makes this link fast on the emulated board.
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import time

from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError

ETH_TYPE = 0x88B5
MAX_PAYLOAD = 1500
# to the firmware's locally administered address, from ours; the firmware listens to all
_HEADER = bytes.fromhex("024e46000001" "024e46000002") + struct.pack(">H", ETH_TYPE)
_LEN = struct.Struct(">I")


class QemuEthLink:
    """A `ByteLink` over QEMU's socket network backend (see the module docstring)."""

    def __init__(
        self, address: str | tuple[str, int], name: str = "", connect_timeout_s: float = 5.0
    ) -> None:
        """`address`: a Unix socket path (`-netdev stream,...,addr.type=unix`, what the
        launcher uses) or (host, port) of `-nic socket,listen=HOST:PORT`."""
        unix = isinstance(address, str)
        where = address if unix else f"{address[0]}:{address[1]}"
        self.name = name or f"qemu-eth://{where}"
        try:
            if unix:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                self._sock.settimeout(connect_timeout_s)
                self._sock.connect(address)
            else:
                self._sock = socket.create_connection(address, timeout=connect_timeout_s)
        except OSError as exc:
            raise ChipConnectionError(f"cannot connect to {self.name}: {exc}") from None
        if not unix:
            # QEMU does not set TCP_NODELAY on its side, so a reply sent while the previous
            # one is unacknowledged waits for our delayed ACK (~40 ms): a Unix socket has no
            # such wait, over TCP only pipelined requests suffer.
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.setblocking(False)
        self._poll = select.poll()
        self._poll.register(self._sock.fileno(), select.POLLIN)
        self._stream = bytearray()  # received bytes not yet parsed into frames

    def write(self, data: bytes) -> None:
        if len(data) <= MAX_PAYLOAD:  # the usual request: one frame
            out = _LEN.pack(len(_HEADER) + len(data)) + _HEADER + data
        else:
            parts = [data[i : i + MAX_PAYLOAD] for i in range(0, len(data), MAX_PAYLOAD)]
            out = b"".join(_LEN.pack(len(_HEADER) + len(p)) + _HEADER + p for p in parts)
        view = memoryview(out)
        try:
            while view:
                try:
                    view = view[self._sock.send(view) :]
                except BlockingIOError:
                    select.select([], [self._sock], [], 1.0)
        except OSError as exc:
            raise ChipConnectionError(
                f"lost the connection to the board on {self.name}: {exc}"
            ) from None

    def _payloads(self) -> bytes:
        """Our frames' payloads among the complete frames received so far."""
        buf = self._stream
        out = bytearray()
        pos = 0
        while len(buf) - pos >= 4:
            (n,) = _LEN.unpack_from(buf, pos)
            if len(buf) - pos - 4 < n:
                break
            frame = buf[pos + 4 : pos + 4 + n]
            if n > 14 and frame[12:14] == _HEADER[12:14]:
                out += frame[14:]
            pos += 4 + n
        del buf[:pos]
        return bytes(out)

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        deadline = time.monotonic() + timeout_s
        ms = max(0, int(timeout_s * 1000 + 0.999))
        while True:
            if not self._poll.poll(ms):
                return b""
            try:
                chunk = self._sock.recv(65536)
            except BlockingIOError:
                continue
            except OSError as exc:
                raise ChipConnectionError(
                    f"lost the connection to the board on {self.name}: {exc}"
                ) from None
            if not chunk:
                raise ChipConnectionError(f"the board on {self.name} closed the connection")
            self._stream += chunk
            data = self._payloads()
            if data:
                return data
            # only a frame not of ours, or the start of one: wait on for what is left
            ms = max(0, int((deadline - time.monotonic()) * 1000 + 0.999))

    def discard_input(self) -> None:
        with contextlib.suppress(OSError):
            while self._poll.poll(0):
                if not self._sock.recv(65536):
                    break
        self._stream.clear()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.close()


def parse_address(url: str) -> str | tuple[str, int]:
    """`qemu-eth:///path/to.sock` → the path; `qemu-eth://HOST:PORT` → (HOST, PORT)."""
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    if not parts.netloc and parts.path:
        return parts.path
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None:
        raise ConfigError(
            f"no socket path or host:port in {url!r} (expected qemu-eth:///path/to/eth.sock "
            "or qemu-eth://127.0.0.1:5555)"
        )
    return parts.hostname, port
