"""`visa://RESOURCE` — a device wired to a Keysight B1500A parameter analyzer (or an array of
them, through a switch matrix).

Wiring (defaults in brackets, all URL options):

* `gate=N` [1]  — SMU slot forcing the gate (DC bias, sweeps, pulses of >= 0.5 ms);
* `drain=N` [2] — SMU slot forcing V_ds and measuring I_ds;
* the source terminal goes to the ground unit (GNDU);
* `spgu=CH` [first SPGU output found by `UNT?`, `0` = none] — SPGU output reaching the gate
  through an SMU/PG selector; gate pulses use it when present (any width the board allows),
  otherwise the gate SMU's pulsed source (0.5 ms..2 s).
* `board=NAME` [sim] — board file whose limits apply; `compliance=A` lowers the drain and gate
  current compliance below the board's; `timeout=S` [10] is the VISA timeout.

Without a matrix the array is the single wired device (1x1); other devices are reached by
moving the probes between runs. With `matrix=RESOURCE` (a Keysight B2200A/B2201A, wiring in
`neuroflow_hil/instruments/b2200/wiring.py`) and `rows=R&cols=C` [board shape] the array is
R x C: each read routes the devices to the drain SMU one after another, and devices sharing a
pulse shape get their pulse at once with their gates in parallel on the gate line.
`RESOURCE` is any VISA resource string,
e.g. `TCPIP0::192.168.0.5::5025::SOCKET` (pyvisa-py), `GPIB0::17::INSTR@ivi` (a vendor VISA),
or `GPIB0::17::INSTR@sim` (pyvisa-sim with the bundled grammar file, no device physics).
"""

from __future__ import annotations

from dataclasses import replace
from urllib.parse import unquote

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.boards import Board, Limits, load_board
from neuroflow_hil.driver.chip import Chip, ChipInfo
from neuroflow_hil.driver.errors import ConfigError, LimitError
from neuroflow_hil.driver.registry import query_params
from neuroflow_hil.instruments.b1500.driver import B1500, Guard
from neuroflow_hil.instruments.b1500.limits import check_pulse_width
from neuroflow_hil.instruments.b2200.driver import SwitchMatrix
from neuroflow_hil.instruments.b2200.wiring import ArrayWiring

MAX_STEPS = 10001  # points per WV sweep
STEP_TOL_V = 1e-6  # the instrument re-computes the steps from start/stop

_OPTIONS = {
    "gate": int, "drain": int, "spgu": int, "board": str, "compliance": float, "timeout": float,
    "matrix": str, "rows": int, "cols": int,
}


def split_resource(url: str) -> tuple[str, str]:
    """`visa://GPIB0::17::INSTR@sim?gate=1` -> ("GPIB0::17::INSTR", "@sim")."""
    body = url.split("://", 1)[1].split("?", 1)[0]
    resource, at, lib = unquote(body).partition("@")
    if not resource:
        raise ConfigError(f"{url!r} names no VISA resource (e.g. visa://TCPIP0::host::5025::SOCKET)")
    return resource, f"@{lib}" if at else "@py"


