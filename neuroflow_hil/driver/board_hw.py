"""The hardware tables of a board file: MCU, channel map, DAC, switches, TIA, ADC, USB.

Boards that drive real or emulated analog parts (`neuroflow-r1`, `qemu-mps2`) carry them; the
pure simulated chip (`sim`) does not. `parse_hardware` validates every field and names the
one that is wrong, so a typo in a board file is one clear line, not a firmware that drives a
gate with a garbage span.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from neuroflow_hil.driver.errors import ConfigError

HARDWARE_TABLES = ("mcu", "channels", "dac", "bias_dac", "switch", "tia", "adc", "timeouts", "usb")

#: AD7606 range pin choices, LTC2688 SoftSpan choices (min, max), by datasheet
ADC_RANGES_V = (5.0, 10.0)
DAC_SPANS_V = ((0.0, 5.0), (0.0, 10.0), (-5.0, 5.0), (-10.0, 10.0), (-15.0, 15.0))


@dataclass(frozen=True)
class Mcu:
    part: str
    core: str
    clock_hz: int
    port: str
    machine: str = ""


@dataclass(frozen=True)
class Dac:
    part: str
    bits: int
    span_min_v: float
    span_max_v: float
    channels: int = 1
    channel: int = 0

    @property
    def span_code(self) -> int:
        """LTC2688 channel-settings span field for this span."""
        return DAC_SPANS_V.index((self.span_min_v, self.span_max_v))


@dataclass(frozen=True)
class Tia:
    gains_v_per_a: tuple[float, ...]
    output_max_v: float
    settle_s: tuple[float, ...]


@dataclass(frozen=True)
class Adc:
    part: str
    devices: int
    channels_per_device: int
    bits: int
    range_v: float


@dataclass(frozen=True)
class Hardware:
    mcu: Mcu
    channel_map: tuple[tuple[int, ...], ...]  # [row][col] -> channel
    channel_count: int
    gate_dac: Dac
    bias_dac: Dac
    switch_devices: int
    tia: Tia
    adc: Adc
    heartbeat_s: float
    usb_vid: int
    usb_pid: int
    baud: int

    def cell_of_channel(self) -> dict[int, tuple[int, int]]:
        return {ch: (r, c) for r, row in enumerate(self.channel_map) for c, ch in enumerate(row)}


class _Table:
    """Typed field access into one TOML table with errors naming `table.field`."""

    def __init__(self, data: dict[str, Any], name: str, where: str) -> None:
        t = data.get(name)
        if not isinstance(t, dict):
            raise ConfigError(f"{where}: missing table [{name}]")
        self.t, self.name, self.where = t, name, where

    def fail(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.where}: field '{self.name}.{key}' {msg}")

    def get(self, key: str, default: Any = None) -> Any:
        if key not in self.t:
            if default is not None:
                return default
            raise ConfigError(f"{self.where}: missing field '{self.name}.{key}'")
        return self.t[key]

    def string(self, key: str, default: str | None = None) -> str:
        v = self.get(key, default)
        if not isinstance(v, str) or not v:
            raise self.fail(key, f"must be a non-empty string, got {v!r}")
        return v

    def integer(self, key: str, lo: int, hi: int, default: int | None = None) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self.fail(key, f"must be an integer {lo}..{hi}, got {v!r}")
        return v

    def number(self, key: str, lo: float, hi: float) -> float:
        v = self.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
            raise self.fail(key, f"must be a number {lo:g}..{hi:g}, got {v!r}")
        return float(v)

    def numbers(self, key: str, lo: float, hi: float, n: int | None = None) -> tuple[float, ...]:
        v = self.get(key)
        ok = isinstance(v, list) and v and all(
            not isinstance(x, bool) and isinstance(x, (int, float)) and lo <= x <= hi for x in v
        )
        if not ok:
            raise self.fail(key, f"must be a list of numbers {lo:g}..{hi:g}, got {v!r}")
        if n is not None and len(v) != n:
            raise self.fail(key, f"must have {n} entries, got {len(v)}")
        return tuple(float(x) for x in v)


def _dac(data: dict[str, Any], name: str, where: str, need: tuple[float, float]) -> Dac:
    t = _Table(data, name, where)
    dac = Dac(
        part=t.string("part"),
        bits=t.integer("bits", 8, 24),
        span_min_v=t.number("span_min_v", -40.0, 40.0),
        span_max_v=t.number("span_max_v", -40.0, 40.0),
        channels=t.integer("channels", 1, 64, default=1),
        channel=t.integer("channel", 0, 63, default=0),
    )
    if (dac.span_min_v, dac.span_max_v) not in DAC_SPANS_V:
        spans = ", ".join(f"{a:g}..{b:g}" for a, b in DAC_SPANS_V)
        raise ConfigError(
            f"{where}: fields '{name}.span_min_v'..'{name}.span_max_v' = {dac.span_min_v:g}.."
            f"{dac.span_max_v:g} V are not an LTC2688 span ({spans})"
        )
    if dac.span_min_v > need[0] or dac.span_max_v < need[1]:
        raise t.fail("span_max_v", f"span {dac.span_min_v:g}..{dac.span_max_v:g} V does not cover "
                     f"the limits {need[0]:g}..{need[1]:g} V")
    return dac


def _channel_map(data: dict[str, Any], where: str, rows: int, cols: int) -> tuple[int, tuple]:
    t = _Table(data, "channels", where)
    count = t.integer("count", 1, 1024)
    m = t.get("map")
    if (
        not isinstance(m, list)
        or len(m) != rows
        or not all(isinstance(r, list) and len(r) == cols for r in m)
    ):
        raise t.fail("map", f"must be {rows} rows of {cols} channel numbers")
    flat = [x for r in m for x in r]
    if any(isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < count for x in flat):
        raise t.fail("map", f"entries must be channel numbers 0..{count - 1}")
    dup = sorted({x for x in flat if flat.count(x) > 1})
    if dup:
        raise t.fail("map", f"gives channel(s) {dup} to more than one cell")
    return count, tuple(tuple(r) for r in m)


def parse_hardware(data: dict[str, Any], where: str, rows: int, cols: int, limits: Any) -> Hardware:
    """Validate the hardware tables of a board file (all of them must be present)."""
    mt = _Table(data, "mcu", where)
    mcu = Mcu(
        part=mt.string("part"),
        core=mt.string("core"),
        clock_hz=mt.integer("clock_hz", 1_000_000, 1_000_000_000),
        port=mt.string("port"),
        machine=str(mt.t.get("machine", "")),
    )
    if mcu.core not in ("cortex-m0", "cortex-m0plus", "cortex-m3", "cortex-m4", "cortex-m7"):
        raise mt.fail("core", f"must be a Cortex-M core name (e.g. cortex-m4), got {mcu.core!r}")
    count, cmap = _channel_map(data, where, rows, cols)
    vg = limits.vgs_max_abs_v
    gate = _dac(data, "dac", where, (-vg, vg))
    if gate.channels < count:
        raise ConfigError(f"{where}: field 'dac.channels' = {gate.channels} is fewer than "
                          f"'channels.count' = {count}")
    bias = _dac(data, "bias_dac", where, (limits.vds_min_v, limits.vds_max_v))
    st = _Table(data, "switch", where)
    st.string("part")
    sw_devices = st.integer("devices", 1, 16)
    if sw_devices * 8 < count:
        raise st.fail("devices", f"= {sw_devices} switches {sw_devices * 8} channels, need {count}")
    tt = _Table(data, "tia", where)
    gains = tt.numbers("gains_v_per_a", 1.0, 1e13)
    if len(gains) > 4:
        raise tt.fail("gains_v_per_a", "may list at most 4 gains (2 select bits per channel)")
    if list(gains) != sorted(set(gains)):
        raise tt.fail("gains_v_per_a", "must be strictly increasing")
    tia = Tia(gains, tt.number("output_max_v", 0.1, 15.0),
              tt.numbers("settle_s", 0.0, 1.0, n=len(gains)))
    at = _Table(data, "adc", where)
    adc = Adc(
        part=at.string("part"),
        devices=at.integer("devices", 1, 2),  # two AD7606 chip selects on the board
        channels_per_device=at.integer("channels_per_device", 1, 16),
        bits=at.integer("bits", 12, 24),
        range_v=at.number("range_v", 1.0, 10.0),
    )
    if adc.range_v not in ADC_RANGES_V:
        raise at.fail("range_v", f"must be one of {ADC_RANGES_V} (AD7606 RANGE pin), got {adc.range_v:g}")
    if adc.devices * adc.channels_per_device < count:
        raise at.fail("devices", f"x channels_per_device gives {adc.devices * adc.channels_per_device} "
                      f"inputs, need {count}")
    to = _Table(data, "timeouts", where)
    heartbeat = to.number("heartbeat_s", 1e-3, 60.0)
    if to.number("watchdog_s", 1e-3, 60.0) != limits.watchdog_timeout_s:
        raise to.fail("watchdog_s", "must equal 'limits.watchdog_timeout_s'")
    if heartbeat >= limits.watchdog_timeout_s:
        raise to.fail("heartbeat_s", "must be shorter than the watchdog timeout")
    ut = _Table(data, "usb", where)
    vid, pid = ut.integer("vid", 0, 0xFFFF), ut.integer("pid", 0, 0xFFFF)
    baud = _Table(data, "uart", where).integer("baud", 1200, 12_000_000)
    return Hardware(mcu, cmap, count, gate, bias, sw_devices, tia, adc, heartbeat, vid, pid, baud)


def has_hardware(data: dict[str, Any]) -> bool:
    return any(name in data for name in HARDWARE_TABLES)
