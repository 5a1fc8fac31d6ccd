"""Typed builders for the Keysight B1500A FLEX commands this project sends.

Each function validates its arguments and returns one command string, so a malformed command
never reaches the instrument and the grammar is unit-tested as plain strings. Numbers are
written with `num()` so the same request always produces the same bytes.

Channel numbers are the mainframe slot numbers of the SMUs (1..10); an SPGU channel is
`slot * 100 + output` (e.g. 501, 502).
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import IntEnum

from neuroflow_hil.driver.errors import LimitError


class VRange(IntEnum):
    """Voltage output/measurement range codes (positive = limited auto, negative = fixed)."""

    AUTO = 0
    V0_5 = 5
    V2 = 20
    V5 = 50
    V20 = 200
    V40 = 400
    V100 = 1000
    V200 = 2000


class IRange(IntEnum):
    """Current range codes (positive = limited auto, negative = fixed when measuring)."""

    AUTO = 0
    PA1 = 8
    PA10 = 9
    PA100 = 10
    NA1 = 11
    NA10 = 12
    NA100 = 13
    UA1 = 14
    UA10 = 15
    UA100 = 16
    MA1 = 17
    MA10 = 18
    MA100 = 19
    A1 = 20


class MeasureMode(IntEnum):
    """`MM` measurement modes used here."""

    SPOT = 1
    STAIRCASE_SWEEP = 2
    PULSED_SPOT = 3


class SweepMode(IntEnum):
    """`WV` sweep modes: single or double (start -> stop -> start), linear or log."""

    LINEAR_SINGLE = 1
    LOG_SINGLE = 2
    LINEAR_DOUBLE = 3
    LOG_DOUBLE = 4


class OutputFormat(IntEnum):
    """`FMT` data formats the parser in `data.py` understands."""

    ASCII12_HEADER = 1
    ASCII12 = 2
    ASCII13_HEADER = 21
    ASCII13 = 22


class CompliancePolarity(IntEnum):
    AUTO = 0
    MANUAL = 1


class SmuOperation(IntEnum):
    """`CMM` SMU measurement operation: what a channel measures."""

    COMPLIANCE_SIDE = 0
    CURRENT = 1
    VOLTAGE = 2
    FORCE_SIDE = 3


class AdcType(IntEnum):
    HIGH_SPEED = 0
    HIGH_RESOLUTION = 1


class AdcMode(IntEnum):
    """`AIT` integration modes."""

    AUTO = 0
    MANUAL = 1
    PLC = 2
    TIME = 3


class SpguMode(IntEnum):
    """`SPM` SPGU output modes."""

    FREE_RUN_DC = 0
    TWO_LEVEL = 1
    THREE_LEVEL = 2


class SpguRunMode(IntEnum):
    """`SPRM` run modes: until stopped, a pulse count, or a duration."""

    FREE_RUN = 0
    COUNT = 1
    DURATION = 2


# ----- argument checks ---------------------------------------------------------------------


def num(value: float) -> str:
    """A FLEX number: at most 6 significant digits, exponent form only when needed."""
    v = float(value)
    if v != v or v in (float("inf"), float("-inf")):
        raise LimitError(f"FLEX numbers must be finite, got {value!r}")
    if v == 0:
        return "0"
    return f"{v:.6G}"


def _smu(ch: int) -> int:
    if isinstance(ch, bool) or not isinstance(ch, int) or not 1 <= ch <= 10:
        raise LimitError(f"SMU channel must be an integer 1..10, got {ch!r}")
    return ch


def _spgu(ch: int) -> int:
    if isinstance(ch, bool) or not isinstance(ch, int) or ch // 100 not in range(1, 11) or (
        ch % 100 not in (1, 2)
    ):
        raise LimitError(f"SPGU channel must be slot*100 + 1 or 2 (e.g. 501), got {ch!r}")
    return ch


def _channels(chs: Iterable[int]) -> str:
    out = [_smu(c) if c <= 10 else _spgu(c) for c in chs]
    if len(set(out)) != len(out):
        raise LimitError(f"channel listed twice: {out}")
    return ",".join(str(c) for c in out)


def _enum(kind: type[IntEnum], value: int, what: str) -> int:
    try:
        return int(kind(value))
    except ValueError:
        raise LimitError(f"{what} {value!r} is not one of {[int(m) for m in kind]}") from None


def _range_code(kind: type[IntEnum], value: int, fixed_ok: bool, what: str) -> int:
    code = int(value)
    if code < 0 and fixed_ok:
        return -_enum(kind, -code, what)
    return _enum(kind, code, what)


# ----- common ------------------------------------------------------------------------------


def reset() -> str:
    return "*RST"


def idn_query() -> str:
    return "*IDN?"


def opc_query() -> str:
    return "*OPC?"


def module_query(mode: int = 0) -> str:
    """`UNT?`: installed modules (mode 0) and their revisions."""
    if mode not in (0, 1):
        raise LimitError(f"UNT? mode must be 0 or 1, got {mode!r}")
    return f"UNT? {mode}"


def learn_query(type_id: int) -> str:
    if not 0 <= int(type_id) <= 110:
        raise LimitError(f"*LRN? type must be 0..110, got {type_id!r}")
    return f"*LRN? {int(type_id)}"


def error_query() -> str:
    """`ERRX?`: the oldest error in the queue as `code,"message"` (`+0,"No Error."` if none)."""
    return "ERRX?"


def connect(channels: Iterable[int] | None = None) -> str:
    """`CN`: close the output switches (all channels when `channels` is None)."""
    return "CN" if channels is None else f"CN {_channels(channels)}"


def disconnect(channels: Iterable[int] | None = None) -> str:
    """`CL`: open the output switches; outputs go to 0 V first."""
    return "CL" if channels is None else f"CL {_channels(channels)}"


def zero_all() -> str:
    """`DZ`: force 0 V on every channel at once (the safe state)."""
    return "DZ"


def pause(seconds: float) -> str:
    """`PA`: hold command execution; the outputs keep their values meanwhile."""
    if not 0 <= seconds <= 655.35:
        raise LimitError(f"PA wait must be 0..655.35 s, got {seconds!r}")
    return f"PA {num(seconds)}"


def data_format(fmt: int, mode: int = 0) -> str:
    """`FMT`: data output format (see `OutputFormat`); mode 1 adds the source output data."""
    f = _enum(OutputFormat, fmt, "FMT format")
    if mode not in (0, 1, 2):
        raise LimitError(f"FMT mode must be 0, 1 or 2, got {mode!r}")
    return f"FMT {f},{mode}"


def adc_select(ch: int, adc: int) -> str:
    """`AAD`: which A/D converter a channel uses."""
    return f"AAD {_smu(ch)},{_enum(AdcType, adc, 'ADC type')}"


def adc_integration(adc: int, mode: int, coeff: float | None = None) -> str:
    """`AIT`: integration time of one A/D converter type."""
    head = f"AIT {_enum(AdcType, adc, 'ADC type')},{_enum(AdcMode, mode, 'AIT mode')}"
    return head if coeff is None else f"{head},{num(coeff)}"


def averaging(samples: int, mode: int = 0) -> str:
    """`AV`: samples averaged per high-speed ADC reading (1..1023, or -1..-100 PLC)."""
    if not (1 <= samples <= 1023 or -100 <= samples <= -1):
        raise LimitError(f"AV samples must be 1..1023 or -1..-100, got {samples!r}")
    if mode not in (0, 1):
        raise LimitError(f"AV mode must be 0 or 1, got {mode!r}")
    return f"AV {samples},{mode}"


def current_range(ch: int, code: int) -> str:
    """`RI`: current measurement range of a channel."""
    return f"RI {_smu(ch)},{_range_code(IRange, code, True, 'current range')}"


def voltage_range(ch: int, code: int) -> str:
    """`RV`: voltage measurement range of a channel."""
    return f"RV {_smu(ch)},{_range_code(VRange, code, True, 'voltage range')}"


def series_resistor(ch: int, on: bool) -> str:
    """`SSR`: the SMU's 1 MOhm series resistor in or out."""
    return f"SSR {_smu(ch)},{int(bool(on))}"