class VisaChip(Chip):
    scheme = "visa"

    def __init__(
        self,
        url: str,
        board: Board,
        instrument: B1500,
        gate: int = 1,
        drain: int = 2,
        spgu: int | None = None,
        compliance_a: float | None = None,
        matrix: SwitchMatrix | None = None,
    ) -> None:
        rows, cols = (matrix.wiring.rows, matrix.wiring.cols) if matrix else (1, 1)
        limits = instrument_limits(board.limits, instrument, gate, drain, spgu)
        super().__init__(url, Board(board.name, board.description, rows, cols, limits,
                                    board.path, board.raw))
        self.b1500 = instrument
        self.matrix = matrix
        self.gate, self.drain, self.spgu = gate, drain, spgu
        self.compliance_a = compliance_a or limits.compliance_a
        self._forced: dict[int, float] = {}
        instrument.reset()
        instrument.setup(fmt=21)
        wired = [gate, drain] + ([spgu] if spgu else [])
        instrument.connect(wired)
        if spgu:
            instrument.spgu_setup(spgu)
        self._force(drain, 0.0)
        self._force(gate, 0.0)

    @classmethod
    def from_url(cls, url: str) -> VisaChip:
        opts = query_params(url, _OPTIONS)
        resource, lib = split_resource(url)
        board = load_board(str(opts.get("board", "sim")))
        gate, drain = int(opts.get("gate", 1)), int(opts.get("drain", 2))  # type: ignore[arg-type]
        if gate == drain:
            raise ConfigError(f"{url!r}: gate and drain must be different SMUs")
        comp = opts.get("compliance")
        if comp is not None and not 0 < float(comp) <= board.limits.compliance_a:  # type: ignore[arg-type]
            raise LimitError(
                f"compliance {comp} A must be above 0 and at most the board limit "
                f"{board.limits.compliance_a:g} A"
            )
        guard = Guard(board.limits, {gate: "gate", drain: "drain"})
        instrument = B1500.open(
            resource, lib, float(opts.get("timeout", 10.0)), guard  # type: ignore[arg-type]
        )
        try:
            for role, ch in (("gate", gate), ("drain", drain)):
                if instrument.modules.get(ch) is None or instrument.module(ch).kind != "SMU":
                    raise ConfigError(f"{url!r}: {role}={ch} is not an SMU slot of this B1500")
            spgu = opts.get("spgu")
            if spgu is None:
                slots = [s for s, m in instrument.modules.items() if m == "B1525A"]
                spgu = slots[0] * 100 + 1 if slots else 0
            spgu = int(spgu)  # type: ignore[arg-type]
            if spgu:
                instrument.module(spgu)
                guard.roles[spgu] = "gate"
            matrix = None
            if opts.get("matrix"):
                m_res, _, m_lib = str(opts["matrix"]).partition("@")
                wiring = ArrayWiring(int(opts.get("rows", board.rows)),  # type: ignore[arg-type]
                                     int(opts.get("cols", board.cols)))  # type: ignore[arg-type]
                matrix = SwitchMatrix.open(m_res, f"@{m_lib}" if m_lib else lib, wiring,
                                           float(opts.get("timeout", 10.0)))  # type: ignore[arg-type]
            elif "rows" in opts or "cols" in opts:
                raise ConfigError(f"{url!r}: rows/cols need a switch matrix (matrix=RESOURCE)")
            try:
                return cls(url, board, instrument, gate, drain, spgu or None,
                           float(comp) if comp is not None else None,  # type: ignore[arg-type]
                           matrix)
            except BaseException:
                if matrix is not None:
                    matrix.close()
                raise
        except BaseException:
            instrument.close()
            raise

    # ----- helpers ----------------------------------------------------------------------
    def _route(self, kind: str, cells: list[tuple[int, int]]) -> None:
        """Through the matrix, connect one device to measure or several gates to pulse.
        Gate and drain go to 0 V first: relays never switch a live line."""
        if self.matrix is None or self.matrix.routed == (kind, tuple(cells)):
            return
        self._force(self.gate, 0.0)
        self._force(self.drain, 0.0)
        self.matrix.route(kind, cells)

    def _force(self, ch: int, volts: float) -> None:
        """DV only when the value changes: every command costs a round trip plus ERRX?."""
        if self._forced.get(ch) != volts:
            self.b1500.force_voltage(ch, volts, self.compliance_a)
            self._forced[ch] = volts

    def _check_instrument_pulse(self, amp: float, width: float) -> None:
        ch = self.spgu or self.gate
        lim = self.b1500.module(ch)
        if abs(amp) > lim.v_max:
            raise LimitError(f"pulse {amp:g} V is beyond the {lim.model} range +-{lim.v_max:g} V")
        check_pulse_width(lim, width, f"gate pulse via the {lim.model}")

    # ----- hooks ------------------------------------------------------------------------
    def _info(self) -> ChipInfo:
        idn = [s.strip() for s in self.b1500.identity.split(",")] + ["", "", "", ""]
        return ChipInfo(
            backend="visa",
            url=self.url,
            rows=self.shape[0],
            cols=self.shape[1],
            board=self.board.name,
            limits=self.limits,
            firmware_version=idn[3],
            model_version="",  # a measured device has no model; the analyzer is in extra
            serial=idn[2],
            extra={
                "identity": self.b1500.identity,
                "modules": {str(s): m for s, m in self.b1500.modules.items()},
                "wiring": {"gate": self.gate, "drain": self.drain, "source": "GNDU",
                           "spgu": self.spgu or 0},
                "compliance_a": self.compliance_a,
                "matrix": self.matrix.identity if self.matrix else "",
            },
        )

    def _apply_pulses(self, amps: NDArray[np.float64], widths: NDArray[np.float64]) -> None:
        # Devices sharing one pulse shape get it at once, their gates in parallel.
        groups: dict[tuple[float, float], list[tuple[int, int]]] = {}
        for i, j in zip(*np.nonzero(amps), strict=True):
            groups.setdefault((float(amps[i, j]), float(widths[i, j])), []).append((i, j))
        for amp, width in groups:
            self._check_instrument_pulse(amp, width)
        for (amp, width), cells in groups.items():
            self._route("gates", cells)
            self._pulse(amp, width)

    def _pulse(self, amp: float, width: float) -> None:
        if self.spgu:
            self._force(self.gate, 0.0)
            self.b1500.spgu_pulse(self.spgu, amp, width)
        else:
            self.b1500.smu_pulse(self.gate, amp, width, 0.0, self.compliance_a)
            self._forced[self.gate] = 0.0  # the pulsed source rests at its 0 V base

    def _read_currents(self, vds_v: float, vgs_v: float) -> NDArray[np.float64]:
        out = np.empty(self.shape)
        for cell in np.ndindex(*self.shape):
            self._route("measure", [cell])
            self._force(self.gate, vgs_v)
            self._force(self.drain, vds_v)
            out[cell] = self.b1500.spot_current(self.drain).value
            self._force(self.gate, 0.0)
        return out

    def _sweep_transfer(
        self, cell: tuple[int, int], vgs: NDArray[np.float64], vds_v: float, dwell_s: float
    ) -> NDArray[np.float64]:
        self._route("measure", [cell])
        self._force(self.drain, vds_v)
        out = np.concatenate([self._sweep_segment(seg, dwell_s) for seg in _segments(vgs)])
        self._forced.pop(self.gate, None)  # the sweep left the gate at its start value
        self._force(self.gate, 0.0)
        return out

    def _sweep_segment(self, seg: tuple[float, float, int, bool], dwell_s: float) -> NDArray:
        start, stop, steps, double = seg
        readings = self.b1500.staircase_sweep(
            self.gate, start, stop, steps, [self.drain], double=double,
            compliance_a=self.compliance_a, delay_s=dwell_s,
        )
        return np.array([r.value for r in readings], dtype=np.float64)

    def _wait(self, seconds: float) -> None:
        self._force(self.gate, 0.0)
        self.b1500.pause(seconds)

    def _safe(self) -> None:
        self.b1500.zero()
        self._forced = {ch: 0.0 for ch in self._forced}

    def _close(self) -> None:
        try:
            self.b1500.disconnect()
            if self.matrix is not None:
                self.matrix.close()
        finally:
            self.b1500.close()


