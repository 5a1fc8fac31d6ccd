"""The board wire protocol (firmware/PROTOCOL.md, version 1) as bytes: frame header and CRC,
and the payload of every message type. Pure functions, no I/O; checked byte for byte against
firmware/vectors/*.json.

Units on the wire: millivolts (i16), microseconds (u32, u64 for WAIT), amperes (f32),
little-endian throughout, cells row-major.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ChipConnectionError

PROTOCOL_VERSION = 1
HEADER = struct.Struct("<BBHH")  # version, type, seq, len
HEADER_SIZE = HEADER.size
CRC_SIZE = 4
OVERHEAD = HEADER_SIZE + CRC_SIZE
SEQ_UNTRUSTED = 0xFFFF  # firmware error replies to frames whose header cannot be trusted
SEQ_MODULO = 0xFFFF  # hosts wrap from 0xFFFE to 0x0000
REPLY_BIT = 0x80
# Revision e: set in a pulse request's type, the next frame of a pipelined stream (applied only
# right after the request with seq - 1; PROTOCOL.md section 3a).
STREAM_BIT = 0x40
CAP_VIRTUAL_TIME = 0x01
CAP_PIPELINE = 0x02


class MsgType(IntEnum):
    HELLO = 0x01
    INFO = 0x02
    SET_VDS = 0x03
    PULSE = 0x04
    READ = 0x05
    PULSE_READ = 0x06
    SWEEP = 0x07
    STATUS = 0x08
    SAFE = 0x09
    HEARTBEAT = 0x0A
    WAIT = 0x0B
    PULSE_READ_UNIFORM = 0x0C
    ERROR = 0xFF


class ErrorCode(IntEnum):
    FRAMING = 0x01
    BAD_CRC = 0x02
    BAD_LENGTH = 0x03
    VERSION = 0x04
    UNKNOWN_TYPE = 0x05
    LIMIT = 0x06
    BUSY = 0x07
    INTERLOCK = 0x08
    COMPLIANCE = 0x09
    DUTY = 0x0A
    ABORTED = 0x0B
    BAD_ARG = 0x0C
    HARDWARE = 0x0D
    ORDER = 0x0E


class Field(IntEnum):
    NONE = 0
    AMPLITUDE = 1
    WIDTH = 2
    VDS = 3
    READ_VGS = 4
    SWEEP_VGS = 5
    DWELL = 6
    CELL = 7
    DUTY = 8
    CURRENT = 9
    POINTS = 10


class FrameError(ChipConnectionError, ValueError):
    """A decoded frame that is not a valid protocol frame (length, CRC, version, a payload
    that does not fit its type): to a caller, a link that does not speak this protocol."""


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC, the zlib CRC (check value 0xCBF43926)."""
    return zlib.crc32(data)