# ----- spot forcing and measurement ---------------------------------------------------------


def force_voltage(
    ch: int,
    volts: float,
    compliance_a: float | None = None,
    v_range: int = VRange.AUTO,
    polarity: int | None = None,
    i_range: int | None = None,
) -> str:
    """`DV`: force a DC voltage with an optional current compliance."""
    msg = f"DV {_smu(ch)},{_range_code(VRange, v_range, False, 'voltage range')},{num(volts)}"
    if compliance_a is None:
        if polarity is not None or i_range is not None:
            raise LimitError("DV polarity/range need a compliance value")
        return msg
    msg += f",{num(compliance_a)}"
    if polarity is not None:
        msg += f",{_enum(CompliancePolarity, polarity, 'compliance polarity')}"
        if i_range is not None:
            msg += f",{_range_code(IRange, i_range, False, 'current range')}"
    return msg


def force_current(
    ch: int,
    amps: float,
    compliance_v: float | None = None,
    i_range: int = IRange.AUTO,
) -> str:
    """`DI`: force a DC current with an optional voltage compliance."""
    msg = f"DI {_smu(ch)},{_range_code(IRange, i_range, False, 'current range')},{num(amps)}"
    return msg if compliance_v is None else f"{msg},{num(compliance_v)}"


def measure_current(ch: int, i_range: int | None = None) -> str:
    """`TI`: high-speed spot current measurement; the reply is one data item."""
    if i_range is None:
        return f"TI {_smu(ch)}"
    return f"TI {_smu(ch)},{_range_code(IRange, i_range, True, 'current range')}"


