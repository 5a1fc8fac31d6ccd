"""The measurement sequences of the paper's Fig. 2, on any `Chip`, as plain functions.

Each function drives the chip and returns numpy arrays; none stores or plots anything. Each
accepts an optional `on_point(index, record)` callback, called once per measured point with a
dict of plain floats, so procedures can stream points into a run store as they are measured.
Extraction helpers (`memory_window`, ...) work on the returned arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.chip import Chip

F64 = NDArray[np.float64]
PointCallback = Callable[[int, dict[str, float]], None] | None

#: Constant-current criterion for threshold voltages on transfer curves (A at V_ds = 1 V).
THRESHOLD_CURRENT_A = 1e-7
#: Read bias of the Fig. 2e switching trace: a gate bias well below programming fields.
SWITCHING_READ_VGS_V = 5.0
SWITCHING_READ_VDS_V = 2.0


def _emit(cb: PointCallback, index: int, **values: float) -> None:
    if cb is not None:
        cb(index, {k: float(v) for k, v in values.items()})


def _single(chip: Chip, cell: tuple[int, int], volts: float) -> F64:
    amps = np.zeros(chip.shape)
    amps[cell] = volts
    return amps


def conductance(current_a: F64 | float, vds_v: float) -> F64 | float:
    return np.asarray(current_a) / vds_v


# ----- transfer (Fig. 2b, S4) -------------------------------------------------------------
def sweep_voltages(v_max: float, step_v: float = 0.1, v_min: float | None = None) -> F64:
    """Gate voltages of a double sweep v_min -> v_max -> v_min (v_min defaults to -v_max)."""
    lo = -v_max if v_min is None else v_min
    n = int(round((v_max - lo) / step_v)) + 1
    up = np.linspace(lo, v_max, n)
    return np.concatenate([up, up[-2::-1]])


@dataclass(frozen=True)
class TransferResult:
    vgs: F64
    ids: F64
    vds_v: float

    @property
    def turn(self) -> int:
        return int(np.argmax(self.vgs))


def transfer(
    chip: Chip,
    cell: tuple[int, int] = (0, 0),
    v_max: float = 10.0,
    step_v: float = 0.1,
    vds_v: float = 1.0,
    dwell_s: float = 5e-3,
    v_min: float | None = None,
    on_point: PointCallback = None,
) -> TransferResult:
    """Double gate sweep at fixed V_ds (the sweep itself programs the device: hysteresis)."""
    v = sweep_voltages(v_max, step_v, v_min)
    ids = chip.sweep_transfer(cell, v, vds_v=vds_v, dwell_s=dwell_s)
    for n, (vg, i) in enumerate(zip(v, ids, strict=True)):
        _emit(on_point, n, vgs_v=vg, ids_a=i)
    return TransferResult(v, ids, vds_v)


def _crossing(v: F64, i: F64, i_ref: float) -> float:
    """Gate voltage where log10(I) first crosses log10(i_ref) along v (linear interpolation)."""
    y = np.log10(np.maximum(i, 1e-16)) - np.log10(i_ref)
    sign = np.sign(y)
    idx = np.nonzero(sign[:-1] * sign[1:] <= 0)[0]
    idx = [k for k in idx if y[k] != y[k + 1]]
    if not idx:
        return float("nan")
    k = idx[0]
    return float(v[k] + (v[k + 1] - v[k]) * (0 - y[k]) / (y[k + 1] - y[k]))


def threshold_voltages(res: TransferResult, i_ref: float = THRESHOLD_CURRENT_A) -> tuple[float, float]:
    """(forward, backward) threshold voltages at the constant-current criterion `i_ref`."""
    t = res.turn
    fwd = _crossing(res.vgs[: t + 1], res.ids[: t + 1], i_ref)
    back_v, back_i = res.vgs[t:][::-1], res.ids[t:][::-1]
    bwd = _crossing(back_v, back_i, i_ref)
    return fwd, bwd


def memory_window(res: TransferResult, i_ref: float = THRESHOLD_CURRENT_A) -> float:
    """Backward minus forward threshold voltage; positive for a clockwise loop."""
    fwd, bwd = threshold_voltages(res, i_ref)
    return bwd - fwd


# ----- pulse train (Fig. 2c, 2f, 2l) ------------------------------------------------------
@dataclass(frozen=True)
class TrainResult:
    amplitude_v: F64  # amplitude of each pulse, in order
    current_a: F64  # [pulses, rows, cols] read after each pulse
    vds_v: float

    @property
    def conductance_s(self) -> F64:
        return self.current_a / self.vds_v


def pulse_train(
    chip: Chip,
    n_pulses: int = 16,
    amplitude_v: float = 7.5,
    width_s: float = 1e-3,
    vds_v: float = 1.0,
    cells: Sequence[tuple[int, int]] | None = None,
    interval_s: float = 0.0,
    on_point: PointCallback = None,
) -> TrainResult:
    """`n_pulses` negative pulses then `n_pulses` positive ones, reading after each.

    `cells=None` pulses every cell at once (the array's devices in parallel).
    """
    mask = np.ones(chip.shape, bool)
    if cells is not None:
        mask[:] = False
        for c in cells:
            mask[c] = True
    amps_seq = np.concatenate([np.full(n_pulses, -abs(amplitude_v)), np.full(n_pulses, abs(amplitude_v))])
    out = np.empty((amps_seq.size, *chip.shape))
    for n, a in enumerate(amps_seq):
        out[n] = chip.pulse_and_read(np.where(mask, a, 0.0), width_s, vds_v=vds_v)
        if interval_s:
            chip.wait(interval_s)
        _emit(on_point, n, amplitude_v=a, ids_mean_a=out[n][mask].mean())
    return TrainResult(amps_seq, out, vds_v)


def prepare(chip: Chip, volts: float, width_s: float = 1e-3, repeats: int = 4) -> None:
    """Drive every cell to a reproducible starting state with a few strong pulses."""
    for _ in range(repeats):
        chip.apply_pulses(np.full(chip.shape, volts), width_s)


# ----- amplitude / width dependence (Fig. 2d) ---------------------------------------------
@dataclass(frozen=True)
class DeltaGResult:
    values: F64  # the swept amplitudes (V) or widths (s)
    delta_g_s: F64  # |ΔG| of one pulse from the reset state, per value
    vds_v: float


def _delta_g_series(
    chip: Chip,
    cell: tuple[int, int],
    pulses: Sequence[tuple[float, float]],
    key: str,
    reset_v: float,
    vds_v: float,
    on_point: PointCallback,
) -> F64:
    """|ΔG| of each (amplitude, width) pulse, each applied from a fresh reset of the opposite
    polarity; `key` names the swept quantity in the point records."""
    out = np.empty(len(pulses))
    for n, (amp, width) in enumerate(pulses):
        prepare(chip, reset_v if amp < 0 else -reset_v)
        before = chip.read_currents(vds_v)[cell]
        after = chip.pulse_and_read(_single(chip, cell, amp), width, vds_v=vds_v)[cell]
        out[n] = abs(after - before) / vds_v
        _emit(on_point, n, **{key: amp if key == "amplitude_v" else width}, delta_g_s=out[n])
    return out


def amplitude_dependence(
    chip: Chip,
    amplitudes_v: Sequence[float] = (-6.0, -7.0, -8.0, -9.0, -10.0, -11.0, -12.0),
    width_s: float = 1e-3,
    cell: tuple[int, int] = (0, 0),
    vds_v: float = 1.0,
    reset_v: float = 12.0,
    on_point: PointCallback = None,
) -> DeltaGResult:
    """|ΔG| of one pulse of each amplitude, each from the same depressed reset state."""
    pulses = [(a, width_s) for a in amplitudes_v]
    dg = _delta_g_series(chip, cell, pulses, "amplitude_v", reset_v, vds_v, on_point)
    return DeltaGResult(np.asarray(amplitudes_v, float), dg, vds_v)


def width_dependence(
    chip: Chip,
    widths_s: Sequence[float] = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1),
    amplitude_v: float = -7.5,
    cell: tuple[int, int] = (0, 0),
    vds_v: float = 1.0,
    reset_v: float = 12.0,
    on_point: PointCallback = None,
) -> DeltaGResult:
    """|ΔG| of one pulse of each width at a fixed amplitude, each from the reset state."""
    pulses = [(amplitude_v, w) for w in widths_s]
    dg = _delta_g_series(chip, cell, pulses, "width_s", reset_v, vds_v, on_point)
    return DeltaGResult(np.asarray(widths_s, float), dg, vds_v)


# ----- switching (Fig. 2e) ----------------------------------------------------------------
@dataclass(frozen=True)
class SwitchingResult:
    time_s: F64
    current_a: F64
    pulse_start_s: float
    vgs_read_v: float
    vds_v: float

    @property
    def delta_a(self) -> float:
        pre = self.current_a[self.time_s < self.pulse_start_s]
        post = self.current_a[self.time_s > self.pulse_start_s]
        return float(post.mean() - pre.mean())


def switching(
    chip: Chip,
    amplitude_v: float = -15.0,
    width_s: float = 1e-4,
    cell: tuple[int, int] = (0, 0),
    vgs_read_v: float = SWITCHING_READ_VGS_V,
    vds_v: float = SWITCHING_READ_VDS_V,
    reads_before: int = 10,
    reads_after: int = 10,
    read_interval_s: float = 1e-4,
    reset_v: float = 15.0,
    on_point: PointCallback = None,
) -> SwitchingResult:
    """I_ds trace around one short large pulse, starting from the opposite state."""
    prepare(chip, reset_v if amplitude_v < 0 else -reset_v)
    times, cur = [], []
    t = 0.0

    def sample(n: int) -> None:
        nonlocal t
        i = chip.read_currents(vds_v, vgs_read_v)[cell]
        times.append(t)
        cur.append(i)
        _emit(on_point, n, time_s=t, ids_a=i)
        chip.wait(read_interval_s)
        t += read_interval_s

    for n in range(reads_before):
        sample(n)
    start = t
    chip.apply_pulses(_single(chip, cell, amplitude_v), width_s)
    t += width_s
    for n in range(reads_after):
        sample(reads_before + n)
    return SwitchingResult(np.asarray(times), np.asarray(cur), start, vgs_read_v, vds_v)


# ----- endurance (Fig. 2g) ----------------------------------------------------------------
@dataclass(frozen=True)
class EnduranceResult:
    cycle: F64  # cycle numbers at which states were read
    low_a: F64  # [k, rows, cols] after the positive (erase) pulse
    high_a: F64  # after the negative (program) pulse
    vds_v: float


def endurance(
    chip: Chip,
    cycles: int = 8000,
    amplitude_v: float = 15.0,
    width_s: float = 1e-3,
    read_every: int = 100,
    vds_v: float = 1.0,
    start_cycle: int = 0,
    on_point: PointCallback = None,
) -> EnduranceResult:
    """Alternate program (−V) / erase (+V) pulses on every cell; read both states every k cycles."""
    neg = np.full(chip.shape, -abs(amplitude_v))
    pos = np.full(chip.shape, abs(amplitude_v))
    rec_c, rec_l, rec_h = [], [], []
    for c in range(start_cycle, cycles):
        read = (c + 1) % read_every == 0 or c == start_cycle
        if read:
            high = chip.pulse_and_read(neg, width_s, vds_v=vds_v)
            low = chip.pulse_and_read(pos, width_s, vds_v=vds_v)
            rec_c.append(c + 1)
            rec_h.append(high)
            rec_l.append(low)
            _emit(on_point, len(rec_c) - 1, cycle=c + 1, high_a=high.mean(), low_a=low.mean())
        else:
            chip.apply_pulses(neg, width_s)
            chip.apply_pulses(pos, width_s)
    return EnduranceResult(np.asarray(rec_c, float), np.asarray(rec_l), np.asarray(rec_h), vds_v)


# ----- retention (Fig. 2h) ----------------------------------------------------------------
@dataclass(frozen=True)
class RetentionResult:
    time_s: F64
    current_a: F64  # [times, rows, cols]
    state: str
    vds_v: float


def log_time_grid(t_max_s: float = 1e4, per_decade: int = 5, t_min_s: float = 1.0) -> F64:
    n = int(round(np.log10(t_max_s / t_min_s) * per_decade)) + 1
    return np.logspace(np.log10(t_min_s), np.log10(t_max_s), n)


def retention(
    chip: Chip,
    state: str = "high",
    times_s: Sequence[float] | None = None,
    pulses: int = 10,
    amplitude_v: float = 15.0,
    width_s: float = 1e-3,
    vds_v: float = 1.0,
    on_point: PointCallback = None,
) -> RetentionResult:
    """Program with `pulses` pulses (negative for 'high', positive for 'low'), then read on a
    log time grid with the gates at 0 V in between."""
    if state not in ("high", "low"):
        raise ValueError("state must be 'high' or 'low'")
    volts = -abs(amplitude_v) if state == "high" else abs(amplitude_v)
    prepare(chip, volts, width_s, repeats=pulses)
    grid = log_time_grid() if times_s is None else np.asarray(times_s, float)
    out = np.empty((grid.size, *chip.shape))
    now = 0.0
    for n, t in enumerate(grid):
        chip.wait(max(t - now, 0.0))
        now = max(t, now)
        out[n] = chip.read_currents(vds_v)
        _emit(on_point, n, time_s=t, ids_mean_a=out[n].mean())
    return RetentionResult(grid, out, state, vds_v)


# ----- variation (Fig. 2l) ----------------------------------------------------------------
def variation(
    chip: Chip,
    n_pulses: int = 16,
    amplitude_v: float = 7.5,
    width_s: float = 1e-3,
    vds_v: float = 1.0,
    reset_v: float = 7.5,
    on_point: PointCallback = None,
) -> TrainResult:
    """The same pulse train on every device of the array, from a common depressed start."""
    prepare(chip, reset_v, width_s, repeats=n_pulses)
    return pulse_train(chip, n_pulses, amplitude_v, width_s, vds_v, on_point=on_point)
