"""Firmware `ERROR` replies as exceptions of the driver's family (`driver/errors.py`), so a
caller handles a refusal by the board exactly like one by the host-side checks."""

from __future__ import annotations

from neuroflow_hil.driver.errors import ChipConnectionError, ChipError, LimitError
from neuroflow_hil.protocol.codec import STREAM_BIT, ErrorCode, ErrorReply, Field, MsgType

_UNITS = {
    Field.AMPLITUDE: "mV", Field.WIDTH: "us", Field.VDS: "mV", Field.READ_VGS: "mV",
    Field.SWEEP_VGS: "mV", Field.DWELL: "us", Field.DUTY: "us", Field.CURRENT: "nA",
    Field.POINTS: "points",
}


class FirmwareError(ChipError):
    """The board answered a request with an ERROR frame."""

    def __init__(self, reply: ErrorReply, cols: int = 0) -> None:
        self.reply = reply
        super().__init__(describe(reply, cols))


class FirmwareLimitError(FirmwareError, LimitError):
    """The firmware refused a value outside its limits or a malformed argument; nothing applied."""


class DutyCycleError(FirmwareLimitError):
    """The pulse frame does not fit the duty-cycle budget now; nothing applied, retry later."""


class InterlockError(FirmwareError):
    """Compliance tripped or the interlock is latched: everything is at 0 V until `safe()`."""


class BusyError(FirmwareError):
    """An operation is still running on the board."""


class AbortedError(FirmwareError):
    """The operation was stopped (SAFE or watchdog); pulses may be partly applied."""


class OrderError(FirmwareError):
    """A pipelined frame arrived before its predecessor had run; nothing was applied."""


class HardwareFaultError(FirmwareError):
    """The board's hardware layer reported a fault."""


class ProtocolMismatchError(FirmwareError, ChipConnectionError):
    """The board does not understand the request (version, type, length): host and firmware
    speak different protocol revisions."""


_CLASSES: dict[int, type[FirmwareError]] = {
    ErrorCode.LIMIT: FirmwareLimitError,
    ErrorCode.BAD_ARG: FirmwareLimitError,
    ErrorCode.DUTY: DutyCycleError,
    ErrorCode.INTERLOCK: InterlockError,
    ErrorCode.COMPLIANCE: InterlockError,
    ErrorCode.BUSY: BusyError,
    ErrorCode.ABORTED: AbortedError,
    ErrorCode.HARDWARE: HardwareFaultError,
    ErrorCode.ORDER: OrderError,
    ErrorCode.VERSION: ProtocolMismatchError,
    ErrorCode.UNKNOWN_TYPE: ProtocolMismatchError,
    ErrorCode.BAD_LENGTH: ProtocolMismatchError,
    ErrorCode.FRAMING: ProtocolMismatchError,
    ErrorCode.BAD_CRC: ProtocolMismatchError,
}


def _name(enum: type, value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return f"0x{value:02x}"


def describe(e: ErrorReply, cols: int = 0) -> str:
    req = _name(MsgType, e.request_type) if e.request_type else "a request"
    if e.request_type and e.request_type & STREAM_BIT and req.startswith("0x"):
        req = f"{_name(MsgType, e.request_type & ~STREAM_BIT)} (stream)"
    text = f"the board refused {req}: {_name(ErrorCode, e.code)}"
    if e.field:
        fld = _name(Field, e.field).lower()
        if e.field == Field.CELL:
            text += f", cell (row {e.value >> 8}, col {e.value & 0xFF})"
        else:
            text += f", {fld} = {e.value} {_UNITS.get(Field(e.field), '')}".rstrip()
    elif e.code in (ErrorCode.BAD_LENGTH, ErrorCode.VERSION, ErrorCode.UNKNOWN_TYPE):
        text += f" (value {e.value})"
    if e.index != 0xFFFF and e.field != Field.POINTS:
        if e.field == Field.SWEEP_VGS or e.request_type == MsgType.SWEEP:
            text += f" at sweep point {e.index}"
        elif cols:
            text += f" at cell {e.index} (row {e.index // cols}, col {e.index % cols})"
        else:
            text += f" at index {e.index}"
    if e.code in (ErrorCode.INTERLOCK, ErrorCode.COMPLIANCE):
        text += "; every gate and the drain are at 0 V until safe() is called"
    elif e.code == ErrorCode.DUTY:
        text += "; nothing was applied, the duty-cycle budget refills with time"
    return text


def firmware_error(e: ErrorReply, cols: int = 0) -> FirmwareError:
    return _CLASSES.get(e.code, FirmwareError)(e, cols)