def measure_voltage(ch: int, v_range: int | None = None) -> str:
    """`TV`: high-speed spot voltage measurement."""
    if v_range is None:
        return f"TV {_smu(ch)}"
    return f"TV {_smu(ch)},{_range_code(VRange, v_range, True, 'voltage range')}"


def measure_mode(mode: int, channels: Iterable[int]) -> str:
    """`MM`: measurement mode and the channels whose data `XE` returns."""
    return f"MM {_enum(MeasureMode, mode, 'MM mode')},{_channels(channels)}"


def measure_operation(ch: int, operation: int) -> str:
    """`CMM`: what a channel measures (current, voltage, ...)."""
    return f"CMM {_smu(ch)},{_enum(SmuOperation, operation, 'CMM operation')}"


def execute() -> str:
    """`XE`: run the measurement set up by `MM`."""
    return "XE"


# ----- staircase sweep ---------------------------------------------------------------------


def sweep_voltage(
    ch: int,
    mode: int,
    start_v: float,
    stop_v: float,
    steps: int,
    compliance_a: float | None = None,
    v_range: int = VRange.AUTO,
) -> str:
    """`WV`: staircase sweep source. `steps` is points per direction (1..10001)."""
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= 10001:
        raise LimitError(f"sweep steps must be an integer 1..10001, got {steps!r}")
    m = _enum(SweepMode, mode, "sweep mode")
    rng = _range_code(VRange, v_range, False, "voltage range")
    msg = f"WV {_smu(ch)},{m},{rng},{num(start_v)},{num(stop_v)},{steps}"
    return msg if compliance_a is None else f"{msg},{num(compliance_a)}"


def sweep_timing(
    hold_s: float, delay_s: float, step_delay_s: float = 0.0, trigger_delay_s: float = 0.0,
    measure_delay_s: float = 0.0,
) -> str:
    """`WT`: hold time before the first step and delay before each step's measurement."""
    for name, v, hi in (
        ("hold", hold_s, 655.35), ("delay", delay_s, 65.535), ("step delay", step_delay_s, 1.0),
        ("trigger delay", trigger_delay_s, 65.535), ("measure delay", measure_delay_s, 65.535),
    ):
        if not 0 <= v <= hi:
            raise LimitError(f"WT {name} must be 0..{hi:g} s, got {v!r}")
    return (
        f"WT {num(hold_s)},{num(delay_s)},{num(step_delay_s)},"
        f"{num(trigger_delay_s)},{num(measure_delay_s)}"
    )


def sweep_control(abort: bool = True, post: int = 1) -> str:
    """`WM`: stop the sweep at compliance (abort) and where the output ends (1 start, 2 stop)."""
    if post not in (1, 2):
        raise LimitError(f"WM post must be 1 (start) or 2 (stop), got {post!r}")
    return f"WM {2 if abort else 1},{post}"


# ----- pulsed SMU --------------------------------------------------------------------------


def pulse_timing(hold_s: float, width_s: float, period_s: float = 0.0) -> str:
    """`PT`: pulse hold time, width and period (0 = automatic) of pulsed SMU sources."""
    if not 0 <= hold_s <= 655.35:
        raise LimitError(f"PT hold must be 0..655.35 s, got {hold_s!r}")
    if not 5e-4 <= width_s <= 2.0:
        raise LimitError(f"SMU pulse width must be 0.5 ms..2 s, got {width_s!r} s")
    if period_s and not (5e-3 <= period_s <= 5.0 and period_s >= width_s):
        raise LimitError(f"PT period must be 5 ms..5 s and not below the width, got {period_s!r}")
    return f"PT {num(hold_s)},{num(width_s)},{num(period_s)}"


