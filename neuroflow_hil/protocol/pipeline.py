"""Pipelined pulse frames (PROTOCOL.md section 3a): up to `window` requests in flight.

The first request of a stream is an ordinary one, every further one carries the STREAM bit: the
firmware runs it only right after its predecessor, so a lost request never lets a later one run
first, and it answers strictly in arrival order. Its retry cache holds the last `window` replies,
so re-sending any request of the window gets the original reply back without applying the frame
again. What this side has to do is keep the window full and re-send, oldest first, what was not
answered:

- a reply for a later send than the oldest one outstanding means the sends before it got no
  reply (the request or its reply was lost): those frames are re-sent;
- `ORDER` (its predecessor had not run) and `BUSY` (the firmware's queue was full) mean the frame
  did not run: re-sent;
- silence for the reply timeout: every unanswered frame is re-sent (the wait doubles on each
  silent try, as in `client.ProtocolClient`).

Any other error reply for frame k ends the stream at k: the replies of the frames before k are
collected, and nothing after k has run (the firmware refuses it with `ORDER`).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from zlib import crc32

from neuroflow_hil.driver.errors import ChipConnectionError, ChipError
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.client import ProtocolClient
from neuroflow_hil.protocol.codec import REPLY_BIT, SEQ_MODULO, STREAM_BIT, ErrorCode, FrameError
from neuroflow_hil.protocol.errors import firmware_error
from neuroflow_hil.protocol.framing import DELIMITER, encode_frame

_ERROR = codec.MsgType.ERROR
_UNTRUSTED = codec.SEQ_UNTRUSTED
_OVERHEAD = codec.OVERHEAD
_HEADER = codec.HEADER_SIZE
_VERSION = codec.PROTOCOL_VERSION
_NOT_RUN = (ErrorCode.ORDER, ErrorCode.BUSY)


@dataclass
class StreamOutcome:
    """The OK reply payloads of frames 0..len(replies)-1, in order; `error` is what stopped the
    stream at frame len(replies) (None if every frame was answered). `unconfirmed` frames after
    those may or may not have run (the link gave up on them)."""

    replies: list[bytes]
    error: ChipError | None = None
    unconfirmed: int = 0


def run_stream(
    client: ProtocolClient,
    type_: int,
    payloads: list[bytes],
    window: int,
    reply_len: int,
    op_time_s: float = 0.0,
) -> StreamOutcome:
    """Send `payloads` as one stream of `type_` requests (PULSE, PULSE_READ, PULSE_READ_UNIFORM)
    with at most `window` in flight; returns their OK replies in order."""
    with client.lock:
        try:
            return _Stream(client, type_, payloads, window, reply_len, op_time_s).run()
        finally:
            client.last_activity = time.monotonic()


class _Stream:
    def __init__(
        self,
        client: ProtocolClient,
        type_: int,
        payloads: list[bytes],
        window: int,
        reply_len: int,
        op_time_s: float,
    ) -> None:
        n = len(payloads)
        self.client = client
        self.payloads = payloads
        self.n = n
        self.window = max(1, window)
        self.type_ = type_
        self.s0 = client._seq
        client._seq = (self.s0 + n) % SEQ_MODULO
        client.stats.requests += n
        self.wires: list[bytes | None] = [None] * n
        self.plain = [False] * n  # re-headed: sent without the STREAM bit (see _on_error)
        self.plain[0] = True
        self.results: list[bytes | None] = [None] * n
        # 1: must be re-sent, its request or reply was lost (costs one of `retries` tries);
        # 2: must be re-sent, the board said it did not run (ORDER, BUSY: free, since it only
        # happens after an earlier frame's loss, which is charged to that frame)
        self.need = bytearray(n)
        self.dirty = False  # some frame needs a re-send
        self.out = bytearray(n)  # sends of the frame whose reply has not come
        self.tries = [0] * n
        self.fifo: deque[int] = deque()  # frames of the sends in flight, in send order
        self.base = 0  # oldest frame without its reply
        self.hi = 0  # frames [0, hi) have been sent at least once
        self.stop_at = n  # an error at this frame: nothing from it on is sent
        self.error: ChipError | None = None
        self.wait_s = client.timeout_s + self.window * op_time_s
        # decoded reply + COBS code byte + delimiter: what one reply needs on the wire
        self.expect = codec.OVERHEAD + reply_len + 2
        self.reply_types: tuple[int, int] = (0, 0)
        self.progress = False

    # ----- sending --------------------------------------------------------------------------
    def _wire(self, k: int) -> bytes:
        w = self.wires[k]
        if w is None:
            t = self.type_ if self.plain[k] else self.type_ | STREAM_BIT
            w = encode_frame(codec.encode(t, (self.s0 + k) % SEQ_MODULO, self.payloads[k]))
            self.wires[k] = w
        return w

    def _fill(self) -> None:
        """Re-send what needs it, oldest first, then new frames while the window has room."""
        burst = []
        fifo, need, out = self.fifo, self.need, self.out
        room = self.window - len(fifo)
        if self.dirty:
            self.dirty = False
            retries = self.client.retries
            for k in range(self.base, min(self.hi, self.stop_at)):
                if not need[k]:
                    continue
                if room <= 0:
                    self.dirty = True
                    break
                if self.results[k] is None:
                    if need[k] == 1:
                        self.tries[k] += 1
                        if self.tries[k] > retries:
                            raise self._give_up(k)
                    burst.append(k)
                    room -= 1
                need[k] = 0
        limit = min(self.stop_at, self.base + self.window)
        while room > 0 and self.hi < limit:
            burst.append(self.hi)
            self.hi += 1
            room -= 1
        if not burst:
            return
        # the leading delimiter flushes whatever half frame the firmware still holds
        data = [DELIMITER]
        for k in burst:
            data.append(self._wire(k))
            fifo.append(k)
            out[k] += 1
        self.client.stats.sends += len(burst)
        self.client.channel.send_raw(b"".join(data))

    def _give_up(self, k: int) -> ChipConnectionError:
        name = codec.MsgType(self.type_).name
        return ChipConnectionError(
            f"the board on {self.client.name} did not answer {name} frame {k} of a stream of "
            f"{self.n} in {self.tries[k] + 1} tries: unplugged, powered off or not running the "
            "neuroflow firmware?"
        )

    # ----- receiving ------------------------------------------------------------------------
    def _frame_of(self, seq: int) -> int:
        """The frame of the window with this seq, or -1 (a late reply to an older stream)."""
        k = self.base + (seq - self.s0 - self.base) % SEQ_MODULO
        return k if k < self.hi else -1

    def _answered(self, k: int, in_order: bool) -> None:
        """A reply for one send of frame k came. In order (the firmware answers in arrival
        order), the sends before the oldest send of k got none: their frames are re-sent."""
        if not self.out[k]:
            return  # a send already written off as lost (its reply came late)
        fifo, out, need, results = self.fifo, self.out, self.need, self.results
        if in_order:
            while fifo:
                j = fifo.popleft()
                out[j] -= 1
                if j == k:
                    break
                if not out[j] and results[j] is None:
                    need[j] = 1
                    self.dirty = True
        else:
            fifo.remove(k)
            out[k] -= 1

    def _lost_oldest(self) -> None:
        """A damaged reply, or the board's complaint about a damaged request: in arrival order
        it belongs to the oldest send in flight, which is written off (if it was another one's,
        the next good reply sorts that out; a re-send too many is answered from the cache)."""
        if self.fifo:
            j = self.fifo.popleft()
            self.out[j] -= 1
            if not self.out[j] and self.results[j] is None:
                self.need[j] = 1
                self.dirty = True

    def _on_error(self, k: int, err: codec.ErrorReply) -> None:
        if err.code in _NOT_RUN:
            if err.code == ErrorCode.BUSY:
                self.client.stats.busy += 1
            else:
                self.client.stats.out_of_order += 1
            # BUSY is sent at once (the frame was not queued), ORDER in turn
            self._answered(k, in_order=err.code != ErrorCode.BUSY)
            if err.code == ErrorCode.ORDER and k > 0 and self.results[k - 1] is not None:
                # Its predecessor is known to have run, yet the board says it was not the last
                # accepted request: the board ended the stream (watchdog, SAFE, restart). Frame
                # k did not run; start a new stream with it (new bytes, so never a cache hit).
                self.plain[k] = True
                self.wires[k] = None
            if not self.out[k] and self.results[k] is None and not self.need[k]:
                self.need[k] = 2
                self.dirty = True
            return
        self._answered(k, in_order=True)
        if k < self.stop_at:
            self.stop_at = k
            self.error = firmware_error(err, self.client.cols)

    def _take(self, body: bytes) -> None:
        """One received frame body."""
        stats = self.client.stats
        n = len(body)
        # the checks of codec.decode, inline: this runs once per frame
        if (
            n < _OVERHEAD
            or crc32(memoryview(body)[:-4]) != int.from_bytes(body[-4:], "little")
            or body[0] != _VERSION
            or int.from_bytes(body[4:6], "little") != n - _OVERHEAD
        ):
            stats.garbled_replies += 1
            self._lost_oldest()
            return
        type_ = body[1]
        seq = int.from_bytes(body[2:4], "little")
        err = None
        if type_ == _ERROR:
            try:
                err = codec.parse_error(body[_HEADER:-4])
            except FrameError:
                stats.garbled_replies += 1
                self._lost_oldest()
                return
            if seq == _UNTRUSTED:
                stats.garbled_requests += 1
                self._lost_oldest()
                return
        k = self._frame_of(seq)
        if k < 0 or (err is None and type_ not in self.reply_types):
            stats.stale_replies += 1
            return
        if err is not None:
            self._on_error(k, err)
            return
        self._answered(k, in_order=True)
        results = self.results
        if results[k] is None:
            results[k] = body[_HEADER:-4]
            self.progress = True
            base, n = self.base, self.n
            while base < n and results[base] is not None:
                base += 1
            self.base = base

    def run(self) -> StreamOutcome:
        client, channel, stats = self.client, self.client.channel, self.client.stats
        results, n = self.results, self.n
        silent = 0
        half = self.window // 2
        self.reply_types = (self.type_ | REPLY_BIT, self.type_ | STREAM_BIT | REPLY_BIT)
        take = self._take
        try:
            self._fill()
            deadline = time.monotonic() + self.wait_s
            per_reply_s = 0.0  # how fast replies come, smoothed
            nap_limit_s = 0.01  # bounds a nap where replies come slowly (QEMU UART, ~2.5 ms)
            last = time.perf_counter()
            while self.base < min(n, self.stop_at):
                if len(self.fifo) > 2 and per_reply_s > 0 and channel._buf.find(0) < 0:
                    # Let a few replies gather, then take what has come without waiting: each
                    # wake-up costs tens of microseconds of CPU (more when a reply trickles in
                    # byte by byte), and the frames in flight keep the board busy meanwhile
                    # (the nap leaves two of them: the board never runs dry).
                    time.sleep(min(per_reply_s * (len(self.fifo) - 2), nap_limit_s))
                    bodies = channel.recv_all(0.0)
                    if bodies is None and time.monotonic() < deadline:
                        continue
                else:
                    bodies = channel.recv_all(deadline - time.monotonic(), self.expect)
                if bodies is None:  # silence: every send in flight is written off
                    stats.timeouts += 1
                    silent += 1
                    if silent > client.retries:
                        raise self._give_up(self.base)
                    for j in self.fifo:
                        self.out[j] = 0
                        if results[j] is None:
                            self.need[j] = 1
                            self.dirty = True
                    self.fifo.clear()
                    self._fill()
                    deadline = time.monotonic() + self.wait_s * min(1 << min(silent, 4), 16)
                    continue
                self.progress = False
                for body in bodies:
                    take(body)
                if self.progress:
                    silent = 0
                    now = time.perf_counter()
                    gap = (now - last) / len(bodies)
                    if per_reply_s == 0:
                        per_reply_s = gap
                    elif self.fifo or gap < per_reply_s:
                        # Only while frames were still in flight was the board busy all along:
                        # after it ran dry the gap says how long this side napped, and letting
                        # that raise the estimate would lengthen the next nap (and so on).
                        per_reply_s = 0.8 * per_reply_s + 0.2 * gap
                    last = now
                    deadline = time.monotonic() + self.wait_s
                # top up in bursts (half a window): one write for several frames
                if self.dirty or len(self.fifo) <= half:
                    self._fill()
        except ChipConnectionError as exc:
            done = self.base
            return StreamOutcome(
                [r for r in results[:done] if r is not None], exc, self.hi - done
            )
        done = min(self.base, self.stop_at)
        return StreamOutcome(results[:done], self.error)  # type: ignore[arg-type]
