"""Stop-and-wait requests over a frame channel, with PROTOCOL.md section 3's retry rules.

Every new request gets the next sequence number; a retry re-sends the *identical* frame, so the
firmware recognises it (same seq and CRC) and answers from its cache instead of applying a
pulse frame twice. Replies to other sequence numbers (late answers to earlier tries) are
dropped; a garbled reply or a firmware complaint about a garbled request triggers an immediate
re-send instead of a wait for the timeout.
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass

from neuroflow_hil.driver.errors import ChipConnectionError
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.codec import ErrorCode, FrameError, MsgType
from neuroflow_hil.protocol.errors import BusyError, firmware_error
from neuroflow_hil.protocol.framing import DELIMITER, FrameChannel, encode_frame

# Firmware complaints (with the untrusted seq) about a request it could not read.
_GARBLED = (ErrorCode.FRAMING, ErrorCode.BAD_CRC, ErrorCode.BAD_LENGTH)


@dataclass
class LinkStats:
    requests: int = 0
    sends: int = 0  # first sends plus re-sends
    timeouts: int = 0
    garbled_replies: int = 0  # frames that failed CRC/length/version checks here
    garbled_requests: int = 0  # firmware said it could not read what we sent
    stale_replies: int = 0
    busy: int = 0
    out_of_order: int = 0  # pipelined frames refused with ORDER (their predecessor had not run)


class ProtocolClient:
    """Requests and replies; one outstanding request at a time (a lock guards the channel)."""

    def __init__(
        self,
        channel: FrameChannel,
        timeout_s: float = 0.05,
        retries: int = 5,
        name: str = "board",
        cols: int = 0,
    ) -> None:
        self.channel = channel
        self.timeout_s = timeout_s
        self.retries = retries
        self.name = name
        self.cols = cols
        # How long a board that keeps answering BUSY is waited for, at least (see request).
        self.busy_limit_s = 2.0
        self.stats = LinkStats()
        self.lock = threading.RLock()
        self.last_activity = time.monotonic()
        self._seq = random.randrange(codec.SEQ_MODULO)

    def request(
        self, type_: int, payload: bytes = b"", op_time_s: float = 0.0, reply_len: int = 0
    ) -> codec.Frame:
        """Send one request and return its OK reply; raise a `FirmwareError` for an ERROR reply
        and `ChipConnectionError` when no valid reply comes after every retry.

        `reply_len` (the OK reply's payload size, when known) lets the link gather the reply
        in one wake-up."""
        with self.lock:
            seq = self._seq
            self._seq = codec.next_seq(seq)
            # The leading delimiter flushes whatever half frame the firmware still holds.
            wire = DELIMITER + encode_frame(codec.encode(type_, seq, payload))
            want = type_ | codec.REPLY_BIT
            stats = self.stats
            stats.requests += 1
            wait_s = self.timeout_s + op_time_s
            channel = self.channel
            tries = self.retries + 1
            # decoded size + COBS code byte + delimiter: a lower bound of the wire size
            expect = codec.OVERHEAD + reply_len + 2 if reply_len else 0
            attempt = 0
            busy_until: float | None = None
            silent = 0  # tries that got no answer at all
            started = time.monotonic()
            while attempt < tries:
                attempt += 1
                channel.send_raw(wire)
                stats.sends += 1
                # Each silent try doubles the wait (up to 16x): a lost frame is re-sent soon,
                # a board stalled by a loaded host (an emulator descheduled for a second) is
                # still waited for before it is called gone.
                try_s = wait_s * min(1 << min(silent, 4), 16)
                deadline = time.monotonic() + try_s
                while True:
                    body = channel.recv(deadline - time.monotonic(), expect)
                    if body is None:
                        stats.timeouts += 1
                        silent += 1
                        break
                    try:
                        reply = codec.decode(body)
                    except FrameError:
                        stats.garbled_replies += 1
                        break  # likely our reply, damaged: ask again at once
                    if reply.type == MsgType.ERROR:
                        try:
                            err = codec.parse_error(reply.payload)
                        except FrameError:
                            stats.garbled_replies += 1
                            break
                        if reply.seq == codec.SEQ_UNTRUSTED and err.code in _GARBLED:
                            stats.garbled_requests += 1
                            break
                        if reply.seq != seq:
                            stats.stale_replies += 1
                            if busy_until is not None:
                                break  # the earlier operation ended: the board is free
                            continue
                        if err.code == ErrorCode.BUSY:
                            # The board is alive and running something: this request itself
                            # (a retry of a long sweep; its reply comes when it ends) or one
                            # given up on earlier (BUSY is not cached: the same frame runs once
                            # the board is free). Either way listen on, then re-send, without
                            # spending a try; only the total time is bounded.
                            stats.busy += 1
                            now = time.monotonic()
                            if busy_until is None:
                                busy_until = now + max(self.busy_limit_s, 10 * wait_s)
                            if now >= busy_until:
                                self.last_activity = now
                                raise BusyError(err, self.cols)
                            attempt -= 1
                            # not sooner than 20 ms: each re-send costs the busy board time
                            deadline = min(now + max(wait_s, 0.02), busy_until)
                            continue
                        self.last_activity = time.monotonic()
                        raise firmware_error(err, self.cols)
                    if reply.seq != seq or reply.type != want:
                        stats.stale_replies += 1
                        if busy_until is not None:
                            break  # the earlier operation ended: the board is free
                        continue
                    self.last_activity = time.monotonic()
                    return reply
            self.last_activity = time.monotonic()
            raise ChipConnectionError(
                f"the board on {self.name} did not answer {MsgType(type_).name} "
                f"in {tries} tries over {time.monotonic() - started:.2f} s: unplugged, powered off "
                "or not running the neuroflow firmware?"
            )
