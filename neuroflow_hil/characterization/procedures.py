"""Characterisation procedures: the Fig. 2 sequences of `protocols`, streamed into a run store.

A procedure is a list of *blocks*, each one call of a `protocols` function. Every point the
protocol reports (its `on_point` callback) becomes one *step*, committed to the store as it
arrives together with the per-cell currents the chip returned for it (only sub-millisecond
bursts share a transaction). Resuming a run skips complete blocks; a block that was cut short
is measured again from its start (its partial points are kept, marked superseded), except
`endurance`, which continues at the cycle where it stopped.

Before anything reaches the chip, every voltage, width and bias the whole procedure will use
is checked against the chip's limits, and the whole procedure is rehearsed on a stand-in that
applies the chip's (and its instrument's) checks to every command, so a request beyond them
refuses with nothing sent.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.characterization import protocols as proto
from neuroflow_hil.characterization.store import Point, RunStore, deferred_signals
from neuroflow_hil.driver.boards import Limits
from neuroflow_hil.driver.chip import Chip, ChipInfo
from neuroflow_hil.driver.errors import ConfigError, LimitError

F64 = NDArray[np.float64]
MAX_SWEEP_POINTS = 200_000


# ----- parameters ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    help: str
    unit: str = ""
    kind: str = "float"  # float, int, floats (comma list), str

    def parse(self, raw: Any) -> Any:
        try:
            if self.kind == "floats":
                if isinstance(raw, str):
                    vals = [float(s) for s in raw.split(",") if s.strip()]
                else:
                    vals = [float(v) for v in raw]
                if not vals:
                    raise ValueError
                return vals
            if self.kind == "int":
                return int(raw)
            if self.kind == "str":
                return str(raw)
            v = float(raw)
        except (TypeError, ValueError):
            raise ConfigError(f"parameter {self.name} must be {self._what()}, got {raw!r}") from None
        if not np.isfinite(v):
            raise ConfigError(f"parameter {self.name} must be finite, got {raw!r}")
        return v

    def _what(self) -> str:
        return {
            "floats": "a comma-separated list of numbers",
            "int": "an integer",
            "str": "text",
        }.get(self.kind, "a number")


@dataclass(frozen=True)
class Block:
    """One protocol call: `size` steps starting at step `offset`."""

    offset: int
    size: int
    run: Callable[[Chip, Callable[[int, dict[str, float]], None], int], None]
    # run(chip, on_point, first_step_within_block): only endurance can start mid-block
    continuable: bool = False


@dataclass(frozen=True)
class Procedure:
    name: str
    summary: str
    params: tuple[Param, ...]
    x_name: str  # the stored `x` column: name and unit
    x_unit: str
    single_cell: bool
    plan: Callable[[dict[str, Any], tuple[int, int]], list[Block]] = field(repr=False)
    budget: Callable[[dict[str, Any]], dict[str, list[float]]] = field(repr=False)
    to_points: Callable[[dict[str, Any], tuple[int, int], int, dict[str, float], list[F64]], list[Point]] = (
        field(repr=False)
    )

    def resolve(self, given: dict[str, Any]) -> dict[str, Any]:
        """Defaults filled in, every value parsed; unknown names are an error."""
        known = {p.name: p for p in self.params}
        unknown = set(given) - set(known)
        if unknown:
            raise ConfigError(
                f"unknown parameter(s) for {self.name}: {', '.join(sorted(unknown))};"
                f" known: {', '.join(known)}"
            )
        out = {}
        for p in self.params:
            raw = given.get(p.name)
            out[p.name] = p.parse(p.default if raw is None else raw)
        for name in (
            "n_pulses",
            "cycles",
            "read_every",
            "reads_before",
            "reads_after",
            "pulses",
            "per_decade",
        ):
            if name in out and out[name] < 1:
                raise ConfigError(f"parameter {name} must be at least 1, got {out[name]}")
        for name in ("step_v", "t_min_s", "t_max_s"):
            if name in out and not out[name] > 0:
                raise ConfigError(f"parameter {name} must be positive, got {out[name]:g}")
        if "t_max_s" in out and out["t_max_s"] < out["t_min_s"]:
            raise ConfigError(f"t_max_s ({out['t_max_s']:g}) must not be below t_min_s ({out['t_min_s']:g})")
        if "step_v" in out:
            points = sum(2 * abs(vm) / out["step_v"] for vm in out["v_max"])
            if points > MAX_SWEEP_POINTS:
                raise ConfigError(
                    f"the sweeps would have {points:.0f} points (at most {MAX_SWEEP_POINTS});"
                    " use a larger step_v"
                )
        return out


# ----- limits: checked for the whole procedure before anything is sent -----------------------
def check_budget(proc: Procedure, params: dict[str, Any], limits: Limits) -> None:
    """Refuse (LimitError) if any voltage, width or bias the procedure will use is out of range."""
    b = proc.budget(params)
    for v in b.get("gate_v", []):
        if abs(v) > limits.vgs_max_abs_v:
            raise LimitError(
                f"{proc.name}: gate voltage {v:g} V exceeds the limit |V_gs| <="
                f" {limits.vgs_max_abs_v:g} V; nothing was sent"
            )
    for w in b.get("width_s", []):
        if not limits.pulse_width_min_s <= w <= limits.pulse_width_max_s:
            raise LimitError(
                f"{proc.name}: pulse width {w:g} s is outside {limits.pulse_width_min_s:g}.."
                f"{limits.pulse_width_max_s:g} s; nothing was sent"
            )
    for v in b.get("vds_v", []):
        if not limits.vds_min_v <= v <= limits.vds_max_v:
            raise LimitError(
                f"{proc.name}: V_ds {v:g} V is outside {limits.vds_min_v:g}..{limits.vds_max_v:g} V;"
                " nothing was sent"
            )
    for v in b.get("read_vgs_v", []):
        if abs(v) > limits.read_vgs_max_abs_v:
            raise LimitError(
                f"{proc.name}: read gate bias {v:g} V exceeds the read limit"
                f" {limits.read_vgs_max_abs_v:g} V; nothing was sent"
            )
    for w in b.get("wait_s", []):
        if not (np.isfinite(w) and w >= 0):
            raise LimitError(f"{proc.name}: wait time {w!r} s must be non-negative; nothing was sent")


def check_cell(cell: tuple[int, int], shape: tuple[int, int]) -> None:
    if not (0 <= cell[0] < shape[0] and 0 <= cell[1] < shape[1]):
        raise LimitError(f"cell {cell[0]},{cell[1]} is outside the {shape[0]}x{shape[1]} array")


# ----- points ------------------------------------------------------------------------------
def _cell_points(
    step: int, series: str, x: float, current: F64, cells: Sequence[tuple[int, int]]
) -> list[Point]:
    return [Point(step, series, i, j, x, float(current[i, j])) for i, j in cells]


def _all_cells(shape: tuple[int, int]) -> list[tuple[int, int]]:
    return [(i, j) for i in range(shape[0]) for j in range(shape[1])]


# ----- transfer ----------------------------------------------------------------------------
def _transfer_sweeps(p: dict[str, Any]) -> list[F64]:
    return [proto.sweep_voltages(vm, p["step_v"]) for vm in p["v_max"]]


def _transfer_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    blocks, off = [], 0
    for vm, sweep in zip(p["v_max"], _transfer_sweeps(p), strict=True):

        def run(chip: Chip, cb: Callable, first: int, vm: float = vm) -> None:
            proto.transfer(chip, cell, vm, p["step_v"], p["vds_v"], p["dwell_s"], on_point=cb)

        blocks.append(Block(off, sweep.size, run))
        off += sweep.size
    return blocks


def _transfer_points(p, cell, step, rec, reads):  # noqa: ANN001 - internal table entry
    return [Point(step, "sweep", cell[0], cell[1], rec["vgs_v"], rec["ids_a"])]


TRANSFER = Procedure(
    name="transfer",
    summary="Double gate sweep -V_max -> +V_max -> -V_max at fixed V_ds (Fig. 2b; several V_max: S4)",
    params=(
        Param("v_max", "10", "largest |V_gs| of the sweep; a list runs one sweep each", "V", "floats"),
        Param("step_v", 0.1, "gate voltage step", "V"),
        Param("vds_v", 1.0, "drain bias", "V"),
        Param("dwell_s", 5e-3, "time at each gate voltage", "s"),
    ),
    x_name="vgs_v",
    x_unit="V",
    single_cell=True,
    plan=_transfer_plan,
    budget=lambda p: {
        "gate_v": [max(p["v_max"]), -max(p["v_max"])],
        "width_s": [p["dwell_s"]],
        "vds_v": [p["vds_v"]],
    },
    to_points=_transfer_points,
)


# ----- pulse train -------------------------------------------------------------------------
def _train_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    def run(chip: Chip, cb: Callable, first: int) -> None:
        # Start from a depressed state of this device only, as the variation train does
        # for the whole array, so the train does not depend on what ran before.
        reset = np.zeros(chip.shape)
        reset[cell] = abs(p["reset_v"])
        for _ in range(p["n_pulses"]):
            chip.apply_pulses(reset, p["width_s"])
        proto.pulse_train(
            chip, p["n_pulses"], p["amplitude_v"], p["width_s"], p["vds_v"], [cell], on_point=cb
        )

    return [Block(0, 2 * p["n_pulses"], run)]


def _train_points(p, cell, step, rec, reads):  # noqa: ANN001
    series = "potentiate" if rec["amplitude_v"] < 0 else "depress"
    return _cell_points(step, series, step + 1, reads[-1], [cell])


PULSE_TRAIN = Procedure(
    name="pulse-train",
    summary="N negative then N positive gate pulses, I_ds read after each (Fig. 2c, 2f)",
    params=(
        Param("n_pulses", 16, "pulses of each sign", "", "int"),
        Param("amplitude_v", 7.5, "pulse amplitude (applied as -V then +V)", "V"),
        Param("width_s", 1e-3, "pulse width", "s"),
        Param("vds_v", 1.0, "read drain bias", "V"),
        Param("reset_v", 7.5, "|V| of the depressing start pulses (as many as the train has)", "V"),
    ),
    x_name="pulse",
    x_unit="",
    single_cell=True,
    plan=_train_plan,
    budget=lambda p: {
        "gate_v": [abs(p["amplitude_v"]), abs(p["reset_v"])],
        "width_s": [p["width_s"]],
        "vds_v": [p["vds_v"]],
    },
    to_points=_train_points,
)


# ----- amplitude / width (ΔG) --------------------------------------------------------------
def _amplitude_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    blocks = []
    for n, a in enumerate(p["amplitudes_v"]):

        def run(chip: Chip, cb: Callable, first: int, a: float = a) -> None:
            proto.amplitude_dependence(chip, [a], p["width_s"], cell, p["vds_v"], p["reset_v"], on_point=cb)

        blocks.append(Block(n, 1, run))
    return blocks


def _width_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    blocks = []
    for n, w in enumerate(p["widths_s"]):

        def run(chip: Chip, cb: Callable, first: int, w: float = w) -> None:
            proto.width_dependence(chip, [w], p["amplitude_v"], cell, p["vds_v"], p["reset_v"], on_point=cb)

        blocks.append(Block(n, 1, run))
    return blocks


def _delta_points(key: str):  # noqa: ANN202
    def to_points(p, cell, step, rec, reads):  # noqa: ANN001
        before, after = reads[-2], reads[-1]
        x = rec[key]
        return _cell_points(step, "before", x, before, [cell]) + _cell_points(step, "after", x, after, [cell])

    return to_points


AMPLITUDE = Procedure(
    name="amplitude",
    summary="|ΔG| of one pulse vs pulse amplitude at fixed width, each from a reset state (Fig. 2d)",
    params=(
        Param("amplitudes_v", "-3,-4.5,-6,-7.5,-9,-10.5,-12", "pulse amplitudes", "V", "floats"),
        Param("width_s", 1e-3, "pulse width", "s"),
        Param("vds_v", 1.0, "read drain bias", "V"),
        Param("reset_v", 12.0, "|V| of the reset pulses before each point (opposite sign)", "V"),
    ),
    x_name="amplitude_v",
    x_unit="V",
    single_cell=True,
    plan=_amplitude_plan,
    budget=lambda p: {
        "gate_v": [*p["amplitudes_v"], p["reset_v"], -p["reset_v"]],
        "width_s": [p["width_s"], 1e-3],
        "vds_v": [p["vds_v"]],
    },
    to_points=_delta_points("amplitude_v"),
)

WIDTH = Procedure(
    name="width",
    summary="|ΔG| of one pulse vs pulse width at fixed amplitude, each from a reset state (Fig. 2d)",
    params=(
        Param("widths_s", "1e-5,3e-5,1e-4,3e-4,1e-3,3e-3,1e-2", "pulse widths", "s", "floats"),
        Param("amplitude_v", -7.5, "pulse amplitude", "V"),
        Param("vds_v", 1.0, "read drain bias", "V"),
        Param("reset_v", 12.0, "|V| of the reset pulses before each point (opposite sign)", "V"),
    ),
    x_name="width_s",
    x_unit="s",
    single_cell=True,
    plan=_width_plan,
    budget=lambda p: {
        "gate_v": [p["amplitude_v"], p["reset_v"], -p["reset_v"]],
        "width_s": [*p["widths_s"], 1e-3],
        "vds_v": [p["vds_v"]],
    },
    to_points=_delta_points("width_s"),
)


# ----- switching ---------------------------------------------------------------------------
def _switching_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    def run(chip: Chip, cb: Callable, first: int) -> None:
        proto.switching(
            chip,
            p["amplitude_v"],
            p["width_s"],
            cell,
            p["vgs_read_v"],
            p["vds_v"],
            p["reads_before"],
            p["reads_after"],
            p["read_interval_s"],
            p["reset_v"],
            on_point=cb,
        )

    return [Block(0, p["reads_before"] + p["reads_after"], run)]


def _switching_points(p, cell, step, rec, reads):  # noqa: ANN001
    return [Point(step, "trace", cell[0], cell[1], rec["time_s"], rec["ids_a"])]


SWITCHING = Procedure(
    name="switching",
    summary="I_ds trace around one short large gate pulse, from the opposite state (Fig. 2e)",
    params=(
        Param("amplitude_v", -15.0, "switching pulse amplitude", "V"),
        Param("width_s", 1e-4, "switching pulse width", "s"),
        Param("vgs_read_v", proto.SWITCHING_READ_VGS_V, "gate bias while reading", "V"),
        Param("vds_v", proto.SWITCHING_READ_VDS_V, "drain bias while reading", "V"),
        Param("reads_before", 10, "reads before the pulse", "", "int"),
        Param("reads_after", 10, "reads after the pulse", "", "int"),
        Param("read_interval_s", 1e-4, "time between reads", "s"),
        Param("reset_v", 15.0, "|V| of the reset pulses (opposite sign)", "V"),
    ),
    x_name="time_s",
    x_unit="s",
    single_cell=True,
    plan=_switching_plan,
    budget=lambda p: {
        "gate_v": [p["amplitude_v"], p["reset_v"], -p["reset_v"]],
        "width_s": [p["width_s"], 1e-3],
        "vds_v": [p["vds_v"]],
        "read_vgs_v": [p["vgs_read_v"]],
        "wait_s": [p["read_interval_s"]],
    },
    to_points=_switching_points,
)


# ----- endurance ---------------------------------------------------------------------------
def _endurance_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    def run(chip: Chip, cb: Callable, first: int) -> None:
        # `first` cycles are done (the last stored read); the protocol restarts after them.
        proto.endurance(
            chip,
            p["cycles"],
            p["amplitude_v"],
            p["width_s"],
            p["read_every"],
            p["vds_v"],
            start_cycle=first,
            on_point=lambda _i, r: cb(int(r["cycle"]) - 1, r),
        )

    # Steps are cycle numbers 1..cycles; only read cycles carry points.
    return [Block(1, p["cycles"], run, continuable=True)]


def _endurance_points(p, cell, step, rec, reads):  # noqa: ANN001
    high, low = reads[-2], reads[-1]
    cells = _all_cells(high.shape)
    return _cell_points(step, "high", step, high, cells) + _cell_points(step, "low", step, low, cells)


ENDURANCE = Procedure(
    name="endurance",
    summary="Program/erase cycles on every cell, high and low state read every k cycles (Fig. 2g)",
    params=(
        Param("cycles", 8000, "program/erase cycles", "", "int"),
        Param("amplitude_v", 15.0, "|V| of the program (-) and erase (+) pulses", "V"),
        Param("width_s", 1e-3, "pulse width", "s"),
        Param("read_every", 100, "read both states every k cycles", "", "int"),
        Param("vds_v", 1.0, "read drain bias", "V"),
    ),
    x_name="cycle",
    x_unit="",
    single_cell=False,
    plan=_endurance_plan,
    budget=lambda p: {
        "gate_v": [abs(p["amplitude_v"]), -abs(p["amplitude_v"])],
        "width_s": [p["width_s"]],
        "vds_v": [p["vds_v"]],
    },
    to_points=_endurance_points,
)


# ----- retention ---------------------------------------------------------------------------
def _retention_grid(p: dict[str, Any]) -> F64:
    return proto.log_time_grid(p["t_max_s"], p["per_decade"], p["t_min_s"])


def _retention_states(p: dict[str, Any]) -> list[str]:
    states = [s.strip() for s in p["states"].split(",") if s.strip()]
    bad = [s for s in states if s not in ("high", "low")]
    if bad or not states:
        raise ConfigError(f"retention states must be high and/or low, got {p['states']!r}")
    return states


def _retention_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    grid = _retention_grid(p)
    blocks = []
    for n, state in enumerate(_retention_states(p)):

        def run(chip: Chip, cb: Callable, first: int, state: str = state) -> None:
            proto.retention(
                chip,
                state,
                grid,
                p["pulses"],
                p["amplitude_v"],
                p["width_s"],
                p["vds_v"],
                on_point=lambda i, r: cb(i, {**r, "state_high": float(state == "high")}),
            )

        blocks.append(Block(n * grid.size, grid.size, run))
    return blocks


def _retention_points(p, cell, step, rec, reads):  # noqa: ANN001
    series = "high" if rec["state_high"] else "low"
    return _cell_points(step, series, rec["time_s"], reads[-1], _all_cells(reads[-1].shape))


RETENTION = Procedure(
    name="retention",
    summary="Program a state, then read it on a log time grid with the gates at 0 V (Fig. 2h)",
    params=(
        Param("states", "high,low", "which states, in order", "", "str"),
        Param("t_max_s", 1e4, "last read time", "s"),
        Param("t_min_s", 1.0, "first read time", "s"),
        Param("per_decade", 5, "reads per decade of time", "", "int"),
        Param("pulses", 10, "programming pulses before the reads", "", "int"),
        Param("amplitude_v", 15.0, "|V| of the programming pulses", "V"),
        Param("width_s", 1e-3, "programming pulse width", "s"),
        Param("vds_v", 1.0, "read drain bias", "V"),
    ),
    x_name="time_s",
    x_unit="s",
    single_cell=False,
    plan=_retention_plan,
    budget=lambda p: {
        "gate_v": [abs(p["amplitude_v"]), -abs(p["amplitude_v"])],
        "width_s": [p["width_s"]],
        "vds_v": [p["vds_v"]],
        "wait_s": [p["t_min_s"], p["t_max_s"] - p["t_min_s"]],
    },
    to_points=_retention_points,
)


# ----- variation ---------------------------------------------------------------------------
def _variation_plan(p: dict[str, Any], cell: tuple[int, int]) -> list[Block]:
    def run(chip: Chip, cb: Callable, first: int) -> None:
        proto.variation(
            chip, p["n_pulses"], p["amplitude_v"], p["width_s"], p["vds_v"], p["reset_v"], on_point=cb
        )

    return [Block(0, 2 * p["n_pulses"], run)]


def _variation_points(p, cell, step, rec, reads):  # noqa: ANN001
    series = "potentiate" if rec["amplitude_v"] < 0 else "depress"
    return _cell_points(step, series, step + 1, reads[-1], _all_cells(reads[-1].shape))


VARIATION = Procedure(
    name="variation",
    summary="The same pulse train on every device of the array: mean curve and spread (Fig. 2l)",
    params=(
        Param("n_pulses", 16, "pulses of each sign", "", "int"),
        Param("amplitude_v", 7.5, "pulse amplitude (applied as -V then +V)", "V"),
        Param("width_s", 1e-3, "pulse width", "s"),
        Param("vds_v", 1.0, "read drain bias", "V"),
        Param("reset_v", 7.5, "|V| of the common depressing start pulses", "V"),
    ),
    x_name="pulse",
    x_unit="",
    single_cell=False,
    plan=_variation_plan,
    budget=lambda p: {
        "gate_v": [abs(p["amplitude_v"]), -abs(p["amplitude_v"]), p["reset_v"]],
        "width_s": [p["width_s"]],
        "vds_v": [p["vds_v"]],
    },
    to_points=_variation_points,
)


PROCEDURES: dict[str, Procedure] = {
    p.name: p for p in (TRANSFER, PULSE_TRAIN, AMPLITUDE, WIDTH, SWITCHING, ENDURANCE, RETENTION, VARIATION)
}

#: `characterize all`: the Fig. 2 panels in order, with the parameters each target needs.
ALL_SEQUENCE: tuple[tuple[str, dict[str, Any]], ...] = (
    ("transfer", {"v_max": "5,7.5,10,12.5,15"}),
    ("pulse-train", {}),
    ("amplitude", {}),
    ("width", {}),
    ("switching", {}),
    ("pulse-train", {"n_pulses": 100, "width_s": 1e-4}),
    ("endurance", {}),
    ("retention", {}),
    ("variation", {}),
)


def get_procedure(name: str) -> Procedure:
    try:
        return PROCEDURES[name]
    except KeyError:
        raise ConfigError(f"unknown procedure {name!r}; known: {', '.join(PROCEDURES)}, all") from None


# ----- dry run: every command of the procedure checked before the first one is sent ----------
class _DryRun(Chip):
    """Stands in for the real chip while the whole procedure is rehearsed: the base class
    checks every call against the real chip's limits, and a backend's own instrument check
    (`_check_instrument_pulse(amplitude, width)`, e.g. a B1500A pulse module's width range)
    is applied to every pulse; nothing reaches the hardware."""

    def __init__(self, real: Chip) -> None:
        super().__init__(real.url, real.board)
        self.shape, self.limits = real.shape, real.limits
        self._instrument_check = getattr(real, "_check_instrument_pulse", None)
        self._zeros = np.full(real.shape, 1e-9)

    @classmethod
    def from_url(cls, url: str) -> Chip:  # pragma: no cover - never opened by URL
        raise NotImplementedError

    def _info(self) -> ChipInfo:  # pragma: no cover - procedures do not ask
        raise NotImplementedError

    def _apply_pulses(self, amps: F64, widths: F64) -> None:
        if self._instrument_check is not None:
            for idx in zip(*np.nonzero(amps), strict=True):
                self._instrument_check(float(amps[idx]), float(widths[idx]))

    def _read_currents(self, vds_v: float, vgs_v: float) -> F64:
        return self._zeros.copy()

    def _pulse_and_read(self, amps: F64, widths: F64, vds_v: float, vgs_v: float) -> F64:
        self._apply_pulses(amps, widths)
        return self._zeros.copy()

    def _sweep_transfer(self, cell: tuple[int, int], vgs: F64, vds_v: float, dwell_s: float) -> F64:
        return np.full(vgs.size, 1e-9)

    def _wait(self, seconds: float) -> None:
        pass

    def _safe(self) -> None:
        pass


def rehearse(chip: Chip, proc: Procedure, params: dict[str, Any], cell: tuple[int, int]) -> None:
    """Run the whole procedure against `_DryRun`; a LimitError names the procedure."""
    dry = _DryRun(chip)
    try:
        for block in proc.plan(params, cell):
            block.run(dry, lambda index, record: None, 0)
    except LimitError as exc:
        raise LimitError(f"{proc.name}: {exc}; nothing was sent") from None


# ----- running -----------------------------------------------------------------------------
class _Tap(Chip):
    """Passes every call to the real chip and keeps the full-array currents it returns."""

    def __init__(self, inner: Chip) -> None:
        super().__init__(inner.url, inner.board)
        self.shape = inner.shape
        self.inner = inner
        self.reads: list[F64] = []

    @classmethod
    def from_url(cls, url: str) -> Chip:  # pragma: no cover - never opened by URL
        raise NotImplementedError

    def _info(self) -> ChipInfo:
        return self.inner.info

    def _apply_pulses(self, amps: F64, widths: F64) -> None:
        self.inner.apply_pulses(amps, widths)

    def _read_currents(self, vds_v: float, vgs_v: float) -> F64:
        out = np.array(self.inner.read_currents(vds_v, vgs_v), dtype=np.float64)
        self.reads.append(out)
        return out

    def _pulse_and_read(self, amps: F64, widths: F64, vds_v: float, vgs_v: float) -> F64:
        out = np.array(self.inner.pulse_and_read(amps, widths, vds_v, vgs_v), dtype=np.float64)
        self.reads.append(out)
        return out

    def _sweep_transfer(self, cell: tuple[int, int], vgs: F64, vds_v: float, dwell_s: float) -> F64:
        return self.inner.sweep_transfer(cell, vgs, vds_v, dwell_s)

    def _wait(self, seconds: float) -> None:
        self.inner.wait(seconds)

    def _safe(self) -> None:
        self.inner.safe()

    def close(self) -> None:
        """The tap never closes the real chip; its owner does."""


#: Steps arriving closer together than this (bulk data, a simulated chip) share a commit ...
BURST_GAP_S = 1e-3
#: ... until the oldest of them has waited this long; any other step is committed at once.
COMMIT_INTERVAL_S = 0.05


class _StepWriter:
    """Commits whole steps: each at once, except bursts, which are batched for a short time."""

    def __init__(self, store: RunStore, run_id: int, interval_s: float) -> None:
        self.store, self.run_id, self.interval_s = store, run_id, interval_s
        self.pending: list[list[Point]] = []
        self.prev = float("-inf")
        self.oldest = 0.0

    def add(self, points: list[Point]) -> None:
        now = time.monotonic()
        burst = now - self.prev < BURST_GAP_S
        self.prev = now
        if not self.pending:
            self.oldest = now
        self.pending.append(points)
        if not burst or now - self.oldest >= self.interval_s:
            self.flush()

    def flush(self) -> None:
        with deferred_signals():  # stored and cleared together, or neither
            if self.pending:
                self.store.add_steps(self.run_id, self.pending)
                self.pending = []


@dataclass
class RunResult:
    run_id: int
    status: str
    steps: int


def chip_metadata(chip: Chip) -> dict[str, Any]:
    info = chip.info
    extra = info.extra or {}
    instrument = str(extra.get("instrument") or extra.get("identity") or extra.get("idn") or "")
    if not instrument:
        instrument = f"{info.backend} {info.serial}".strip()
    return {
        "chip_info": info.as_dict(),
        "instrument": instrument,
        "firmware_version": info.firmware_version,
        "calibration": info.calibration or info.model_version,
    }


def run_procedure(
    chip: Chip,
    store: RunStore,
    name: str,
    given: dict[str, Any] | None = None,
    cell: tuple[int, int] = (0, 0),
    resume: int | None = None,
    group_id: int | None = None,
    progress: bool = True,
    software_version: str = "",
    commit_interval_s: float = COMMIT_INTERVAL_S,
) -> RunResult:
    """Run (or resume) one procedure on `chip`, every step committed as it is measured.

    Each step is committed as it arrives, except bursts of steps less than 1 ms apart (bulk
    sweep data, a simulated chip measuring thousands per second, where one synced commit per
    step would dominate): those share a transaction for up to `commit_interval_s`, and the
    rest of a burst is committed when the next step comes or the block ends.

    Ctrl-C (KeyboardInterrupt) puts the chip in the safe state, marks the run aborted and
    re-raises; any other error marks it failed and re-raises. Points stored so far stay.
    """
    from tqdm import tqdm

    if resume is not None:
        rec = store.get_run(resume)
        if rec.procedure != name:
            raise ConfigError(f"run {resume} is a {rec.procedure} run, not {name}")
        if rec.status == "completed":
            raise ConfigError(f"run {resume} is already completed")
        if not rec.resumable:
            raise ConfigError(f"run {resume} is still running (process {rec.pid} on {rec.host})")
        proc = get_procedure(name)
        params = proc.resolve(rec.params["procedure"])
        cell = tuple(rec.params["cell"])  # type: ignore[assignment]
    else:
        proc = get_procedure(name)
        params = proc.resolve(given or {})

    check_cell(cell, chip.shape)
    check_budget(proc, params, chip.limits)
    rehearse(chip, proc, params, cell)
    blocks = proc.plan(params, cell)
    total = sum(b.size for b in blocks)

    meta = chip_metadata(chip)
    if resume is None:
        run_id = store.create_run(
            name,
            {"procedure": _jsonable(params), "cell": list(cell)},
            chip.url,
            meta["chip_info"],
            total,
            instrument=meta["instrument"],
            firmware_version=meta["firmware_version"],
            calibration=meta["calibration"],
            software_version=software_version,
            group_id=group_id,
        )
    else:
        run_id = resume
        store.mark_resumed(run_id, chip.url, meta["chip_info"])

    tap = _Tap(chip)
    writer = _StepWriter(store, run_id, commit_interval_s)
    bar = tqdm(
        total=total, desc=f"run {run_id} {name}", unit="step", disable=None if progress else True, leave=False
    )

    def advance_to(steps_done: int) -> None:
        bar.update(max(steps_done - bar.n, 0))

    try:
        before = 0  # steps of the blocks before this one
        for block in blocks:
            first, last = block.offset, block.offset + block.size - 1
            done = store.steps_stored(run_id, first, last)
            start = 0  # steps of this block already measured
            if done and block.continuable:
                start = store.last_step(run_id) - first + 1
            elif done == block.size:
                start = block.size
            elif done:
                store.supersede(run_id, first, last)
            advance_to(before + start)
            if start < block.size:

                def on_point(
                    index: int, record: dict[str, float], block: Block = block, base: int = before
                ) -> None:
                    reads, tap.reads = tap.reads, []
                    step = block.offset + index
                    writer.add(proc.to_points(params, cell, step, record, reads))
                    advance_to(base + index + 1)

                tap.reads = []
                block.run(tap, on_point, start)
                writer.flush()
            before += block.size
            advance_to(before)
    except KeyboardInterrupt as exc:
        bar.close()
        _make_safe(chip)
        writer.flush()
        store.finish(run_id, "aborted", "interrupted by the user")
        exc.run_id = run_id  # type: ignore[attr-defined]  # for the caller's message
        raise
    except BaseException as exc:
        bar.close()
        _make_safe(chip)
        with contextlib.suppress(Exception):
            writer.flush()
        store.finish(run_id, "failed", f"{type(exc).__name__}: {exc}")
        raise
    bar.close()
    store.finish(run_id, "completed")
    return RunResult(run_id, "completed", total)


def _make_safe(chip: Chip) -> None:
    # The original error matters more than a failure to reach the chip now.
    with contextlib.suppress(Exception):
        chip.safe()


def _jsonable(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in params.items()}


def collect_points(
    chip: Chip, name: str, given: dict[str, Any] | None = None, cell: tuple[int, int] = (0, 0)
) -> list[Point]:
    """Run a procedure and return its points without storing them (model replays, tests)."""
    proc = get_procedure(name)
    params = proc.resolve(given or {})
    check_cell(cell, chip.shape)
    check_budget(proc, params, chip.limits)
    tap = _Tap(chip)
    out: list[Point] = []
    for block in proc.plan(params, cell):

        def on_point(index: int, record: dict[str, float], block: Block = block) -> None:
            reads, tap.reads = tap.reads, []
            out.extend(proc.to_points(params, cell, block.offset + index, record, reads))

        tap.reads = []
        block.run(tap, on_point, 0)
    return out