def pulse_voltage(
    ch: int, base_v: float, pulse_v: float, compliance_a: float | None = None,
    v_range: int = VRange.AUTO,
) -> str:
    """`PV`: a pulsed voltage source (base -> pulse -> base) on one SMU."""
    rng = _range_code(VRange, v_range, False, "voltage range")
    msg = f"PV {_smu(ch)},{rng},{num(base_v)},{num(pulse_v)}"
    return msg if compliance_a is None else f"{msg},{num(compliance_a)}"


# ----- SPGU (B1525A pulse generator) -------------------------------------------------------


def spgu_operation(mode: int = 0) -> str:
    """`SIM`: SPGU operation mode, 0 = pulse generator (PG)."""
    if mode not in (0, 1):
        raise LimitError(f"SIM mode must be 0 (PG) or 1 (ALWG), got {mode!r}")
    return f"SIM {mode}"


def spgu_output_mode(ch: int, mode: int) -> str:
    """`SPM`: output mode of one SPGU channel (DC, 2-level or 3-level pulses)."""
    return f"SPM {_spgu(ch)},{_enum(SpguMode, mode, 'SPM mode')}"


def spgu_timing(
    ch: int, source: int, delay_s: float, width_s: float, lead_s: float = 2e-8,
    trail_s: float = 2e-8,
) -> str:
    """`SPT`: delay, width and edge times of pulse source 1 or 2 of an SPGU channel."""
    if source not in (1, 2):
        raise LimitError(f"SPT source must be 1 or 2, got {source!r}")
    if not 1e-8 <= width_s <= 10.0:
        raise LimitError(f"SPGU pulse width must be 10 ns..10 s, got {width_s!r} s")
    for name, v in (("delay", delay_s), ("leading edge", lead_s), ("trailing edge", trail_s)):
        if not 0 <= v <= 10.0:
            raise LimitError(f"SPT {name} must be 0..10 s, got {v!r}")
    return f"SPT {_spgu(ch)},{source},{num(delay_s)},{num(width_s)},{num(lead_s)},{num(trail_s)}"


def spgu_levels(ch: int, source: int, base_v: float, peak_v: float) -> str:
    """`SPV`: base and peak voltage of pulse source 1 or 2 of an SPGU channel."""
    if source not in (1, 2):
        raise LimitError(f"SPV source must be 1 or 2, got {source!r}")
    for name, v in (("base", base_v), ("peak", peak_v)):
        if not -40.0 <= v <= 40.0:
            raise LimitError(f"SPGU {name} voltage must be within +-40 V, got {v!r} V")
    return f"SPV {_spgu(ch)},{source},{num(base_v)},{num(peak_v)}"


def spgu_period(period_s: float) -> str:
    """`SPPER`: pulse period of all SPGU channels."""
    if not 2e-8 <= period_s <= 10.0:
        raise LimitError(f"SPGU period must be 20 ns..10 s, got {period_s!r} s")
    return f"SPPER {num(period_s)}"


def spgu_run_mode(mode: int, value: float = 1) -> str:
    """`SPRM`: run until stopped, for a pulse count, or for a duration."""
    m = _enum(SpguRunMode, mode, "SPRM mode")
    if m == SpguRunMode.FREE_RUN:
        return "SPRM 0"
    if m == SpguRunMode.COUNT and not (isinstance(value, int) and 1 <= value <= 1_000_000):
        raise LimitError(f"SPRM pulse count must be an integer 1..1000000, got {value!r}")
    return f"SPRM {m},{num(value)}"


def spgu_apply(channels: Iterable[int]) -> str:
    """`SPUPD`: load the staged SPGU settings into the outputs."""
    return f"SPUPD {','.join(str(_spgu(c)) for c in channels)}"


def spgu_run() -> str:
    """`SRP`: start the SPGU outputs (for the count or duration set by `SPRM`)."""
    return "SRP"


def spgu_stop() -> str:
    """`SPP`: stop the SPGU outputs."""
    return "SPP"


def spgu_busy_query() -> str:
    """`SPST?`: 1 while the SPGU outputs run, 0 when stopped."""
    return "SPST?"