def encode(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """A decoded frame: header, payload, CRC (COBS framing is `framing.encode_frame`)."""
    head = HEADER.pack(PROTOCOL_VERSION, type_, seq, len(payload)) + payload
    return head + zlib.crc32(head).to_bytes(4, "little")


def decode(body: bytes) -> Frame:
    """Check and split a decoded frame; raises `FrameError` naming what is wrong."""
    n = len(body)
    if n < OVERHEAD:
        raise FrameError(f"frame of {n} bytes is shorter than the {OVERHEAD}-byte minimum")
    if zlib.crc32(memoryview(body)[:-4]) != int.from_bytes(body[-4:], "little"):
        raise FrameError("CRC mismatch")
    version, type_, seq, length = HEADER.unpack_from(body)
    if version != PROTOCOL_VERSION:
        raise FrameError(f"protocol version {version}, expected {PROTOCOL_VERSION}")
    if length != n - OVERHEAD:
        raise FrameError(f"length field {length} does not match the {n - OVERHEAD}-byte payload")
    return Frame(type_, seq, bytes(body[HEADER_SIZE:-4]))


def next_seq(seq: int) -> int:
    return (seq + 1) % SEQ_MODULO


# ----- conversions to wire units -----------------------------------------------------------
def volts_to_mv(v: NDArray[np.float64] | float) -> NDArray[np.int64]:
    return np.rint(np.asarray(v, dtype=np.float64) * 1e3).astype(np.int64)


def seconds_to_us(s: NDArray[np.float64] | float) -> NDArray[np.int64]:
    return np.rint(np.asarray(s, dtype=np.float64) * 1e6).astype(np.int64)


# ----- request payloads --------------------------------------------------------------------
def pulse_frame(amp_mv: NDArray[np.int64], width_us: NDArray[np.int64]) -> bytes:
    """Section 4.3: i16 amp_mv[N] then u32 width_us[N] (0 where the amplitude is 0)."""
    amp = np.asarray(amp_mv).ravel()
    width = np.where(amp != 0, np.asarray(width_us).ravel(), 0)
    return amp.astype("<i2").tobytes() + width.astype("<u4").tobytes()


def pulse_frame_si(amps_v: NDArray[np.float64], widths_s: NDArray[np.float64]) -> bytes:
    """`pulse_frame` from volts and seconds (checked against the limits by the caller)."""
    mv = np.rint(amps_v * 1e3).astype("<i2")
    us = np.rint(widths_s * 1e6).astype("<u4")
    us[mv == 0] = 0
    return mv.tobytes() + us.tobytes()


_UNIFORM_HEAD = struct.Struct("<hhI")


def uniform_width_us(amp_mv: NDArray[np.int64], width_us: NDArray[np.int64]) -> int | None:
    """The one width of every pulsed cell (0 if none is pulsed), or None if they differ."""
    w = width_us[amp_mv != 0]
    if not w.size:
        return 0
    first = int(w[0])
    return first if (w == first).all() else None


def pulse_read_uniform(vds_mv: int, vgs_mv: int, width_us: int, amp_mv: NDArray[np.int64]) -> bytes:
    """Section 4.3a: read bias, u32 width_us (every pulsed cell), i16 amp_mv[N]."""
    return _UNIFORM_HEAD.pack(vds_mv, vgs_mv, width_us) + np.asarray(amp_mv, "<i2").tobytes()


def mv(volts: float) -> int:
    """One voltage in wire units (round half to even, like `volts_to_mv`)."""
    return int(round(volts * 1e3))


_BIAS = struct.Struct("<hh")


def read_bias(vds_mv: int, vgs_mv: int) -> bytes:
    return _BIAS.pack(vds_mv, vgs_mv)


def set_vds(vds_mv: int) -> bytes:
    return struct.pack("<h", vds_mv)


def sweep(row: int, col: int, vds_mv: int, dwell_us: int, vgs_mv: NDArray[np.int64]) -> bytes:
    pts = np.asarray(vgs_mv).ravel()
    return struct.pack("<BBhIH", row, col, vds_mv, dwell_us, pts.size) + pts.astype(
        "<i2"
    ).tobytes()


def wait(duration_us: int) -> bytes:
    return struct.pack("<Q", duration_us)


# ----- reply payloads ----------------------------------------------------------------------
@dataclass(frozen=True)
class Hello:
    protocol_version: int
    rows: int
    cols: int
    capabilities: int
    max_payload: int
    serial: int
    firmware_version: str
    board: str
    window: int = 1  # requests the host may have in flight (revision e; 1 before)

    @property
    def virtual_time(self) -> bool:
        return bool(self.capabilities & CAP_VIRTUAL_TIME)

    @property
    def pipeline(self) -> bool:
        return bool(self.capabilities & CAP_PIPELINE) and self.window > 1


def parse_hello(p: bytes) -> Hello:
    try:
        ver, rows, cols, caps, max_payload, window, _res, serial = struct.unpack_from(
            "<BBBBHBBI", p
        )
        fw_len = p[12]
        fw = p[13 : 13 + fw_len]
        board_len = p[13 + fw_len]
        board = p[14 + fw_len : 14 + fw_len + board_len]
    except (struct.error, IndexError):
        raise FrameError(f"HELLO reply of {len(p)} bytes is truncated") from None
    if len(fw) != fw_len or len(board) != board_len:
        raise FrameError("HELLO reply strings run past the payload")
    if not caps & CAP_PIPELINE:
        window = 1  # the byte was reserved (0) before revision e
    return Hello(ver, rows, cols, caps, max_payload, serial, fw.decode("ascii", "replace"),
                 board.decode("ascii", "replace"), max(1, window))


@dataclass(frozen=True)
class Info:
    vgs_max_mv: int
    read_vgs_max_mv: int
    vds_min_mv: int
    vds_max_mv: int
    width_min_us: int
    width_max_us: int
    compliance_a: float
    duty_ppm: int
    watchdog_ms: int
    adc_bits: int
    gain_ohm: tuple[float, ...]


_INFO = struct.Struct("<HHhhIIfIIBBH")


def parse_info(p: bytes) -> Info:
    if len(p) < _INFO.size:
        raise FrameError(f"INFO reply of {len(p)} bytes is truncated")
    vg, rvg, vdmin, vdmax, wmin, wmax, comp, duty, wd, n_gains, bits, _ = _INFO.unpack_from(p)
    if len(p) != _INFO.size + 4 * n_gains:
        raise FrameError(f"INFO reply of {len(p)} bytes does not hold {n_gains} gains")
    gains = struct.unpack_from(f"<{n_gains}f", p, _INFO.size)
    return Info(vg, rvg, vdmin, vdmax, wmin, wmax, comp, duty, wd, bits, tuple(gains))


RANGE_UNDER = 0x40
RANGE_OVER = 0x80


@dataclass(frozen=True)
class Readout:
    frames_applied: int
    current_a: NDArray[np.float64]  # flat, row-major
    range: NDArray[np.uint8]


def parse_readout(p: bytes, n: int) -> Readout:
    if len(p) != 4 + 5 * n:
        raise FrameError(f"readout of {len(p)} bytes, expected {4 + 5 * n} for {n} cells")
    return Readout(
        int.from_bytes(p[:4], "little"),
        np.frombuffer(p, dtype="<f4", count=n, offset=4).astype(np.float64),
        np.frombuffer(p, dtype=np.uint8, count=n, offset=4 + 4 * n),
    )


@dataclass(frozen=True)
class PulseDone:
    frames_applied: int
    longest_us: int


def parse_pulse_reply(p: bytes) -> PulseDone:
    if len(p) != 8:
        raise FrameError(f"PULSE reply of {len(p)} bytes, expected 8")
    return PulseDone(*struct.unpack("<II", p))


def parse_sweep_reply(p: bytes, n: int) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    if len(p) != 5 * n:
        raise FrameError(f"SWEEP reply of {len(p)} bytes, expected {5 * n} for {n} points")
    cur = np.frombuffer(p, dtype="<f4", count=n).astype(np.float64)
    rng = np.frombuffer(p, dtype=np.uint8, count=n, offset=4 * n).copy()
    return cur, rng


STATE_NAMES = {0: "idle", 1: "pulsing", 2: "sweeping"}
FLAG_INTERLOCK = 0x01
FLAG_WATCHDOG_TRIPPED = 0x02
FLAG_HOST_SILENT = 0x04


@dataclass(frozen=True)
class Status:
    state: int
    flags: int
    last_error: int
    uptime_ms: int
    frames_applied: int
    watchdog_trips: int
    rx_framing_errors: int
    rx_crc_errors: int
    retries_served: int
    vds_mv: int
    duty_budget_us: int

    @property
    def interlock(self) -> bool:
        return bool(self.flags & FLAG_INTERLOCK)


_STATUS = struct.Struct("<BBBxIIIIIIhxxI")


def parse_status(p: bytes) -> Status:
    if len(p) != _STATUS.size:
        raise FrameError(f"STATUS reply of {len(p)} bytes, expected {_STATUS.size}")
    return Status(*_STATUS.unpack(p))


@dataclass(frozen=True)
class Heartbeat:
    uptime_ms: int
    state: int
    flags: int


def parse_heartbeat(p: bytes) -> Heartbeat:
    if len(p) != 8:
        raise FrameError(f"HEARTBEAT reply of {len(p)} bytes, expected 8")
    up, state, flags, _ = struct.unpack("<IBBH", p)
    return Heartbeat(up, state, flags)


@dataclass(frozen=True)
class ErrorReply:
    code: int
    request_type: int
    field: int
    index: int
    value: int


_ERROR = struct.Struct("<BBBxHi")


def parse_error(p: bytes) -> ErrorReply:
    if len(p) != _ERROR.size:
        raise FrameError(f"ERROR reply of {len(p)} bytes, expected {_ERROR.size}")
    return ErrorReply(*_ERROR.unpack(p))


def error_payload(e: ErrorReply) -> bytes:
    return _ERROR.pack(e.code, e.request_type, e.field, e.index, e.value)
