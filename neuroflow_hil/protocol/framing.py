"""COBS framing over a byte link: every frame ends with 0x00, so a receiver resynchronises at the
next delimiter after any garbage (a corrupted, dropped or inserted byte costs one frame, never
the stream)."""

from __future__ import annotations

from time import monotonic

from cobs import cobs

from neuroflow_hil.protocol.link import ByteLink

DELIMITER = b"\x00"


def encode_frame(body: bytes) -> bytes:
    """COBS-encode `body` and append the delimiter."""
    return cobs.encode(body) + DELIMITER


def decode_frame(encoded: bytes) -> bytes:
    """Undo `encode_frame` for one frame without its delimiter; raises `cobs.DecodeError`."""
    return cobs.decode(encoded)


class FrameChannel:
    """Send and receive whole frames (COBS-decoded bodies) over a `ByteLink`.

    `max_encoded` bounds the bytes kept while waiting for a delimiter, so a stream of garbage
    without zeros cannot grow the buffer. `gap_s` is the longest silence tolerated inside a
    frame: a frame whose delimiter was lost would otherwise swallow the next reply.
    """

    def __init__(self, link: ByteLink, max_encoded: int = 4096, gap_s: float = 0.02) -> None:
        self.link = link
        self.max_encoded = max_encoded
        self.gap_s = gap_s
        self._buf = bytearray()
        self.bad_frames = 0  # frames that were not valid COBS or were cut short

    def send(self, body: bytes) -> None:
        self.link.write(encode_frame(body))

    def send_raw(self, data: bytes) -> None:
        """Bytes as they are, e.g. a lone delimiter to flush a half-received frame."""
        self.link.write(data)

    def discard(self) -> None:
        """Forget everything received so far (before a new session)."""
        self._buf.clear()
        self.link.discard_input()

    def recv_all(self, timeout_s: float, expect: int = 0) -> list[bytes] | None:
        """Every frame body that has arrived (at least one; b"" for each damaged one), in
        order; None when nothing arrived in time. One call per wake-up of the link instead of
        one per frame, for a pipelined stream whose replies arrive several at a time."""
        buf = self._buf
        if timeout_s <= 0:  # no waiting: whatever the link holds now
            if buf.find(0) < 0:
                chunk = self.link.read_some(0.0, 1)
                if chunk:
                    buf += chunk
                if buf.find(0) < 0:
                    return None
            out = []
        elif buf.find(0) < 0:
            body = self.recv(timeout_s, expect)
            if body is None:
                return None
            out = [body]
            if buf.find(0) < 0:
                return out
        else:
            out = []
        # everything up to the last delimiter, in one split
        end = buf.rfind(0)
        parts = bytes(buf[:end]).split(b"\x00")
        del buf[: end + 1]
        decode = cobs.decode
        for encoded in parts:
            if encoded:
                try:
                    out.append(decode(encoded))
                except cobs.DecodeError:
                    self.bad_frames += 1
                    out.append(b"")
        return out

    def recv(self, timeout_s: float, expect: int = 0) -> bytes | None:
        """The next frame body; b"" for a damaged one (invalid COBS, overlong, or cut short by
        silence), so the caller can ask again at once; None when nothing arrived in time.

        `expect` (optional) is the encoded size of the reply the caller hopes for; a link may
        then wait for that many bytes at once (each wake-up costs CPU), so a shorter frame, such
        as an error reply, can come through a few milliseconds late, never lost."""
        buf = self._buf
        deadline = monotonic() + timeout_s
        while True:
            end = buf.find(0)
            while end >= 0:
                encoded = bytes(buf[:end])
                del buf[: end + 1]
                if encoded:
                    try:
                        return cobs.decode(encoded)
                    except cobs.DecodeError:
                        self.bad_frames += 1
                        return b""
                end = buf.find(0)
            if len(buf) > self.max_encoded:
                buf.clear()
                self.bad_frames += 1
                return b""
            left = deadline - monotonic()
            if left <= 0:
                return None
            if buf:
                chunk = self.link.read_some(min(left, self.gap_s), max(1, expect - len(buf)))
            else:
                chunk = self.link.read_some(left, max(1, expect))
            if chunk:
                buf += chunk
            elif buf:
                # Silence in the middle of a frame: its delimiter was lost on the way.
                buf.clear()
                self.bad_frames += 1
                return b""
