"""A stateful simulated Keysight B1500A whose SMUs are wired to the simulated chip.

Wiring (one device of a `SimChip`, cell `cell`, or whichever devices a switch matrix connects,
see `set_wiring`): the gate SMU forces the gate, the drain SMU forces V_ds and measures I_ds,
the source is on the ground unit, and the SPGU output reaches
the gate through an SMU/PG selector (while the SPGU runs it drives the gate node). Whatever
voltage the gate node holds while simulated time passes programs the device through the same
physics as `sim://` — a staircase sweep's hysteresis, a pulsed SMU's or SPGU's pulse, or a
DC gate bias held during `PA`. Time is the chip model's clock: `PA 600` costs nothing.

The interpreter answers the FLEX commands listed by `understood`; anything else is queued as an
error that `ERRX?` reports, like the instrument. Compliance shows in the data status (`C` for
the channel at its limit, `T` for the others) and clamps the measured current.
"""

from __future__ import annotations

import re
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.instruments.b1500 import data as flex_data
from neuroflow_hil.instruments.b1500.limits import MODULES, ModuleLimits

IDN = "Agilent Technologies,B1500A,SIM0001,A.06.01.2019.0423"
DEFAULT_MODULES = ("B1517A", "B1517A", "B1511B", "B1511B", "B1525A")
DEFAULT_COMPLIANCE_A = 1e-4
GATE_LEAK_OHM = 1e14  # h-BN gate insulator: gate currents of tens of fA

NO_ERROR = '+0,"No Error."'
ERRORS = {
    100: "Undefined GPIB command.",
    102: "Incorrect numeric data syntax.",
    103: "Incorrect number of parameters.",
    120: "Incorrect parameter was set.",
    121: "Channel number is not valid or the module is not installed.",
    150: "Output switch of the channel is not closed.",
    160: "Measurement channels or sweep source are not set.",
}


class FlexError(Exception):
    def __init__(self, code: int, detail: str = "") -> None:
        super().__init__(code, detail)
        self.code = code
        self.detail = detail


@dataclass
class Smu:
    slot: int
    lim: ModuleLimits
    connected: bool = False
    force: str = "V"  # "V" or "I"
    value: float = 0.0
    compliance: float = DEFAULT_COMPLIANCE_A
    operation: int = 0  # CMM
    i_range: int = 0
    v_range: int = 0
    series_r: bool = False
    pulse: tuple[float, float, float] | None = None  # base, peak, compliance (PV)
    adc: int = 0

    def reset(self) -> None:
        self.connected = False
        self.force, self.value, self.compliance = "V", 0.0, DEFAULT_COMPLIANCE_A
        self.operation = self.i_range = self.v_range = self.adc = 0
        self.series_r, self.pulse = False, None


@dataclass
class SpguOutput:
    ch: int
    connected: bool = False
    mode: int = 0
    delay: float = 0.0
    width: float = 1e-7
    lead: float = 2e-8
    trail: float = 2e-8
    base: float = 0.0
    peak: float = 0.0
    applied: bool = False


def _floats(args: list[str], lo: int, hi: int) -> list[float]:
    if not lo <= len(args) <= hi:
        raise FlexError(103, f"expected {lo}..{hi} parameters, got {len(args)}")
    try:
        return [float(a) for a in args]
    except ValueError:
        raise FlexError(102, ",".join(args)) from None


