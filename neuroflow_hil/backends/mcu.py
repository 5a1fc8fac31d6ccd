"""`McuChip` — the board's MCU firmware over any byte link (PROTOCOL.md v1).

URLs (pyserial's, so anything `serial.serial_for_url` opens works):

    serial:///dev/ttyACM0        USB CDC or UART (a pty path of the host-port firmware too)
    socket://127.0.0.1:5555      TCP, e.g. the firmware under QEMU
    rfc2217://host:port          a networked serial server

Options: `board` (board name or file; default the board the firmware names), `timeout`
(seconds of the first try, default 0.05, plus the operation's own time; each silent re-send
waits twice as long, up to 16x), `retries` (re-sends of one request, default 5), `heartbeat`
(1/0, keep the firmware watchdog fed while idle, default 1), `baud` (default 921600),
`window` (most pulse frames `pulse_and_read_many` keeps in flight, default what the firmware
announces; 1 sends one at a time), `faults` (test the link's recovery:
`corrupt=0.01,drop=0.001,duplicate=0,delay=0,seed=3` injects seeded byte faults both ways,
see `protocol/faults.py`).

At open the driver says HELLO (which also clears the firmware's retry cache), reads the limits
the firmware enforces (INFO) and refuses to run unless they are at least as strict as the host
board file's; the stricter of the two is what the host-side checks then use.
"""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import asdict, replace
from typing import Any
from urllib.parse import urlsplit

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.boards import Board, Limits, load_board
from neuroflow_hil.driver.chip import Chip, ChipInfo
from neuroflow_hil.driver.errors import ChipConnectionError, ChipError, ConfigError
from neuroflow_hil.driver.registry import query_params
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.client import ProtocolClient
from neuroflow_hil.protocol.codec import ErrorCode, Hello, Info, MsgType
from neuroflow_hil.protocol.errors import (
    AbortedError,
    FirmwareError,
    InterlockError,
    ProtocolMismatchError,
)
from neuroflow_hil.protocol.faults import FaultyLink, parse_faults
from neuroflow_hil.protocol.framing import FrameChannel
from neuroflow_hil.protocol.link import ByteLink, open_serial_link
from neuroflow_hil.protocol.pipeline import run_stream

DEFAULT_TIMEOUT_S = 0.05
DEFAULT_RETRIES = 5
DEFAULT_BAUD = 921_600
# Wall time one sweep point may take besides its dwell, for the reply timeout: a real board's
# conversion and gain search, an emulated board's bridge round trips (slow under load).
POINT_COST_S = 0.002
EMULATED_POINT_COST_S = 0.02
URL_OPTIONS: dict[str, type] = {
    "board": str, "timeout": float, "retries": int, "heartbeat": int, "baud": int,
    "faults": str, "window": int,
}


class FrameAccountingError(ChipError):
    """The firmware's applied-frame counter moved by other than one for one pulse frame."""


