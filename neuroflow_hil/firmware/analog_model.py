"""The emulated board's analog parts, answering the datasheet SPI words of the real ones.

`AnalogBoard` is the state of the LTC2688 gate and bias DACs, the ADG1414 pulse switches, the
TIA gain chain and the two AD7606 ADCs of `boards/*.toml`, driven by the firmware's SPI frames
and GPIO edges (see firmware/BRIDGE.md) and backed by `FloatingGateArray`, the physics
`sim://` uses. It does no I/O: `bridge.py` feeds it frames from a socket.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.board_hw import DAC_SPANS_V
from neuroflow_hil.driver.boards import Board
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.physics.fgt import FloatingGateArray

DEV_GATE_DAC, DEV_BIAS_DAC, DEV_SWITCH, DEV_GAIN, DEV_ADC0, DEV_ADC1 = range(6)
GPIO_CONVST, GPIO_BUSY = 0, 1

LTC_CODE, LTC_SETTING, LTC_CODE_UPDATE, LTC_UPDATE = 0x00, 0x10, 0x40, 0x60
LTC_CODE_ALL, LTC_CODE_UPDATE_ALL, LTC_UPDATE_ALL, LTC_NOOP, LTC_READ = 0x78, 0x79, 0x7C, 0xFF, 0x80


class BridgeProtocolError(Exception):
    """The firmware sent a frame no real part would accept (a firmware bug)."""


@dataclass(frozen=True)
class AppliedPulse:
    """One physics pulse: what the gates actually saw, for tests and safety checks."""

    t_s: float
    amps_v: NDArray[np.float64]
    widths_s: NDArray[np.float64]


class Ltc2688:
    """Register state of one LTC2688 (16 channels, input and DAC registers, SoftSpan)."""

    def __init__(self) -> None:
        # power-on state per datasheet: span 0..5 V, code 0 (0 V); firmware must set the span.
        # A new span is staged like a code and reaches the output with the channel's update.
        self.input = [0] * 16
        self.dac = [0] * 16
        self.setting = [0] * 16
        self.span = [0] * 16
        self.regs: dict[int, int] = {}
        self._readback = b"\x00\x00\x00"

    def volts(self, ch: int) -> float:
        span = self.span[ch]
        if span >= len(DAC_SPANS_V):
            return 0.0
        lo, hi = DAC_SPANS_V[span]
        return lo + self.dac[ch] / 65536.0 * (hi - lo)

    def frame(self, data: bytes) -> bytes:
        """One 24-bit chip-select frame in, the SDO bytes of that frame out."""
        if len(data) != 3:
            raise BridgeProtocolError(f"LTC2688 frame must be 3 bytes, got {len(data)}")
        out, self._readback = self._readback, b"\x00\x00\x00"
        cmd, value = data[0], (data[1] << 8) | data[2]
        if cmd == LTC_NOOP:
            return out
        if cmd & LTC_READ:
            self._readback = bytes([cmd]) + self._read(cmd & 0x7F).to_bytes(2, "big")
            return out
        op, n = cmd & 0xF0, cmd & 0x0F
        if op == LTC_CODE:
            self.input[n] = value
        elif op == LTC_SETTING:
            self.setting[n] = value
        elif op == LTC_CODE_UPDATE:
            self.input[n] = value
            self._update(n)
        elif op == LTC_UPDATE:
            self._update(n)
        elif cmd == LTC_CODE_ALL:
            self.input = [value] * 16
        elif cmd == LTC_CODE_UPDATE_ALL:
            self.input = [value] * 16
            for ch in range(16):
                self._update(ch)
        elif cmd == LTC_UPDATE_ALL:
            for ch in range(16):
                self._update(ch)
        else:
            self.regs[cmd] = value
        return out

    def _update(self, ch: int) -> None:
        self.dac[ch] = self.input[ch]
        self.span[ch] = self.setting[ch] & 0x7

    def _read(self, reg: int) -> int:
        op, n = reg & 0xF0, reg & 0x0F
        if op in (LTC_CODE, LTC_CODE_UPDATE):
            return self.input[n]
        if op == LTC_SETTING:
            return self.setting[n]
        return self.regs.get(reg, 0)


class AnalogBoard:
    """The analog side of an emulated board: DACs, switches, TIAs, ADCs and the array."""

    def __init__(self, board: Board, model: FloatingGateArray, history: int = 100_000) -> None:
        hw = board.hardware
        if hw is None:
            raise ConfigError(f"board {board.name!r} has no analog hardware tables to emulate")
        if model.shape != (board.rows, board.cols):
            raise ConfigError(f"model shape {model.shape} != board {board.rows}x{board.cols}")
        self.board, self.hw, self.model = board, hw, model
        self.lock = threading.Lock()
        self.n = hw.channel_count
        cells = hw.cell_of_channel()
        self._cell_rows = np.array([cells[ch][0] for ch in range(self.n)])
        self._cell_cols = np.array([cells[ch][1] for ch in range(self.n)])
        self.gate_dac = Ltc2688()
        self.bias_dac = Ltc2688()
        self.switch_word = 0
        self.gain_index = [0] * self.n
        self._gains = np.array(hw.tia.gains_v_per_a)
        self._adc_codes = np.zeros(self.n, dtype=np.int64)
        self._currents: NDArray[np.float64] | None = None  # frozen noise between changes
        self._convst = 0
        # pulse group: per channel, closed-since time and accumulated closed time
        self._since: list[int | None] = [None] * self.n
        self._acc_ns = [0] * self.n
        self._amp_v = [0.0] * self.n
        self._group_start: int | None = None
        self._t_offset_s = 0.0
        self._last_t_ns = 0
        self.pulses: deque[AppliedPulse] = deque(maxlen=history)
        self.pulse_count = 0
        self.conversions = 0
        self.max_abs_gate_v = 0.0
        #: (chip clock s, volts) at every change of the drain bias, for tests and safety checks
        self.bias_log: deque[tuple[float, float]] = deque(maxlen=history)

    # ----- time ---------------------------------------------------------------------------
    def hello(self, t_ns: int) -> None:
        """A (re)booted firmware: its clock restarts, the chip's clock carries on."""
        with self.lock:
            self._flush(self._last_t_ns, reopen=False)
            self._since = [None] * self.n
            self.switch_word = 0
            self._t_offset_s = self.model.clock_s - t_ns * 1e-9
            self._last_t_ns = t_ns

    def skip(self, duration_ns: int, t_ns: int) -> None:
        """Virtual time: the chip ages by `duration_ns` with its gates at 0 V, instantly."""
        with self.lock:
            self._sync(t_ns)
            if self._group_start is not None:
                # a skip with a gate on would be a pulse as long as the wait: a firmware bug
                raise BridgeProtocolError("SKIP while a gate switch is closed")
            self._t_offset_s += duration_ns * 1e-9
            self.model.advance(duration_ns * 1e-9)
            self._currents = None

    def _t_s(self, t_ns: int) -> float:
        return self._t_offset_s + t_ns * 1e-9

    def _sync(self, t_ns: int) -> None:
        if t_ns < self._last_t_ns:
            raise BridgeProtocolError(f"firmware clock went backwards ({t_ns} < {self._last_t_ns} ns)")
        self._last_t_ns = t_ns
        if self._group_start is None:
            dt = self._t_s(t_ns) - self.model.clock_s
            if dt > 0:
                self.model.advance(dt)

    # ----- gates --------------------------------------------------------------------------
    def gate_voltages(self) -> NDArray[np.float64]:
        """Voltage on every cell's gate now: its DAC channel if the switch is closed, else 0."""
        v = np.zeros(self.model.shape)
        for ch in range(self.n):
            if self.switch_word >> ch & 1:
                v[self._cell_rows[ch], self._cell_cols[ch]] = self.gate_dac.volts(ch)
        return v

    def _flush(self, t_ns: int, reopen: bool) -> None:
        """End the pulse group at t: one physics pulse with each cell's closed time."""
        if self._group_start is None:
            return
        for ch in range(self.n):
            since = self._since[ch]
            if since is not None:
                self._acc_ns[ch] += t_ns - since
                self._since[ch] = t_ns if reopen else None
        amps = np.zeros(self.model.shape)
        widths = np.zeros(self.model.shape)
        for ch in range(self.n):
            if self._acc_ns[ch] > 0 and self._amp_v[ch] != 0.0:
                r, c = self._cell_rows[ch], self._cell_cols[ch]
                amps[r, c] = self._amp_v[ch]
                widths[r, c] = self._acc_ns[ch] * 1e-9
        start_s = self._t_s(self._group_start)
        self._group_start = None
        self._acc_ns = [0] * self.n
        if start_s > self.model.clock_s:
            self.model.advance(start_s - self.model.clock_s)
        if amps.any():
            self.model.pulse(amps, widths)
            self.pulse_count += 1
            self.pulses.append(AppliedPulse(start_s, amps, widths))
            self.max_abs_gate_v = max(self.max_abs_gate_v, float(np.abs(amps).max()))
        end_s = self._t_s(t_ns)
        if end_s > self.model.clock_s:
            self.model.advance(end_s - self.model.clock_s)
        self._currents = None
        if reopen and any(s is not None for s in self._since):
            self._group_start = t_ns
            for ch in range(self.n):
                if self._since[ch] is not None:
                    self._amp_v[ch] = self.gate_dac.volts(ch)

    def _set_switches(self, word: int, t_ns: int) -> None:
        if word == self.switch_word:
            return
        changed = word ^ self.switch_word
        for ch in range(self.n):
            if not changed >> ch & 1:
                continue
            was, now = self.switch_word >> ch & 1, word >> ch & 1
            if now and not was:
                if self._group_start is None:
                    self._group_start = t_ns
                self._since[ch] = t_ns
                self._amp_v[ch] = self.gate_dac.volts(ch)
            elif was and not now and self._since[ch] is not None:
                self._acc_ns[ch] += t_ns - self._since[ch]  # type: ignore[operator]
                self._since[ch] = None
        self.switch_word = word
        self._currents = None
        if self._group_start is not None and all(s is None for s in self._since):
            self._flush(t_ns, reopen=False)

    # ----- bus ----------------------------------------------------------------------------
    def spi(self, dev: int, data: bytes, t_ns: int) -> bytes:
        """One chip-select frame on device `dev` at firmware time `t_ns`; returns MISO bytes."""
        with self.lock:
            self._sync(t_ns)
            writes = bool(data) and data[0] != LTC_NOOP and not data[0] & LTC_READ
            if dev == DEV_GATE_DAC:
                out = self.gate_dac.frame(data)
                if writes:
                    self._currents = None
                if self._group_start is None:  # every gate is off (the usual DAC write)
                    return out
                closed = [ch for ch in range(self.n) if self._since[ch] is not None]
                # A new voltage on a gate that is on ends that part of the pulse (the old
                # voltage was recorded at the edge); writes to gates that are off do not.
                if any(self.gate_dac.volts(ch) != self._amp_v[ch] for ch in closed):
                    self._flush(t_ns, reopen=True)
                return out
            if dev == DEV_BIAS_DAC:
                if writes:
                    self._currents = None
                before = self.bias_dac.volts(self.hw.bias_dac.channel)
                out = self.bias_dac.frame(data)
                after = self.bias_dac.volts(self.hw.bias_dac.channel)
                if after != before:
                    self.bias_log.append((self._t_s(t_ns), after))
                return out
            if dev == DEV_SWITCH:
                if len(data) != self.hw.switch_devices:  # one byte per ADG1414 in the chain
                    raise BridgeProtocolError(
                        f"switch frame must be {self.hw.switch_devices} bytes, got {len(data)}"
                    )
                self._set_switches(int.from_bytes(data, "big") & ((1 << self.n) - 1), t_ns)
                return bytes(len(data))
            if dev == DEV_GAIN:
                if len(data) != 4:
                    raise BridgeProtocolError(f"gain frame must be 4 bytes, got {len(data)}")
                word = int.from_bytes(data, "big")
                top = len(self._gains) - 1
                self.gain_index = [min(word >> (2 * ch) & 3, top) for ch in range(self.n)]
                return bytes(4)
            if dev in (DEV_ADC0, DEV_ADC1):
                return self._adc_read(dev - DEV_ADC0, len(data))
            raise BridgeProtocolError(f"no SPI device {dev}")

    def gpio_set(self, line: int, level: int, t_ns: int) -> None:
        with self.lock:
            self._sync(t_ns)
            if line != GPIO_CONVST:
                raise BridgeProtocolError(f"GPIO line {line} is not an output")
            if level and not self._convst:
                self._convert(t_ns)
            self._convst = 1 if level else 0

    def gpio_get(self, line: int, t_ns: int) -> int:
        with self.lock:
            self._sync(t_ns)
            if line != GPIO_BUSY:
                raise BridgeProtocolError(f"GPIO line {line} is not an input")
            return 0

    # ----- readout ------------------------------------------------------------------------
    def _convert(self, t_ns: int) -> None:
        if self._group_start is not None:
            self._flush(t_ns, reopen=True)  # reading with a gate bias: that bias has acted
        if self._currents is None:
            vds = self.bias_dac.volts(self.hw.bias_dac.channel)
            cells = self.model.current(self.gate_voltages(), vds)
            self._currents = cells[self._cell_rows, self._cell_cols]
        gains = self._gains[self.gain_index]
        v = np.clip(self._currents * gains, -self.hw.tia.output_max_v, self.hw.tia.output_max_v)
        full = 1 << (self.hw.adc.bits - 1)
        self._adc_codes = np.clip(np.round(v / self.hw.adc.range_v * full), -full, full - 1).astype(
            np.int64
        )
        self.conversions += 1

    def _adc_read(self, index: int, nbytes: int) -> bytes:
        per = self.hw.adc.channels_per_device
        codes = self._adc_codes[index * per : (index + 1) * per]
        raw = codes.astype(">i2").tobytes()  # the codes are clipped to the i16 range
        return (raw + bytes(max(0, nbytes - len(raw))))[:nbytes]

    def currents(self) -> NDArray[np.float64] | None:
        """The drain currents of the last conversion, per channel (amperes)."""
        return None if self._currents is None else self._currents.copy()

