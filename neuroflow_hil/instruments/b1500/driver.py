"""Keysight B1500A controller over pyvisa, speaking FLEX.

Every command is followed by `ERRX?`; a non-zero error code raises `InstrumentError` naming
the command. Each request is checked against the module's limits (and, when a `Guard` is
given, against the board limits of the channel's role) before a single byte is sent.
Measurement data comes back in the `FMT` format chosen at `setup()` (21: 13 digits with a
3-digit status field, so compliance shows in every data item).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path

import pyvisa
import pyvisa.errors

from neuroflow_hil.driver.boards import Limits
from neuroflow_hil.driver.errors import ChipError, LimitError
from neuroflow_hil.instruments.b1500 import commands as cmd
from neuroflow_hil.instruments.b1500 import data as flex_data
from neuroflow_hil.instruments.b1500.limits import (
    ModuleLimits,
    check_force,
    check_pulse_width,
    module_limits,
)
from neuroflow_hil.instruments.visa_io import open_instrument, visa_call

SIM_YAML = Path(__file__).with_name("sim.yaml")
PA_MAX_S = 655.35
ERROR_QUEUE_DEPTH = 100
SPGU_POLL_S = 1e-3


class InstrumentError(ChipError):
    """The analyzer reported an error (`ERRX?`) for a command."""


@dataclass(frozen=True)
class Guard:
    """Board limits per channel role: `gate` channels obey |V_gs|, `drain` channels V_ds."""

    limits: Limits
    roles: dict[int, str] = field(default_factory=dict)

    def check_voltage(self, ch: int, volts: float, what: str) -> None:
        role, lim = self.roles.get(ch), self.limits
        if role == "gate" and abs(volts) > lim.vgs_max_abs_v:
            raise LimitError(
                f"{what}: gate {volts:g} V exceeds the board limit {lim.vgs_max_abs_v:g} V"
            )
        if role == "drain" and not lim.vds_min_v <= volts <= lim.vds_max_v:
            raise LimitError(
                f"{what}: drain {volts:g} V is outside the board range "
                f"{lim.vds_min_v:g}..{lim.vds_max_v:g} V"
            )

    def check_compliance(self, compliance_a: float | None, what: str) -> None:
        if compliance_a is not None and abs(compliance_a) > self.limits.compliance_a:
            raise LimitError(
                f"{what}: compliance {compliance_a:g} A exceeds the board limit "
                f"{self.limits.compliance_a:g} A"
            )

    def check_width(self, width_s: float, what: str) -> None:
        lim = self.limits
        if not lim.pulse_width_min_s <= width_s <= lim.pulse_width_max_s:
            raise LimitError(
                f"{what}: width {width_s:g} s is outside the board range "
                f"{lim.pulse_width_min_s:g}..{lim.pulse_width_max_s:g} s"
            )

    def check_command(self, command: str) -> None:
        """The safety net under raw `write()`s: parse every FLEX command that sets an output
        on a guarded channel and refuse what the typed methods would refuse."""
        for part in command.split(";"):
            m = re.match(r"^\s*([A-Za-z]+)\s*(.*)$", part)
            if m is None:
                continue
            name = m[1].upper()
            try:
                args = [float(a) for a in m[2].split(",")] if m[2].strip() else []
            except ValueError:
                continue  # not numeric: the instrument rejects it itself
            if not args:
                continue
            ch = int(args[0])
            what = f"{name} on channel {ch}"
            guarded = ch in self.roles
            values = {"DV": [2], "PV": [2, 3], "WV": [3, 4], "SPV": [2, 3]}.get(name)
            comp = {"DV": 3, "PV": 4, "WV": 6}.get(name)
            if values is not None and guarded:
                for k in values:
                    if k < len(args):
                        self.check_voltage(ch, args[k], what)
                if comp is not None and comp < len(args):
                    self.check_compliance(args[comp], what)
            elif name in ("DI", "PI", "WI", "WSI") and guarded:
                raise LimitError(f"{what}: current forcing on a wired terminal is not allowed")
            elif name == "SPT" and guarded and len(args) > 3:
                self.check_width(args[3], what)
            elif name == "PT" and len(args) > 1 and "gate" in self.roles.values():
                self.check_width(args[1], "PT")


def parse_modules(unt: str) -> dict[int, str]:
    """`UNT?` reply -> {slot: model} for the installed modules."""
    out = {}
    for slot, (model, _rev) in enumerate(re.findall(r";?([\w/]+),(\d+)", unt), start=1):
        if model != "0":
            out[slot] = model
    return out


def _finite(value: float, what: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise LimitError(f"{what} must be a finite number, got {value!r}")
    return v


class B1500:
    """One analyzer session. Open with `B1500.open("TCPIP0::host::port::SOCKET")`."""

    def __init__(self, resource: pyvisa.resources.MessageBasedResource, guard: Guard | None = None):
        self.resource = resource
        self.guard = guard
        self.fmt = 1
        self._spgu_staged: dict[int, list[str]] = {}
        self.identity = self.query(cmd.idn_query(), check=False)
        self.modules = parse_modules(self.query(cmd.module_query(0), check=False))
        self._drain_errors()

    def _drain_errors(self) -> None:
        """Errors a previous session left in the queue are not ours: read them away."""
        for _ in range(ERROR_QUEUE_DEPTH):
            reply = self._io(self.resource.query, cmd.error_query())
            if re.match(r"^\s*[+-]?0+\s*,", reply):
                return
        raise InstrumentError("the B1500 error queue does not empty")

    @classmethod
    def open(
        cls,
        resource_name: str,
        visa_library: str = "@py",
        timeout_s: float = 10.0,
        guard: Guard | None = None,
    ) -> B1500:
        """Connect; `visa_library` is `@py` (pyvisa-py), `@sim` (the bundled YAML) or a path."""
        return open_instrument(
            resource_name, visa_library, SIM_YAML, "\r\n", timeout_s, "VISA resource",
            lambda res: cls(res, guard),  # type: ignore[arg-type]
        )

    # ----- transport --------------------------------------------------------------------
    def _io(self, fn, *args):  # noqa: ANN001, ANN202 - thin wrapper
        return visa_call("B1500", self.resource.resource_name, fn, *args)

    def check_errors(self, after: str = "") -> None:
        reply = self._io(self.resource.query, cmd.error_query()).strip()
        m = re.match(r'^\s*([+-]?\d+)\s*,\s*"?(.*?)"?\s*$', reply)
        if m is None:
            raise InstrumentError(f"unexpected ERRX? reply {reply!r}")
        if int(m[1]) != 0:
            where = f" after {after!r}" if after else ""
            raise InstrumentError(f"B1500 error {int(m[1])}{where}: {m[2]}")

    def write(self, command: str) -> None:
        if self.guard is not None:
            self.guard.check_command(command)
        self._io(self.resource.write, command)
        self.check_errors(command)

    def query(self, command: str, check: bool = True) -> str:
        if self.guard is not None:
            self.guard.check_command(command)
        reply = self._io(self.resource.query, command).strip()
        if check:
            self.check_errors(command)
        return reply

    def read_data(self, command: str) -> list[flex_data.Reading]:
        return flex_data.parse(self.query(command), self.fmt)

    @contextmanager
    def _timeout(self, seconds: float) -> Iterator[None]:
        """Long instrument operations (sweeps, PA) need a VISA timeout beyond their length."""
        old = self.resource.timeout
        if old is None:  # already waits forever
            yield
            return
        self.resource.timeout = max(old, int((seconds + 10.0) * 1000))
        try:
            yield
        finally:
            self.resource.timeout = old

    def close(self) -> None:
        with suppress(pyvisa.errors.Error, OSError):
            self.resource.close()

    # ----- module limits ----------------------------------------------------------------
    def module(self, ch: int) -> ModuleLimits:
        slot = ch // 100 if ch > 10 else ch
        if slot not in self.modules:
            raise LimitError(
                f"channel {ch}: no module in slot {slot}; installed: "
                + ", ".join(f"{s}={m}" for s, m in sorted(self.modules.items()))
            )
        lim = module_limits(self.modules[slot])
        if (ch > 10) != (lim.kind == "SPGU"):
            raise LimitError(f"channel {ch} is not a channel of the {lim.model} in slot {slot}")
        return lim

    def _check_force(self, ch: int, volts: float, compliance_a: float | None, what: str) -> None:
        volts = _finite(volts, what)
        check_force(self.module(ch), volts, compliance_a, what)
        if self.guard is not None:
            self.guard.check_voltage(ch, volts, what)
            self.guard.check_compliance(compliance_a, what)

    # ----- setup ------------------------------------------------------------------------
    def reset(self) -> None:
        self._spgu_staged.clear()
        self.write(cmd.reset())
        self.fmt = 1

    def setup(self, fmt: int = 21) -> None:
        """Select the data format this session parses."""
        self.write(cmd.data_format(fmt, 0))
        self.fmt = fmt

    def set_adc(self, ch: int, adc: int, mode: int = cmd.AdcMode.AUTO,
                coeff: float | None = None) -> None:
        """Which A/D converter a channel uses (AAD) and that converter's integration (AIT)."""
        self.module(ch)
        self.write(cmd.adc_select(ch, adc))
        self.write(cmd.adc_integration(adc, mode, coeff))

    def set_current_range(self, ch: int, code: int) -> None:
        """Current measurement range (RI): `IRange` code, negative for a fixed range."""
        self.module(ch)
        self.write(cmd.current_range(ch, code))

    def connect(self, channels: Iterable[int]) -> None:
        chans = list(channels)
        for ch in chans:
            self.module(ch)
        self.write(cmd.connect(chans))

    def disconnect(self, channels: Iterable[int] | None = None) -> None:
        self.write(cmd.disconnect(None if channels is None else list(channels)))

    def zero(self) -> None:
        """All outputs to 0 V at once."""
        self.write(cmd.zero_all())

    # ----- spot -------------------------------------------------------------------------
    def force_voltage(self, ch: int, volts: float, compliance_a: float | None = None) -> None:
        self._check_force(ch, volts, compliance_a, f"DV on channel {ch}")
        self.write(cmd.force_voltage(ch, volts, compliance_a))

    def force_current(self, ch: int, amps: float, compliance_v: float | None = None) -> None:
        """`DI` on a spare SMU; a guarded (wired) terminal refuses current forcing."""
        lim = self.module(ch)
        amps = _finite(amps, f"DI on channel {ch}")
        if abs(amps) > lim.i_max:
            raise LimitError(f"DI on channel {ch}: {amps:g} A beyond the {lim.model} range")
        if compliance_v is not None:
            self._check_force(ch, compliance_v, None, f"DI compliance on channel {ch}")
        self.write(cmd.force_current(ch, amps, compliance_v))

    def spot_current(self, ch: int) -> flex_data.Reading:
        """`TI`: one current reading, with its status (compliance shows as `.compliance`)."""
        self.module(ch)
        (reading,) = self.read_data(cmd.measure_current(ch))
        return reading

    def spot_voltage(self, ch: int) -> flex_data.Reading:
        self.module(ch)
        (reading,) = self.read_data(cmd.measure_voltage(ch))
        return reading

    # ----- sweep ------------------------------------------------------------------------
    def staircase_sweep(
        self,
        source: int,
        start_v: float,
        stop_v: float,
        steps: int,
        measure: Iterable[int],
        double: bool = False,
        compliance_a: float | None = None,
        hold_s: float = 0.0,
        delay_s: float = 0.0,
        abort_at_compliance: bool = False,
    ) -> list[flex_data.Reading]:
        """A linear staircase sweep of `source` (WV/WT/WM + MM 2 + XE); readings in order
        step by step, one per measured channel."""
        for v in (start_v, stop_v):
            self._check_force(source, v, compliance_a, f"sweep on channel {source}")
        chans = list(measure)
        for ch in chans:
            self.module(ch)
        mode = cmd.SweepMode.LINEAR_DOUBLE if double else cmd.SweepMode.LINEAR_SINGLE
        wv = cmd.sweep_voltage(source, mode, start_v, stop_v, steps, compliance_a)
        wt = cmd.sweep_timing(hold_s, delay_s)
        self.write(wt)
        # The output stays where the sweep ended (start for a double sweep), so back-to-back
        # sweeps do not jump the gate.
        self.write(cmd.sweep_control(abort_at_compliance, 1 if double else 2))
        self.write(wv)
        self.write(cmd.measure_mode(cmd.MeasureMode.STAIRCASE_SWEEP, chans))
        points = steps * (2 if double else 1)
        with self._timeout(hold_s + points * (delay_s + 0.05)):
            readings = self.read_data(cmd.execute())
        if len(readings) != points * len(chans):
            raise InstrumentError(
                f"sweep returned {len(readings)} values, expected {points * len(chans)}"
            )
        return readings

    # ----- pulses -----------------------------------------------------------------------
    def smu_pulse(
        self,
        ch: int,
        peak_v: float,
        width_s: float,
        base_v: float = 0.0,
        compliance_a: float | None = None,
        period_s: float = 0.0,
    ) -> flex_data.Reading:
        """One pulse from a pulsed SMU source (PT/PV + MM 3 + XE); returns its reading."""
        what = f"SMU pulse on channel {ch}"
        width_s = _finite(width_s, what)
        self._check_force(ch, peak_v, compliance_a, what)
        self._check_force(ch, base_v, None, what)
        check_pulse_width(self.module(ch), width_s, what)
        if self.guard is not None:
            self.guard.check_width(width_s, what)
        pt = cmd.pulse_timing(0.0, width_s, period_s)
        pv = cmd.pulse_voltage(ch, base_v, peak_v, compliance_a)
        self.write(pt)
        self.write(pv)
        self.write(cmd.measure_mode(cmd.MeasureMode.PULSED_SPOT, [ch]))
        with self._timeout(max(period_s, width_s) + 1.0):
            (reading,) = self.read_data(cmd.execute())
        return reading

    def spgu_setup(self, ch: int) -> None:
        self.module(ch)
        self.write(cmd.spgu_operation(0))
        self._spgu_staged.pop(ch, None)
        self.write(cmd.spgu_output_mode(ch, cmd.SpguMode.TWO_LEVEL))

    def spgu_pulse(
        self, ch: int, peak_v: float, width_s: float, base_v: float = 0.0, count: int = 1
    ) -> None:
        """`count` two-level pulses from one SPGU output; returns when they are done."""
        what = f"SPGU pulse on channel {ch}"
        width_s = _finite(width_s, what)
        self._check_force(ch, peak_v, None, what)
        self._check_force(ch, base_v, None, what)
        check_pulse_width(self.module(ch), width_s, what)
        if self.guard is not None:
            self.guard.check_width(width_s, what)
        lead = trail = 2e-8
        period = float(f"{width_s + lead + trail + 1e-6:.6G}")
        msgs = [
            cmd.spgu_period(period),
            cmd.spgu_timing(ch, 1, 0.0, width_s, lead, trail),
            cmd.spgu_levels(ch, 1, base_v, peak_v),
            cmd.spgu_run_mode(cmd.SpguRunMode.COUNT, count),
        ]
        # Trains repeat one pulse shape (or alternate two amplitudes): send only the settings
        # that changed, then load them with SPUPD.
        staged = self._spgu_staged.pop(ch, [])
        changed = [m for k, m in enumerate(msgs) if k >= len(staged) or staged[k] != m]
        for m in changed:
            self.write(m)
        if changed:
            self.write(cmd.spgu_apply([ch]))
        self._spgu_staged[ch] = msgs
        self.write(cmd.spgu_run())
        deadline = time.monotonic() + count * period + 5.0
        while self.query(cmd.spgu_busy_query()) != "0":
            if time.monotonic() > deadline:
                self.write(cmd.spgu_stop())
                raise InstrumentError(f"{what}: the SPGU did not finish its pulses")
            time.sleep(SPGU_POLL_S)

    # ----- time -------------------------------------------------------------------------
    def pause(self, seconds: float) -> None:
        """Let `seconds` pass with the outputs held (PA, in chunks of at most 655.35 s)."""
        left = _finite(seconds, "pause")
        while left > 0:
            chunk = min(left, PA_MAX_S)
            with self._timeout(chunk):
                self.write(cmd.pause(round(chunk, 2) if chunk >= 0.01 else chunk))
            left -= chunk