def instrument_limits(
    board: Limits, instrument: B1500, gate: int, drain: int, spgu: int | None
) -> Limits:
    """The board limits narrowed to what the wired modules can do, so that every check made
    against `chip.limits` (the driver's and a procedure's up-front budget) also refuses what
    the analyzer cannot do — before anything is sent."""
    pulser = instrument.module(spgu or gate)
    gate_smu, drain_smu = instrument.module(gate), instrument.module(drain)
    return replace(
        board,
        vgs_max_abs_v=min(board.vgs_max_abs_v, pulser.v_max, gate_smu.v_max),
        read_vgs_max_abs_v=min(board.read_vgs_max_abs_v, gate_smu.v_max),
        pulse_width_min_s=max(board.pulse_width_min_s, pulser.pulse_width_min_s),
        pulse_width_max_s=min(board.pulse_width_max_s, pulser.pulse_width_max_s),
        vds_min_v=max(board.vds_min_v, -drain_smu.v_max),
        vds_max_v=min(board.vds_max_v, drain_smu.v_max),
        compliance_a=min(board.compliance_a, drain_smu.i_max, gate_smu.i_max),
    )


def _segments(v: NDArray[np.float64]) -> list[tuple[float, float, int, bool]]:
    """Split a gate sequence into linear staircase sweeps the instrument runs on its own
    timing: (start, stop, steps, double). An exact up-down sweep is one double sweep; anything
    else becomes maximal evenly stepped runs (a lone point is a one-step sweep)."""
    n = v.size
    half = n // 2
    if n % 2 == 0 and 2 <= half <= MAX_STEPS:
        fwd = v[:half]
        if np.allclose(v[half:], fwd[::-1], atol=STEP_TOL_V) and _is_linear(fwd):
            return [(float(fwd[0]), float(fwd[-1]), half, True)]
    segs = []
    i = 0
    while i < n:
        j = i
        if i + 1 < n:
            step = v[i + 1] - v[i]
            j = i + 1
            while j + 1 < n and j - i + 1 < MAX_STEPS and abs(v[j + 1] - v[j] - step) <= STEP_TOL_V:
                j += 1
        segs.append((float(v[i]), float(v[j]), j - i + 1, False))
        i = j + 1
    return segs


def _is_linear(v: NDArray[np.float64]) -> bool:
    return bool(np.allclose(v, np.linspace(v[0], v[-1], v.size), atol=STEP_TOL_V))