def serial_target(url: str) -> str:
    """What pyserial opens for a chip URL: a device path or pyserial's own URL, no options."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme == "serial":
        path = parts.netloc + parts.path
        if not path:
            raise ConfigError(f"no serial device in {url!r} (expected serial:///dev/ttyACM0)")
        return path
    if not parts.netloc:
        raise ConfigError(f"no host:port in {url!r} (expected {scheme}://127.0.0.1:5555)")
    return f"{scheme}://{parts.netloc}"


def check_limits(fw: Info, board: Board) -> Limits:
    """Refuse firmware limits looser than the board file's; return the stricter set of both."""
    b = board.limits
    fw_lim = {
        "vgs_max_abs_v": fw.vgs_max_mv / 1e3,
        "read_vgs_max_abs_v": fw.read_vgs_max_mv / 1e3,
        "vds_min_v": fw.vds_min_mv / 1e3,
        "vds_max_v": fw.vds_max_mv / 1e3,
        "pulse_width_min_s": fw.width_min_us / 1e6,
        "pulse_width_max_s": fw.width_max_us / 1e6,
        "compliance_a": float(fw.compliance_a),
        "duty_cycle_max": fw.duty_ppm / 1e6,
        "watchdog_timeout_s": fw.watchdog_ms / 1e3,
    }
    # Which way is stricter, and how much the wire units' rounding may differ (mV, us, ppm).
    lower_is_stricter = {
        "vgs_max_abs_v": 5e-4, "read_vgs_max_abs_v": 5e-4, "vds_max_v": 5e-4,
        "pulse_width_max_s": 5e-7, "compliance_a": 1e-7 * b.compliance_a,
        "duty_cycle_max": 5e-7, "watchdog_timeout_s": 5e-4,
    }
    higher_is_stricter = {"vds_min_v": 5e-4, "pulse_width_min_s": 5e-7}
    looser = []
    for key, tol in lower_is_stricter.items():
        if fw_lim[key] > getattr(b, key) + tol:
            looser.append(f"{key} {fw_lim[key]:g} > {getattr(b, key):g}")
    for key, tol in higher_is_stricter.items():
        if fw_lim[key] < getattr(b, key) - tol:
            looser.append(f"{key} {fw_lim[key]:g} < {getattr(b, key):g}")
    if looser:
        where = board.path or board.name
        raise ConfigError(
            f"the firmware enforces looser limits than the board file {where}: "
            + "; ".join(looser) + " (flash firmware built for this board)"
        )
    strict = {
        k: (min if k in lower_is_stricter else max)(fw_lim[k], getattr(b, k)) for k in fw_lim
    }
    return Limits(**strict)


