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


_SDO_IDLE = b"\x00\x00\x00"
#: (low end, width) of each SoftSpan code; codes past the table drive 0 V
_SPAN_LO_WIDTH = tuple((lo, hi - lo) for lo, hi in DAC_SPANS_V) + ((0.0, 0.0),) * 3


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
        self.out_v = [0.0] * 16  # output voltage per channel, kept at each update
        self.regs: dict[int, int] = {}
        self._readback = _SDO_IDLE

    def volts(self, ch: int) -> float:
        return self.out_v[ch]

    def frame(self, data: bytes) -> bytes:
        """One 24-bit chip-select frame in, the SDO bytes of that frame out."""
        if len(data) != 3:
            raise BridgeProtocolError(f"LTC2688 frame must be 3 bytes, got {len(data)}")
        out, self._readback = self._readback, _SDO_IDLE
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
        code = self.dac[ch] = self.input[ch]
        span = self.span[ch] = self.setting[ch] & 0x7
        lo, width = _SPAN_LO_WIDTH[span]
        self.out_v[ch] = lo + code / 65536.0 * width

    def code_update_words(self, words: bytes, start: int) -> int:
        """Write-and-update words (0x40 + n) from words[start:] in 3-byte steps, as `frame`
        would; stops at the first other word: its index, or -1 at the end."""
        inp, dac, span, setting, out_v = self.input, self.dac, self.span, self.setting, self.out_v
        end = len(words)
        for i in range(start, end, 3):
            cmd = words[i]
            if cmd & 0xF0 != LTC_CODE_UPDATE:
                return i
            ch = cmd & 0x0F
            code = inp[ch] = dac[ch] = (words[i + 1] << 8) | words[i + 2]
            s = span[ch] = setting[ch] & 0x7
            lo, width = _SPAN_LO_WIDTH[s]
            out_v[ch] = lo + code / 65536.0 * width
        if end > start:  # a word went through: the read-back it would have clocked out is gone
            self._readback = _SDO_IDLE
        return -1

    def _read(self, reg: int) -> int:
        op, n = reg & 0xF0, reg & 0x0F
        if op in (LTC_CODE, LTC_CODE_UPDATE):
            return self.input[n]
        if op == LTC_SETTING:
            return self.setting[n]
        return self.regs.get(reg, 0)


def _bits(word: int) -> tuple[int, ...]:
    """Channel numbers of the set bits of `word`, lowest first."""
    out = []
    while word:
        low = word & -word
        out.append(low.bit_length() - 1)
        word ^= low
    return tuple(out)