class SimulatedB1500:
    """The FLEX interpreter. `handle(line)` returns the reply text or None for no reply."""

    reply_end = b"\r\n"

    def __init__(
        self,
        chip: SimChip | None = None,
        cell: tuple[int, int] = (0, 0),
        modules: tuple[str, ...] = DEFAULT_MODULES,
        gate: int = 1,
        drain: int = 2,
        spgu: int | None = 501,
    ) -> None:
        self.chip = chip or SimChip("sim://?rows=1&cols=1", rows=1, cols=1)
        self.model = self.chip.model
        if not (0 <= cell[0] < self.model.shape[0] and 0 <= cell[1] < self.model.shape[1]):
            raise ValueError(f"cell {cell} is outside the simulated {self.model.shape} array")
        self.gate_mask = np.zeros(self.model.shape, bool)
        self.drain_mask = np.zeros(self.model.shape, bool)
        self.gate_mask[cell] = self.drain_mask[cell] = True
        self.modules = tuple(modules)
        self.smus: dict[int, Smu] = {}
        self.spgus: dict[int, SpguOutput] = {}
        for slot, model in enumerate(self.modules, start=1):
            lim = MODULES[model]
            if lim.kind == "SMU":
                self.smus[slot] = Smu(slot, lim)
            else:
                for out in (1, 2):
                    self.spgus[slot * 100 + out] = SpguOutput(slot * 100 + out)
        self.gate, self.drain = gate, drain
        self.spgu_ch = spgu if spgu in self.spgus else None
        if gate not in self.smus or drain not in self.smus or gate == drain:
            raise ValueError(f"gate SMU {gate} and drain SMU {drain} must be two installed SMUs")
        self.lock = threading.Lock()
        self.errors: deque[tuple[int, str]] = deque(maxlen=100)
        self.commands: list[str] = []  # every command received, for tests and logs
        self._rng = np.random.default_rng(0)
        self._reset()
        self._handlers: dict[str, Callable[[list[str]], str | None]] = {
            "*RST": self._rst, "*IDN?": lambda a: IDN, "*OPC?": lambda a: "1",
            "*STB?": lambda a: "0", "*CLS": self._cls, "UNT?": self._unt, "ERRX?": self._errx,
            "ERR?": self._err, "*LRN?": self._lrn, "CN": self._cn, "CL": self._cl,
            "DZ": self._dz, "DV": self._dv, "DI": self._di, "TI": self._ti, "TV": self._tv,
            "MM": self._mm, "CMM": self._cmm, "XE": self._xe, "FMT": self._fmt,
            "AAD": self._aad, "AIT": self._ignore, "AV": self._ignore, "AZ": self._ignore,
            "RI": self._ri, "RV": self._rv, "SSR": self._ssr, "WV": self._wv, "WT": self._wt,
            "WM": self._wm, "PT": self._pt, "PV": self._pv, "PA": self._pa, "SIM": self._sim,
            "SPM": self._spm, "SPT": self._spt, "SPV": self._spv, "SPPER": self._spper,
            "SPRM": self._sprm, "SPUPD": self._spupd, "SRP": self._srp, "SPP": self._ignore,
            "SPST?": lambda a: "0", "BC": self._ignore, "TSR": self._ignore,
            "FL": self._ignore, "LMN": self._ignore, "CM": self._ignore,
        }

    @property
    def understood(self) -> list[str]:
        """The FLEX command names this simulator answers."""
        return sorted(self._handlers)

    # ----- state ------------------------------------------------------------------------
    def _reset(self) -> None:
        for smu in self.smus.values():
            smu.reset()
        for ch in list(self.spgus):
            self.spgus[ch] = SpguOutput(ch)
        self.fmt, self.fmt_mode = 1, 0
        self.mm_mode, self.mm_channels = 1, []
        self.sweep: tuple[int, int, int, float, float, int, float | None] | None = None
        self.wt = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.wm = (1, 1)
        self.pt = (0.0, 1e-3, 0.0)
        self.spgu_period = 1e-6
        self.spgu_run = (1, 1.0)

    def handle(self, line: str) -> str | None:
        """Run one line (commands separated by `;`); return the replies joined, or None."""
        replies = []
        with self.lock:
            for cmd in line.split(";"):
                cmd = cmd.strip()
                if not cmd:
                    continue
                self.commands.append(cmd)
                reply = self._one(cmd)
                if reply is not None:
                    replies.append(reply)
        return ";".join(replies) if replies else None

    def _one(self, cmd: str) -> str | None:
        m = re.match(r"^(\*?[A-Za-z]+\??)\s*(.*)$", cmd)
        if m is None:
            self._error(100, cmd)
            return None
        name, rest = m[1].upper(), m[2].strip()
        handler = self._handlers.get(name)
        if handler is None:
            self._error(100, cmd)
            return None
        args = [a.strip() for a in rest.split(",")] if rest else []
        try:
            return handler(args)
        except FlexError as exc:
            self._error(exc.code, f"{cmd}: {exc.detail}" if exc.detail else cmd)
            # A query that failed still answers, so the client does not hang.
            return "+199.999E+99" if name.endswith("?") or name in ("TI", "TV", "XE") else None

    def _error(self, code: int, detail: str) -> None:
        self.errors.append((code, detail))

    def _smu(self, value: float | str) -> Smu:
        try:
            ch = int(float(value))
        except ValueError:
            raise FlexError(102, str(value)) from None
        if ch not in self.smus:
            raise FlexError(121, f"no SMU in slot {ch}")
        return self.smus[ch]

    def _spgu_out(self, value: float | str) -> SpguOutput:
        try:
            ch = int(float(value))
        except ValueError:
            raise FlexError(102, str(value)) from None
        if ch not in self.spgus:
            raise FlexError(121, f"no SPGU output {ch}")
        return self.spgus[ch]

    def _channel_list(self, args: list[str]) -> list[int]:
        chans = []
        for a in args:
            ch = int(_floats([a], 1, 1)[0])
            if ch not in self.smus and ch not in self.spgus:
                raise FlexError(121, f"channel {ch}")
            chans.append(ch)
        return chans

    # ----- the wired device -------------------------------------------------------------
    def set_wiring(self, gate_mask: np.ndarray, drain_mask: np.ndarray) -> None:
        """Which devices' gates reach the gate SMU/SPGU and whose drain (with the source on
        GNDU) reaches the drain SMU — set by a switch matrix. Callers hold `lock`."""
        self.gate_mask = np.asarray(gate_mask, bool).reshape(self.model.shape).copy()
        self.drain_mask = np.asarray(drain_mask, bool).reshape(self.model.shape).copy()

    def node_v(self, ch: int) -> float:
        """The voltage an SMU holds on its line (0 V when disconnected or forcing current)."""
        return self._node_v(self.smus[ch])

    def _node_v(self, smu: Smu) -> float:
        return smu.value if smu.connected and smu.force == "V" else 0.0

    def gate_v(self) -> float:
        """The gate line's voltage from the gate SMU (SPGU pulses pass theirs to `_elapse`)."""
        return self._node_v(self.smus[self.gate])

    def _elapse(self, seconds: float, gate_v: float | None = None) -> None:
        """Let `seconds` of device time pass with the gate node at its present voltage."""
        if seconds <= 0:
            return
        vg = self.gate_v() if gate_v is None else gate_v
        if vg == 0.0:
            self.model.advance(seconds)
            return
        amps = np.where(self.gate_mask, vg, 0.0)
        self.model.pulse(amps, np.full(self.model.shape, seconds))

    def _measure(self, ch: int) -> flex_data.Reading:
        """A spot current (or voltage, per CMM) on one SMU; the device reads at the biases."""
        smu = self.smus[ch]
        self._elapse(self.model.cal.transfer.read_time_s)
        if smu.force == "I" or smu.operation == 2:
            return flex_data.Reading(smu.value if smu.connected else 0.0, 0, ch, "V")
        vg = self.gate_v()
        if ch == self.drain:
            vd = self._node_v(smu)
            # Devices whose gate is not on the gate SMU float near 0 V; only devices whose
            # drain is on the drain SMU (source grounded) add to its current.
            if self.drain_mask.any():
                each = self.model.current(np.where(self.gate_mask, vg, 0.0), vd)
                current = float(each[self.drain_mask].sum())
            else:  # the matrix left the drain SMU on an open line
                current = 1e-15 * float(self._rng.standard_normal())
        elif ch == self.gate:
            current = vg / GATE_LEAK_OHM + 1e-15 * float(self._rng.standard_normal())
        else:
            current = 1e-15 * float(self._rng.standard_normal())  # open terminal
        status = 0
        if smu.connected and abs(current) >= smu.compliance:
            current = float(np.copysign(smu.compliance, current))
            status = 8
        return flex_data.Reading(current, status, ch, "I")

    def _measure_all(self, chans: list[int]) -> list[flex_data.Reading]:
        readings = [self._measure(ch) for ch in chans]
        if any(r.compliance for r in readings):
            readings = [r if r.compliance else flex_data.Reading(r.value, r.status | 4,
                        r.channel, r.kind) for r in readings]
        return readings

    def _out(self, readings: list[flex_data.Reading]) -> str:
        return flex_data.format_items(readings, self.fmt)

    # ----- common commands --------------------------------------------------------------
    def _rst(self, args: list[str]) -> None:
        self._reset()

    def _cls(self, args: list[str]) -> None:
        self.errors.clear()

    def _ignore(self, args: list[str]) -> None:
        return None

    def _unt(self, args: list[str]) -> str:
        slots = [f"{m},0" for m in self.modules] + ["0,0"] * (10 - len(self.modules))
        return ";".join(slots)

    def _errx(self, args: list[str]) -> str:
        if not self.errors:
            return NO_ERROR
        code, detail = self.errors.popleft()
        return f'+{code},"{ERRORS.get(code, "Error.")} {detail}"'

    def _err(self, args: list[str]) -> str:
        codes = [self.errors.popleft()[0] for _ in range(min(4, len(self.errors)))]
        return ",".join(str(c) for c in codes + [0] * (4 - len(codes)))

    def _lrn(self, args: list[str]) -> str:
        kind = int(_floats(args, 1, 1)[0])
        if kind == 0:
            on = [str(c) for c, s in self.smus.items() if s.connected]
            on += [str(c) for c, s in self.spgus.items() if s.connected]
            return f"CN{','.join(on)}" if on else "CL"
        if 1 <= kind <= 10:
            smu = self.smus.get(kind)
            if smu is None:
                return ""
            if smu.force == "V":
                return f"DV{kind},{smu.v_range},{smu.value:+.4E},{smu.compliance:+.4E},0,0"
            return f"DI{kind},{smu.i_range},{smu.value:+.4E},{smu.compliance:+.4E},0,0"
        if kind == 31:
            mm = ",".join(str(c) for c in self.mm_channels)
            return f"FMT{self.fmt},{self.fmt_mode};MM{self.mm_mode}" + (f",{mm}" if mm else "")
        if kind == 32:
            return ";".join(f"RI{c},{s.i_range};RV{c},{s.v_range}" for c, s in self.smus.items())
        if kind == 33:
            wt = ",".join(f"{v:.4E}" for v in self.wt)
            out = f"WT{wt};WM{self.wm[0]},{self.wm[1]}"
            if self.sweep is not None:
                ch, mode, rng, start, stop, steps, comp = self.sweep
                out += f";WV{ch},{mode},{rng},{start:+.4E},{stop:+.4E},{steps}"
                if comp is not None:
                    out += f",{comp:+.4E}"
            return out
        if kind == 46:
            return ";".join(f"CMM{c},{s.operation}" for c, s in self.smus.items())
        if kind == 53:
            return ";".join(f"AAD{c},{s.adc}" for c, s in self.smus.items())
        return ""

    def _cn(self, args: list[str]) -> None:
        chans = self._channel_list(args) if args else list(self.smus) + list(self.spgus)
        for ch in chans:
            (self.smus.get(ch) or self.spgus[ch]).connected = True

    def _cl(self, args: list[str]) -> None:
        chans = self._channel_list(args) if args else list(self.smus) + list(self.spgus)
        for ch in chans:
            if ch in self.smus:
                smu = self.smus[ch]
                smu.connected, smu.value = False, 0.0
            else:
                self.spgus[ch].connected = False

    def _dz(self, args: list[str]) -> None:
        for smu in self.smus.values():
            smu.force, smu.value = "V", 0.0

    # ----- SMU forcing and spot measurement ---------------------------------------------
    def _check_compliance(self, smu: Smu, comp: float) -> None:
        if not 0 < abs(comp) <= smu.lim.i_max:
            raise FlexError(120, f"compliance {comp:g} A outside 0..{smu.lim.i_max:g} A")

    def _dv(self, args: list[str]) -> None:
        vals = _floats(args, 3, 6)
        smu = self._smu(vals[0])
        if abs(vals[2]) > smu.lim.v_max:
            raise FlexError(120, f"{vals[2]:g} V beyond +-{smu.lim.v_max:g} V")
        if len(vals) > 3:
            self._check_compliance(smu, vals[3])
            smu.compliance = abs(vals[3])
        if not smu.connected:
            raise FlexError(150, f"channel {smu.slot}")
        smu.force, smu.value, smu.v_range = "V", vals[2], int(vals[1])

    def _di(self, args: list[str]) -> None:
        vals = _floats(args, 3, 6)
        smu = self._smu(vals[0])
        if abs(vals[2]) > smu.lim.i_max:
            raise FlexError(120, f"{vals[2]:g} A beyond +-{smu.lim.i_max:g} A")
        if not smu.connected:
            raise FlexError(150, f"channel {smu.slot}")
        smu.force, smu.value, smu.i_range = "I", vals[2], int(vals[1])
        if len(vals) > 3:
            smu.compliance = abs(vals[3])

    def _ti(self, args: list[str]) -> str:
        vals = _floats(args, 1, 2)
        smu = self._smu(vals[0])
        reading = self._measure(smu.slot)
        if reading.kind != "I":
            reading = flex_data.Reading(0.0, 0, smu.slot, "I")
        return self._out([reading])

    def _tv(self, args: list[str]) -> str:
        vals = _floats(args, 1, 2)
        smu = self._smu(vals[0])
        self._elapse(self.model.cal.transfer.read_time_s)
        return self._out([flex_data.Reading(self._node_v(smu), 0, smu.slot, "V")])

    def _mm(self, args: list[str]) -> None:
        if not args:
            raise FlexError(103, "MM needs a mode")
        mode = int(_floats(args[:1], 1, 1)[0])
        if mode not in (1, 2, 3):
            raise FlexError(120, f"measurement mode {mode} is not simulated")
        chans = self._channel_list(args[1:])
        if any(c not in self.smus for c in chans):
            raise FlexError(121, "MM channels must be SMUs")
        self.mm_mode, self.mm_channels = mode, chans

    def _cmm(self, args: list[str]) -> None:
        vals = _floats(args, 2, 2)
        smu = self._smu(vals[0])
        if int(vals[1]) not in (0, 1, 2, 3, 4):
            raise FlexError(120, f"CMM mode {vals[1]:g}")
        smu.operation = int(vals[1])

    def _fmt(self, args: list[str]) -> None:
        vals = _floats(args, 1, 2)
        if int(vals[0]) not in (1, 2, 21, 22):
            raise FlexError(120, f"FMT {vals[0]:g} is not simulated (1, 2, 21, 22)")
        self.fmt = int(vals[0])
        self.fmt_mode = int(vals[1]) if len(vals) > 1 else 0

    def _aad(self, args: list[str]) -> None:
        vals = _floats(args, 2, 2)
        self._smu(vals[0]).adc = int(vals[1])

    def _ri(self, args: list[str]) -> None:
        vals = _floats(args, 2, 2)
        self._smu(vals[0]).i_range = int(vals[1])

    def _rv(self, args: list[str]) -> None:
        vals = _floats(args, 2, 2)
        self._smu(vals[0]).v_range = int(vals[1])

    def _ssr(self, args: list[str]) -> None:
        vals = _floats(args, 2, 2)
        self._smu(vals[0]).series_r = bool(vals[1])

    # ----- staircase sweep --------------------------------------------------------------
    def _wv(self, args: list[str]) -> None:
        vals = _floats(args, 6, 8)
        smu = self._smu(vals[0])
        mode, steps = int(vals[1]), int(vals[5])
        if mode not in (1, 2, 3, 4) or not 1 <= steps <= 10001:
            raise FlexError(120, f"sweep mode {mode} / steps {steps}")
        if max(abs(vals[3]), abs(vals[4])) > smu.lim.v_max:
            raise FlexError(120, f"sweep beyond +-{smu.lim.v_max:g} V")
        comp = None
        if len(vals) > 6:
            self._check_compliance(smu, vals[6])
            comp = abs(vals[6])
        self.sweep = (smu.slot, mode, int(vals[2]), vals[3], vals[4], steps, comp)

    def _wt(self, args: list[str]) -> None:
        vals = _floats(args, 2, 5)
        if any(v < 0 for v in vals):
            raise FlexError(120, "negative sweep timing")
        self.wt = tuple(vals + [0.0] * (5 - len(vals)))  # type: ignore[assignment]

    def _wm(self, args: list[str]) -> None:
        vals = _floats(args, 1, 2)
        self.wm = (int(vals[0]), int(vals[1]) if len(vals) > 1 else 1)

    def _sweep_points(self) -> np.ndarray:
        assert self.sweep is not None
        _, mode, _, start, stop, steps, _ = self.sweep
        if mode in (2, 4):
            if start == 0 or stop == 0 or np.sign(start) != np.sign(stop):
                raise FlexError(120, "log sweep needs start and stop of one sign")
            fwd = np.geomspace(start, stop, steps)
        else:
            fwd = np.linspace(start, stop, steps)
        return np.concatenate([fwd, fwd[::-1]]) if mode in (3, 4) else fwd

    def _run_sweep(self) -> str:
        if self.sweep is None or not self.mm_channels:
            raise FlexError(160, "WV and MM 2 with channels are needed before XE")
        src_ch, _, _, start, stop, _, comp = self.sweep
        src = self.smus[src_ch]
        if not src.connected:
            raise FlexError(150, f"channel {src_ch}")
        saved_comp = src.compliance
        if comp is not None:
            src.compliance = comp
        hold, delay = self.wt[0], self.wt[1]
        points = self._sweep_points()
        items: list[flex_data.Reading] = []
        aborted = False
        for n, v in enumerate(points):
            if aborted:
                readings = [flex_data.Reading(flex_data.DUMMY_VALUE, 1, c, "I")
                            for c in self.mm_channels]
            else:
                src.force, src.value = "V", float(v)
                self._elapse((hold if n == 0 else 0.0) + delay + self.wt[2])
                readings = self._measure_all(self.mm_channels)
                aborted = self.wm[0] == 2 and any(r.compliance for r in readings)
            items.extend(readings)
            if self.fmt_mode:
                items.append(flex_data.Reading(float(v), 0, src_ch, "v" if self.fmt >= 21
                                               else "V"))
        src.value = start if self.wm[1] == 1 else stop
        src.compliance = saved_comp
        return self._out(items)

    # ----- pulsed SMU -------------------------------------------------------------------
    def _pt(self, args: list[str]) -> None:
        vals = _floats(args, 2, 4)
        hold, width = vals[0], vals[1]
        period = vals[2] if len(vals) > 2 else 0.0
        if not 5e-4 <= width <= 2.0 or (period and period < width):
            raise FlexError(120, f"pulse width {width:g} s / period {period:g} s")
        self.pt = (hold, width, period)

    def _pv(self, args: list[str]) -> None:
        vals = _floats(args, 4, 6)
        smu = self._smu(vals[0])
        if max(abs(vals[2]), abs(vals[3])) > smu.lim.v_max:
            raise FlexError(120, f"pulse beyond +-{smu.lim.v_max:g} V")
        comp = abs(vals[4]) if len(vals) > 4 else smu.compliance
        self._check_compliance(smu, comp)
        if not smu.connected:
            raise FlexError(150, f"channel {smu.slot}")
        smu.pulse = (vals[2], vals[3], comp)
        smu.force, smu.value = "V", vals[2]

    def _run_pulsed_spot(self) -> str:
        pulsed = [s for s in self.smus.values() if s.pulse is not None and s.connected]
        if not pulsed or not self.mm_channels:
            raise FlexError(160, "PV and MM 3 with a channel are needed before XE")
        hold, width, period = self.pt
        period = period or max(5e-3, width + 2e-3)
        self._elapse(hold)
        for s in pulsed:
            s.value = s.pulse[1]  # type: ignore[index]
        self._elapse(width)
        readings = self._measure_all(self.mm_channels)
        for s in pulsed:
            s.value = s.pulse[0]  # type: ignore[index]
        self._elapse(period - width)
        return self._out(readings)

    def _xe(self, args: list[str]) -> str:
        if self.mm_mode == 2:
            return self._run_sweep()
        if self.mm_mode == 3:
            return self._run_pulsed_spot()
        if not self.mm_channels:
            raise FlexError(160, "MM 1 with channels is needed before XE")
        return self._out(self._measure_all(self.mm_channels))

    def _pa(self, args: list[str]) -> None:
        vals = _floats(args, 0, 1)
        seconds = vals[0] if vals else 0.0
        if not 0 <= seconds <= 655.35:
            raise FlexError(120, f"PA {seconds:g} s")
        self._elapse(seconds)

    # ----- SPGU -------------------------------------------------------------------------
    def _sim(self, args: list[str]) -> None:
        if int(_floats(args, 1, 1)[0]) != 0:
            raise FlexError(120, "only the PG operation mode (SIM 0) is simulated")

    def _spm(self, args: list[str]) -> None:
        vals = _floats(args, 2, 3)
        out = self._spgu_out(vals[0])
        if int(vals[1]) not in (0, 1, 2):
            raise FlexError(120, f"SPM mode {vals[1]:g}")
        out.mode, out.applied = int(vals[1]), False

    def _spt(self, args: list[str]) -> None:
        vals = _floats(args, 6, 6)
        out = self._spgu_out(vals[0])
        if not 1e-8 <= vals[3] <= 10.0 or min(vals[2], vals[4], vals[5]) < 0:
            raise FlexError(120, f"SPGU timing {vals[2:]}")
        out.delay, out.width, out.lead, out.trail = vals[2], vals[3], vals[4], vals[5]
        out.applied = False

    def _spv(self, args: list[str]) -> None:
        vals = _floats(args, 3, 4)
        out = self._spgu_out(vals[0])
        base, peak = vals[2], vals[3] if len(vals) > 3 else vals[2]
        if max(abs(base), abs(peak)) > MODULES["B1525A"].v_max:
            raise FlexError(120, "SPGU levels beyond +-40 V")
        out.base, out.peak, out.applied = base, peak, False

    def _spper(self, args: list[str]) -> None:
        period = _floats(args, 1, 1)[0]
        if not 2e-8 <= period <= 10.0:
            raise FlexError(120, f"SPGU period {period:g} s")
        self.spgu_period = period

    def _sprm(self, args: list[str]) -> None:
        vals = _floats(args, 1, 2)
        mode = int(vals[0])
        if mode not in (0, 1, 2):
            raise FlexError(120, f"SPRM mode {mode}")
        self.spgu_run = (mode, vals[1] if len(vals) > 1 else 1.0)

    def _spupd(self, args: list[str]) -> None:
        chans = [int(v) for v in _floats(args, 0, 20)] or list(self.spgus)
        for ch in chans:
            self._spgu_out(ch).applied = True

    def _srp(self, args: list[str]) -> None:
        out = self.spgus.get(self.spgu_ch) if self.spgu_ch is not None else None
        mode, value = self.spgu_run
        if out is None or not out.connected or not out.applied or out.mode != 1:
            return  # nothing wired to the device runs
        if mode != 1:
            raise FlexError(120, "the simulated SPGU runs pulse counts only (SPRM 1,N)")
        period = max(self.spgu_period, out.delay + out.width + out.lead + out.trail)
        for _ in range(int(value)):
            self._elapse(out.delay, out.base)
            self._elapse(out.width + (out.lead + out.trail) / 2, out.peak)
            self._elapse(period - out.delay - out.width - (out.lead + out.trail) / 2, out.base)