class McuChip(Chip):
    scheme = "serial"

    def __init__(
        self,
        link: ByteLink,
        url: str,
        board: str | Board | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
        heartbeat: bool = True,
        window: int | None = None,
    ) -> None:
        if not timeout_s > 0 or retries < 0 or (window is not None and window < 1):
            link.close()
            raise ConfigError(
                "timeout must be positive, retries 0 or more and window 1 or more, got "
                f"{timeout_s!r}, {retries!r}, {window!r}"
            )
        self.link = link
        # A lost delimiter shows as silence inside a frame; give that up well before the timeout.
        self.channel = FrameChannel(link, gap_s=min(0.02, timeout_s / 2))
        self.client = ProtocolClient(self.channel, timeout_s, retries, name=link.name)
        self._hb_thread: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self._unconfirmed = 0  # pulse frames whose request failed: applied or not, unknown
        # PULSE_READ_UNIFORM (protocol 1 revision d) for frames with one width; off once an
        # older firmware has said it does not know the type.
        self.uniform_pulse_read = True
        try:
            self.hello = self._hello()
            self.fw_info = codec.parse_info(self.client.request(MsgType.INFO).payload)
            host_board = board if isinstance(board, Board) else self._host_board(board)
            if (host_board.rows, host_board.cols) != (self.hello.rows, self.hello.cols):
                raise ConfigError(
                    f"the firmware drives a {self.hello.rows}x{self.hello.cols} array, the board "
                    f"file {host_board.name!r} says {host_board.rows}x{host_board.cols}"
                )
            limits = check_limits(self.fw_info, host_board)
            super().__init__(url, replace(host_board, limits=limits))
            self._n = self.hello.rows * self.hello.cols
            self._readout_len = 4 + 5 * self._n
            self.client.cols = self.hello.cols
            self.frames_applied = self.status().frames_applied
        except BaseException:
            link.close()
            raise
        self.max_sweep_points = self.hello.max_payload // 5
        # Frames in flight for pulse_and_read_many (protocol 1 revision e); 1 = one at a time.
        self.window = min(window or self.hello.window, self.hello.window)
        if heartbeat:
            self._start_heartbeat()

    # ----- construction -------------------------------------------------------------------
    @classmethod
    def from_url(cls, url: str) -> McuChip:
        opts = query_params(url, URL_OPTIONS)
        link = open_serial_link(serial_target(url), int(opts.get("baud", DEFAULT_BAUD)))
        return cls.open_link(link, url, opts)

    @classmethod
    def open_link(cls, link: ByteLink, url: str, opts: dict[str, Any] | None = None) -> McuChip:
        opts = opts or {}
        if opts.get("faults"):
            try:
                rates, seed = parse_faults(str(opts["faults"]))
            except ValueError as exc:
                link.close()
                raise ConfigError(f"option 'faults' in {url!r}: {exc}") from None
            link = FaultyLink(link, rates, seed)
        return cls(
            link,
            url,
            board=opts.get("board"),  # type: ignore[arg-type]
            timeout_s=float(opts.get("timeout", DEFAULT_TIMEOUT_S)),
            retries=int(opts.get("retries", DEFAULT_RETRIES)),
            heartbeat=bool(opts.get("heartbeat", 1)),
            window=int(opts["window"]) if "window" in opts else None,
        )

    def _hello(self) -> Hello:
        self.channel.discard()
        try:
            reply = self.client.request(MsgType.HELLO)
        except ChipConnectionError:
            raise ChipConnectionError(
                f"no neuroflow firmware answers on {self.link.name} (no HELLO reply): check the "
                "cable, the port and that the board is powered"
            ) from None
        hello = codec.parse_hello(reply.payload)
        if hello.protocol_version != codec.PROTOCOL_VERSION:
            raise ConfigError(
                f"the firmware speaks protocol version {hello.protocol_version}, this driver "
                f"{codec.PROTOCOL_VERSION}: update one of them"
            )
        return hello

    def _host_board(self, name: str | None) -> Board:
        try:
            return load_board(name or self.hello.board)
        except ConfigError as exc:
            if name:
                raise
            raise ConfigError(
                f"the firmware reports board {self.hello.board!r}, which has no board file here "
                f"({exc}); pass ?board=NAME_OR_FILE"
            ) from None

    # ----- heartbeat ----------------------------------------------------------------------
    def _start_heartbeat(self) -> None:
        period = self.fw_info.watchdog_ms / 1e3 / 4

        def beat() -> None:
            client = self.client
            while not self._hb_stop.wait(period / 2):
                if time.monotonic() - client.last_activity < period:
                    continue
                if not client.lock.acquire(blocking=False):
                    continue  # a request is running: that feeds the watchdog
                try:
                    client.request(MsgType.HEARTBEAT)
                except ChipError:
                    pass  # the next real request reports the failure to its caller
                finally:
                    client.lock.release()

        self._hb_thread = threading.Thread(target=beat, name=f"heartbeat {self.link.name}",
                                           daemon=True)
        self._hb_thread.start()

    def _stop_heartbeat(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2)
            self._hb_thread = None

    # ----- extra operations ---------------------------------------------------------------
    def status(self) -> codec.Status:
        """The firmware's counters and flags (frames applied, watchdog trips, errors...)."""
        self._check_open()
        return codec.parse_status(self.client.request(MsgType.STATUS).payload)

    def set_vds(self, vds_v: float) -> None:
        self._check_open()
        self._check_vds(vds_v)
        self.client.request(MsgType.SET_VDS, codec.set_vds(codec.mv(vds_v)))

    # ----- hooks --------------------------------------------------------------------------
    def _info(self) -> ChipInfo:
        h, i = self.hello, self.fw_info
        return ChipInfo(
            backend="mcu",
            url=self.url,
            rows=self.shape[0],
            cols=self.shape[1],
            board=self.board.name,
            limits=self.limits,
            firmware_version=h.firmware_version,
            serial=f"{h.serial:08X}" if h.serial else "",
            extra={
                "link": self.link.name,
                "firmware_board": h.board,
                "virtual_time": h.virtual_time,
                "max_payload": h.max_payload,
                "adc_bits": i.adc_bits,
                "tia_gains_ohm": list(i.gain_ohm),
                "status": asdict(self.status()),
            },
        )

    def _longest(self, widths: NDArray[np.float64]) -> float:
        """An upper bound of the frame's duration, for the reply timeout (cells without a
        pulse may carry any width; the board limit bounds the real ones)."""
        return min(float(widths.max()), self.limits.pulse_width_max_s)

    def _account(self, frames_applied: int, pulses: int) -> None:
        delta = (frames_applied - self.frames_applied) & 0xFFFFFFFF
        self.frames_applied = frames_applied
        # A request that raised may still have been applied (e.g. only its reply was lost);
        # the caller was told, so those frames may show up here without being an error.
        if not pulses <= delta <= pulses + self._unconfirmed:
            self._unconfirmed = 0
            raise FrameAccountingError(
                f"the board's applied-frame counter moved by {delta} for {pulses} pulse "
                "frame(s): a pulse frame was lost or applied twice"
            )
        self._unconfirmed = 0

    def _pulse_request(
        self, type_: int, payload: bytes, op_time_s: float, reply_len: int
    ) -> codec.Frame:
        try:
            return self.client.request(type_, payload, op_time_s, reply_len)
        except (ChipConnectionError, AbortedError):
            self._unconfirmed += 1
            raise
        except InterlockError as exc:
            if exc.reply.code == ErrorCode.COMPLIANCE:
                self._unconfirmed += 1  # applied, then the read tripped the compliance
            raise

    def _apply_pulses(self, amps: NDArray[np.float64], widths: NDArray[np.float64]) -> None:
        reply = self._pulse_request(
            MsgType.PULSE, codec.pulse_frame_si(amps, widths), self._longest(widths), 8
        )
        self._account(codec.parse_pulse_reply(reply.payload).frames_applied, 1)

    def _readout(self, payload: bytes, pulses: int) -> NDArray[np.float64]:
        # codec.parse_readout without the range bytes and the dataclass: once per frame
        if len(payload) != self._readout_len:
            codec.parse_readout(payload, self._n)  # raises, naming the sizes
        self._account(int.from_bytes(payload[:4], "little"), pulses)
        cur = np.frombuffer(payload, dtype="<f4", count=self._n, offset=4)
        return cur.astype(np.float64).reshape(self.shape)

    def _read_currents(self, vds_v: float, vgs_v: float) -> NDArray[np.float64]:
        bias = codec.read_bias(codec.mv(vds_v), codec.mv(vgs_v))
        reply = self.client.request(MsgType.READ, bias, reply_len=self._readout_len)
        return self._readout(reply.payload, 0)

    def _pulse_and_read(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> NDArray[np.float64]:
        if self.uniform_pulse_read:
            # One width for every pulsed cell (the usual frame): the compact message, 2 bytes
            # a cell instead of 6, which is what an emulated UART pays for byte by byte.
            mv = np.rint(amps * 1e3).astype("<i2")
            if widths is self._last_widths:  # a scalar width, as the base class keeps it
                us: int | None = int(np.rint(self._last_width * 1e6))
                longest = min(self._last_width, self.limits.pulse_width_max_s)
            else:
                us = codec.uniform_width_us(mv, np.rint(widths * 1e6).astype(np.int64))
                longest = self._longest(widths)
            if us is not None:
                payload = codec.pulse_read_uniform(codec.mv(vds_v), codec.mv(vgs_v), us, mv)
                try:
                    reply = self._pulse_request(
                        MsgType.PULSE_READ_UNIFORM, payload, longest, self._readout_len
                    )
                except ProtocolMismatchError as exc:
                    if exc.reply.code != ErrorCode.UNKNOWN_TYPE:
                        raise
                    self.uniform_pulse_read = False  # older firmware: nothing was applied
                else:
                    return self._readout(reply.payload, 1)
        payload = codec.read_bias(codec.mv(vds_v), codec.mv(vgs_v)) + codec.pulse_frame_si(
            amps, widths
        )
        reply = self._pulse_request(
            MsgType.PULSE_READ, payload, self._longest(widths), self._readout_len
        )
        return self._readout(reply.payload, 1)

    def _stream_payloads(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> tuple[int, list[bytes], float]:
        """The request type, one payload per frame and the longest pulse of a frame."""
        n = amps.shape[0]
        mv = np.rint(amps.reshape(n, -1) * 1e3).astype("<i2")
        vds, vgs = codec.mv(vds_v), codec.mv(vgs_v)
        us: int | None
        if widths is self._last_widths:  # a scalar width, as the base class keeps it
            us = int(np.rint(self._last_width * 1e6))
            longest = min(self._last_width, self.limits.pulse_width_max_s)
        else:
            cell_us = np.rint(widths.ravel() * 1e6).astype(np.int64)
            us = codec.uniform_width_us((mv != 0).any(axis=0), cell_us)
            longest = self._longest(widths)
        if us is not None and self.uniform_pulse_read:
            head = codec.pulse_read_uniform(vds, vgs, us, mv[:0].ravel())
            return MsgType.PULSE_READ_UNIFORM, [head + row.tobytes() for row in mv], longest
        per_cell = np.rint(widths.ravel() * 1e6).astype("<u4")
        cell_w = np.where(mv != 0, per_cell, 0).astype("<u4")
        head = codec.read_bias(vds, vgs)
        return (
            MsgType.PULSE_READ,
            [head + a.tobytes() + w.tobytes() for a, w in zip(mv, cell_w, strict=True)],
            longest,
        )

    def _pulse_and_read_many(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> NDArray[np.float64]:
        n = amps.shape[0]
        if self.window <= 1 or n == 1:
            return super()._pulse_and_read_many(amps, widths, vds_v, vgs_v)
        type_, payloads, longest = self._stream_payloads(amps, widths, vds_v, vgs_v)
        outcome = run_stream(self.client, type_, payloads, self.window, self._readout_len, longest)
        m = len(outcome.replies)
        err = outcome.error
        out = np.empty((m, *self.shape))
        if m:
            raw = np.frombuffer(b"".join(outcome.replies), dtype=np.uint8)
            raw = raw.reshape(m, self._readout_len)
            counts = raw[:, :4].copy().view("<u4").ravel().astype(np.int64)
            out[:] = raw[:, 4 : 4 + 4 * self._n].copy().view("<f4").reshape(m, *self.shape)
            self._account(int(counts[0]), 1)
            steps = np.diff(counts) % (1 << 32)
            self.frames_applied = int(counts[-1])
            if (steps != 1).any():
                k = int(np.flatnonzero(steps != 1)[0])
                raise FrameAccountingError(
                    f"the board's applied-frame counter moved by {int(steps[k])} between frames "
                    f"{k} and {k + 1} of a stream: a pulse frame was lost or applied twice"
                )
        if err is None:
            return out
        self._unconfirmed += outcome.unconfirmed
        if isinstance(err, AbortedError) or (
            isinstance(err, InterlockError) and err.reply.code == ErrorCode.COMPLIANCE
        ):
            self._unconfirmed += 1  # the failing frame itself may have been applied
        if isinstance(err, (FirmwareError, ChipConnectionError)):
            # the readouts of the frames that were applied before it, for a caller that wants them
            err.readouts = out  # type: ignore[attr-defined]
        raise err

    def _sweep_transfer(
        self, cell: tuple[int, int], vgs: NDArray[np.float64], vds_v: float, dwell_s: float
    ) -> NDArray[np.float64]:
        mv = codec.volts_to_mv(vgs)
        vds_mv = codec.mv(vds_v)
        dwell_us = int(codec.seconds_to_us(dwell_s))
        out = np.empty(mv.size)
        step = self.max_sweep_points
        # Virtual-time boards skip the dwell but pay a bridge exchange per point.
        per_point_s = (
            EMULATED_POINT_COST_S if self.hello.virtual_time else dwell_s + POINT_COST_S
        )
        for start in range(0, mv.size, step):
            part = mv[start : start + step]
            reply = self.client.request(
                MsgType.SWEEP,
                codec.sweep(cell[0], cell[1], vds_mv, dwell_us, part),
                part.size * per_point_s,
            )
            out[start : start + part.size] = codec.parse_sweep_reply(reply.payload, part.size)[0]
        return out

    def _wait(self, seconds: float) -> None:
        self.client.request(MsgType.WAIT, codec.wait(int(codec.seconds_to_us(seconds))))
        if not self.hello.virtual_time:
            # A real board's gates simply sit at 0 V; the heartbeat thread keeps it fed.
            time.sleep(seconds)

    def _safe(self) -> None:
        self.client.request(MsgType.SAFE)

    def _close(self) -> None:
        self._stop_heartbeat()
        with contextlib.suppress(ChipError):
            self.link.close()