class AnalogBoard:
    """The analog side of an emulated board: DACs, switches, TIAs, ADCs and the array.

    A pulse-and-read is some twenty SPI words and edges, so the per-word path is plain Python
    on lists (the DAC output voltage is kept at each update, the set bits of a switch word come
    from a small cache) and numpy is called once per pulse and once per conversion."""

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
        self._cells = board.rows * board.cols
        self._flat = [cells[ch][0] * board.cols + cells[ch][1] for ch in range(self.n)]
        # channel n is cell n on most boards: the model's cell order is then channel order
        self._flat_idx = None if self._flat == list(range(self.n)) else np.array(self._flat)
        self._all_mask = (1 << self.n) - 1
        self._bits_cache: dict[int, tuple[int, ...]] = {}
        self.gate_dac = Ltc2688()
        self.bias_dac = Ltc2688()
        self._bias_ch = hw.bias_dac.channel
        self.switch_word = 0
        self.gain_index = [0] * self.n
        self._gains = np.array(hw.tia.gains_v_per_a)
        self._gain_of_channel = self._gains[self.gain_index]
        self._tia_max_v = float(hw.tia.output_max_v)
        self._adc_range_v = float(hw.adc.range_v)
        self._adc_full = 1 << (hw.adc.bits - 1)
        self._adc_per = hw.adc.channels_per_device
        self._adc_bytes = bytes(2 * self.n)  # the codes as the AD7606 clocks them out
        self._currents: NDArray[np.float64] | None = None  # frozen noise between changes
        self._convst = 0
        # pulse group: per channel, closed-since time and accumulated closed time; `_touched`
        # holds every channel closed since the group began (the ones with closed time)
        self._since: list[int | None] = [None] * self.n
        self._acc_ns = [0] * self.n
        self._amp_v = [0.0] * self.n
        self._touched = 0
        self._group_start: int | None = None
        # The usual group: every closed switch closed at `_group_start` and none opened yet;
        # `_since` is then not kept per channel (see _materialize)
        self._uniform = False
        self._t_offset_s = 0.0
        self._last_t_ns = 0
        self.pulses: deque[AppliedPulse] = deque(maxlen=history)
        self.pulse_count = 0
        self.conversions = 0
        #: chip clock (s) when the array was last sampled. Conversions that follow with
        #: nothing changed (an autoranging firmware's second and third reads) return that
        #: same sample, so this is the time the readings describe, not the latest CONVST.
        self.sampled_at_s = 0.0
        self.max_abs_gate_v = 0.0
        #: (chip clock s, volts) at every change of the drain bias, for tests and safety checks
        self.bias_log: deque[tuple[float, float]] = deque(maxlen=history)

    def _channels(self, word: int) -> tuple[int, ...]:
        bits = self._bits_cache.get(word)
        if bits is None:
            if len(self._bits_cache) > 4096:  # adversarial streams: keep the cache small
                self._bits_cache.clear()
            bits = self._bits_cache[word] = _bits(word)
        return bits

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
            model = self.model
            dt = (self._t_offset_s + t_ns * 1e-9) - model.clock_s
            if dt > 0:
                model.advance(dt)

    # ----- gates --------------------------------------------------------------------------
    def gate_voltages(self) -> NDArray[np.float64]:
        """Voltage on every cell's gate now: its DAC channel if the switch is closed, else 0."""
        v = np.zeros(self._cells)
        out_v, flat = self.gate_dac.out_v, self._flat
        for ch in self._channels(self.switch_word):
            v[flat[ch]] = out_v[ch]
        return v.reshape(self.model.shape)

    def _materialize(self) -> None:
        """Leave the usual-group shortcut: every closed channel's closed-since time."""
        if self._uniform:
            self._uniform = False
            since, t0 = self._since, self._group_start
            for ch in self._channels(self.switch_word):
                since[ch] = t0

    def _flush(self, t_ns: int, reopen: bool) -> None:
        """End the pulse group at t: one physics pulse with each cell's closed time."""
        if self._group_start is None:
            return
        self._materialize()
        since, acc, amp_v = self._since, self._acc_ns, self._amp_v
        for ch in self._channels(self.switch_word):  # the closed ones
            acc[ch] += t_ns - since[ch]  # type: ignore[operator]
            since[ch] = t_ns if reopen else None
        amps = [0.0] * self._cells
        widths = [0.0] * self._cells
        flat = self._flat
        peak = 0.0
        for ch in self._channels(self._touched):
            a = amp_v[ch]
            if acc[ch] > 0 and a != 0.0:
                amps[flat[ch]] = a
                widths[flat[ch]] = acc[ch] * 1e-9
                peak = max(peak, abs(a))
            acc[ch] = 0
        start = self._group_start
        self._group_start = None
        self._touched = 0
        self._pulse(start, amps, widths, peak, t_ns)
        if reopen and self.switch_word:
            self._group_start = t_ns
            self._touched = self.switch_word
            out_v = self.gate_dac.out_v
            for ch in self._channels(self.switch_word):
                amp_v[ch] = out_v[ch]

    def _pulse_uniform(self, t_ns: int) -> None:
        """End the usual group (every switch closed at one edge, all open now) at t."""
        start = self._group_start
        width_ns = t_ns - start  # type: ignore[operator]
        amps = [0.0] * self._cells
        widths = [0.0] * self._cells
        flat, amp_v = self._flat, self._amp_v
        peak = 0.0
        if width_ns > 0:
            width_s = width_ns * 1e-9
            for ch in self._channels(self._touched):
                a = amp_v[ch]
                if a != 0.0:
                    amps[flat[ch]] = a
                    widths[flat[ch]] = width_s
                    peak = max(peak, abs(a))
        self._group_start = None
        self._touched = 0
        self._uniform = False
        self._pulse(start, amps, widths, peak, t_ns)  # type: ignore[arg-type]

    def _pulse(self, start_ns: int, amps: list[float], widths: list[float], peak: float,
               t_ns: int) -> None:
        """The physics of a group that ended at t: the clock to its start, one pulse if any
        gate saw a voltage, the clock to t."""
        model = self.model
        start_s = self._t_s(start_ns)
        if start_s > model.clock_s:
            model.advance(start_s - model.clock_s)
        if peak:
            shape = model.shape
            a_arr, w_arr = np.array(amps).reshape(shape), np.array(widths).reshape(shape)
            model.pulse(a_arr, w_arr)
            self.pulse_count += 1
            self.pulses.append(AppliedPulse(start_s, a_arr, w_arr))
            if peak > self.max_abs_gate_v:
                self.max_abs_gate_v = peak
        end_s = self._t_s(t_ns)
        if end_s > model.clock_s:
            model.advance(end_s - model.clock_s)
        self._currents = None

    def _set_switches(self, word: int, t_ns: int) -> None:
        old = self.switch_word
        if word == old:
            return
        out_v = self.gate_dac.out_v
        if not old and self._group_start is None:  # the usual edge: a new group begins
            self._group_start = t_ns
            self._touched = word
            self._uniform = True
            self._amp_v[:] = out_v[: self.n]  # only the closed channels' entries are read
            self.switch_word = word
            self._currents = None
            return
        if not word and self._uniform:  # the usual edge: every switch opens, the pulse ends
            self.switch_word = 0
            self._currents = None
            self._pulse_uniform(t_ns)
            return
        self._materialize()
        since = self._since
        closing = word & ~old
        if closing:
            if self._group_start is None:
                self._group_start = t_ns
            self._touched |= closing
            amp_v = self._amp_v
            for ch in self._channels(closing):
                since[ch] = t_ns
                amp_v[ch] = out_v[ch]
        opening = old & ~word
        if opening:
            acc = self._acc_ns
            for ch in self._channels(opening):
                acc[ch] += t_ns - since[ch]  # type: ignore[operator]
                since[ch] = None
        self.switch_word = word
        self._currents = None
        if not word and self._group_start is not None:
            self._flush(t_ns, reopen=False)

    # ----- bus ----------------------------------------------------------------------------
    def spi(self, dev: int, data: bytes, t_ns: int) -> bytes:
        """One chip-select frame on device `dev` at firmware time `t_ns`; returns MISO bytes."""
        with self.lock:
            self._sync(t_ns)
            return self._spi(dev, data, t_ns)

    def spi_words(self, dev: int, payload: bytes, t_ns: int) -> None:
        """Several write-only chip-select frames on `dev` at `t_ns` (an SPI_WRITES frame):
        `payload` is the word size, then the words. Each acts as `spi` would, in order."""
        size = payload[0] if payload else 0
        if size == 0 or (len(payload) - 1) % size:
            raise BridgeProtocolError(
                f"SPI_WRITES payload of {len(payload)} bytes is no whole number of words"
            )
        with self.lock:
            self._sync(t_ns)
            if dev != DEV_GATE_DAC or size != 3:
                for i in range(1, len(payload), size):
                    self._spi(dev, payload[i : i + size], t_ns)
                return
            dac = self.gate_dac
            end = len(payload)
            i = dac.code_update_words(payload, 1)  # the usual burst: one new code per channel
            wrote = i != 1 and end > 1
            while i >= 0:
                cmd = payload[i]
                wrote = wrote or (cmd != LTC_NOOP and not cmd & LTC_READ)
                dac.frame(payload[i : i + 3])
                j = dac.code_update_words(payload, i + 3)
                wrote = wrote or (j if j >= 0 else end) > i + 3
                i = j
            if wrote:  # as a single word: only a word that writes draws a fresh reading
                self._currents = None
            # one check for the whole burst: its words share one time, so a gate that is on
            # and changed ends its part of the pulse here as it would after its own word
            if self._group_start is not None:
                amp_v, out_v = self._amp_v, dac.out_v
                if any(out_v[ch] != amp_v[ch] for ch in self._channels(self.switch_word)):
                    self._flush(t_ns, reopen=True)

    def _spi(self, dev: int, data: bytes, t_ns: int) -> bytes:
        if dev == DEV_GATE_DAC:
            dac = self.gate_dac
            if len(data) == 3 and data[0] & 0xF0 == LTC_CODE_UPDATE:  # the usual write
                out = dac._readback
                dac.code_update_words(data, 0)
                ch = data[0] & 0x0F
                self._currents = None
                if (self._group_start is not None and self.switch_word >> ch & 1
                        and dac.out_v[ch] != self._amp_v[ch]):
                    self._flush(t_ns, reopen=True)
                return out
            out = dac.frame(data)
            if data[0] != LTC_NOOP and not data[0] & LTC_READ:
                self._currents = None
            if self._group_start is None:  # every gate is off (the usual DAC write)
                return out
            # A new voltage on a gate that is on ends that part of the pulse (the old
            # voltage was recorded at the edge); writes to gates that are off do not.
            amp_v, out_v = self._amp_v, dac.out_v
            if any(out_v[ch] != amp_v[ch] for ch in self._channels(self.switch_word)):
                self._flush(t_ns, reopen=True)
            return out
        if dev == DEV_SWITCH:
            if len(data) != self.hw.switch_devices:  # one byte per ADG1414 in the chain
                raise BridgeProtocolError(
                    f"switch frame must be {self.hw.switch_devices} bytes, got {len(data)}"
                )
            self._set_switches(int.from_bytes(data, "big") & self._all_mask, t_ns)
            return bytes(len(data))
        if dev in (DEV_ADC0, DEV_ADC1):
            return self._adc_read(dev - DEV_ADC0, len(data))
        if dev == DEV_BIAS_DAC:
            if data and data[0] != LTC_NOOP and not data[0] & LTC_READ:
                self._currents = None
            before = self.bias_dac.volts(self._bias_ch)
            out = self.bias_dac.frame(data)
            after = self.bias_dac.volts(self._bias_ch)
            if after != before:
                self.bias_log.append((self._t_s(t_ns), after))
            return out
        if dev == DEV_GAIN:
            if len(data) != 4:
                raise BridgeProtocolError(f"gain frame must be 4 bytes, got {len(data)}")
            word = int.from_bytes(data, "big")
            top = len(self._gains) - 1
            self.gain_index = [min(word >> (2 * ch) & 3, top) for ch in range(self.n)]
            self._gain_of_channel = self._gains[self.gain_index]
            return bytes(4)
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
            vds = self.bias_dac.volts(self._bias_ch)
            # every switch open (the usual read): 0 V on every gate, the same as an array of 0
            vgs = self.gate_voltages() if self.switch_word else 0.0
            cells = self.model.current(vgs, vds).ravel()
            self._currents = cells if self._flat_idx is None else cells.take(self._flat_idx)
            self.sampled_at_s = self.model.clock_s
        v = self._currents * self._gain_of_channel
        top = self._tia_max_v
        np.minimum(np.maximum(v, -top, out=v), top, out=v)
        v /= self._adc_range_v
        v *= self._adc_full
        np.rint(v, out=v)
        np.minimum(np.maximum(v, -self._adc_full, out=v), self._adc_full - 1, out=v)
        self._adc_bytes = v.astype(">i2").tobytes()
        self.conversions += 1

    def _adc_read(self, index: int, nbytes: int) -> bytes:
        per2 = 2 * self._adc_per
        raw = self._adc_bytes[index * per2 : (index + 1) * per2]
        if nbytes == len(raw):
            return raw
        return (raw + bytes(max(0, nbytes - len(raw))))[:nbytes]

    def currents(self) -> NDArray[np.float64] | None:
        """The drain currents of the last conversion, per channel (amperes)."""
        return None if self._currents is None else self._currents.copy()
