"""A test-side client of the analog bridge (firmware/BRIDGE.md) on a TCP port: it frames
requests as the firmware's C client does, written apart from the bridge's own parser so the
tests check one against the other."""

from __future__ import annotations

import socket


def dac_word(ch: int, volts: float, lo: float, hi: float) -> bytes:
    """The LTC2664-style write-and-update word putting `volts` (span lo..hi) on channel `ch`."""
    code = min(0xFFFF, round((volts - lo) / (hi - lo) * 65536))
    return bytes([0x40 + ch, code >> 8, code & 0xFF])


class BridgeClient:
    """Frames: tag (op << 4 | dev), payload length, varint time delta (ns), payload."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def send(self, op: int, dev: int, payload: bytes = b"", dt_ns: int = 0) -> None:
        varint = bytearray()
        while True:
            b, dt_ns = dt_ns & 0x7F, dt_ns >> 7
            varint.append(b | (0x80 if dt_ns else 0))
            if not dt_ns:
                break
        self.sock.sendall(bytes([op << 4 | dev, len(payload)]) + varint + payload)

    def exact(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("the bridge closed the connection")
            buf += chunk
        return buf

    def answer(self) -> tuple[int, bytes]:
        """The next answer frame: (tag, payload)."""
        tag, n = self.exact(2)
        return tag, self.exact(n)

    def reply(self) -> bytes:
        """The next answer frame's payload."""
        return self.answer()[1]
