"""A vectorised physical model of an R x C array of floating-gate synaptic transistors.

State per device is the threshold shift `x` (V) caused by the charge on the floating gate:
negative gate pulses let holes tunnel in (x falls, I_ds rises), positive pulses electrons
(x rises, I_ds falls). A pulse of amplitude V and width w moves x exponentially towards the
shift the gate can reach at that amplitude, at a Fowler-Nordheim rate that grows steeply with
|V|; charge only ever moves in the direction the pulse drives it (self-limiting, no overshoot).
The read current follows V_gs - V_t through a softplus transfer curve (exponential below
threshold, power law above it) in series with the contact resistance. Stored charge leaks
logarithmically in time after each programming event (retention), moved charge wears the
window (endurance), every device draws its own parameters once (device-to-device variation),
and each pulse and read draws fresh noise (cycle-to-cycle and read noise). Time is a simulated
clock, so a 1e4 s retention run costs nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.physics.calibration import Calibration

F64 = NDArray[np.float64]
LN10 = float(np.log(10.0))


class FloatingGateArray:
    """The device physics of `rows x cols` transistors sharing one calibration and seed."""

    def __init__(self, calibration: Calibration, rows: int = 4, cols: int = 4, seed: int = 0):
        self.cal = calibration
        self.shape = (int(rows), int(cols))
        ss = np.random.SeedSequence(int(seed))
        device_ss, op_ss = ss.spawn(2)
        self._rng = np.random.default_rng(op_ss)
        self._draw_devices(np.random.default_rng(device_ss))
        self.reset_state()

    # ----- construction -------------------------------------------------------------------
    def _draw_devices(self, rng: np.random.Generator) -> None:
        c = self.cal
        v = c.variation
        n = self.shape
        self.vt0 = c.transfer.vt_neutral_v + v.vt_sigma_v * rng.standard_normal(n)
        self.rate_ref = c.programming.rate_ref_per_s * np.exp(v.rate_sigma_log * rng.standard_normal(n))
        self.window = c.programming.window_max_v * (1.0 + v.window_sigma_rel * rng.standard_normal(n))
        self.k = c.transfer.k_a_per_v * np.exp(v.k_sigma_log * rng.standard_normal(n))

    def reset_state(self, shift_v: float = 0.0) -> None:
        """Put every device at a given threshold shift with no wear (a fresh chip)."""
        self.clock_s = 0.0
        self._x_prog = np.full(self.shape, float(shift_v))  # shift at the last programming
        self._t_prog = np.zeros(self.shape)  # clock time of the last programming
        self.moved_v = np.zeros(self.shape)  # cumulative |shift| moved (endurance wear)

    # ----- state --------------------------------------------------------------------------
    def shift(self) -> F64:
        """Threshold shift of every device now, after retention loss since it was programmed."""
        r = self.cal.retention
        age = self.clock_s - self._t_prog
        keep = 1.0 - r.loss_per_decade * np.log10(1.0 + age / r.t0_s)
        return self._x_prog * np.maximum(keep, 0.0)

    def threshold(self) -> F64:
        return self.vt0 + self.shift()

    def advance(self, seconds: float) -> None:
        self.clock_s += float(seconds)

    # ----- programming --------------------------------------------------------------------
    def _rate(self, mag: F64) -> F64:
        p = self.cal.programming
        safe = np.maximum(mag, 1e-3)
        return (safe / p.rate_ref_v) ** 2 * np.exp(-p.fn_field_v * (1.0 / safe - 1.0 / p.rate_ref_v))

    def pulse(self, amps: F64, widths: F64, noisy: bool = True) -> None:
        """Apply one pulse per cell (0 V = none), all at once, then advance the clock."""
        active = amps != 0.0
        if not active.any():
            self.advance(float(np.max(widths)) if np.ndim(widths) else float(widths))
            return
        p, e, nz = self.cal.programming, self.cal.endurance, self.cal.noise
        x = self.shift()
        mag = np.abs(amps)
        sign = np.sign(amps)
        wear = 1.0 - e.wear_per_decade * np.log10(1.0 + self.moved_v / e.q0_v)
        reach = self.window * np.maximum(wear, 0.0) * np.tanh(mag / p.window_sat_v)
        rate = self.rate_ref * self._rate(mag)
        rate = np.where(sign > 0, rate * p.rate_pos_scale, rate)
        if noisy:
            n = self._rng.standard_normal((2, *self.shape))
            rate = rate * np.exp(nz.rate_sigma_log * n[0])
            reach = reach + nz.target_sigma_v * n[1]
        target = sign * reach
        x_new = target + (x - target) * np.exp(-rate * widths)
        # Tunnelling only moves charge the way the pulse drives it.
        x_new = np.where(sign > 0, np.maximum(x, x_new), np.minimum(x, x_new))
        x_new = np.where(active, x_new, x)
        self.moved_v += np.abs(x_new - x)
        # Pulsed cells restart their retention clock from the new state; the others keep theirs.
        self._x_prog = np.where(active, x_new, self._x_prog)
        self._t_prog = np.where(active, self.clock_s, self._t_prog)
        self.advance(float(np.max(widths)))

    # ----- readout ------------------------------------------------------------------------
    def current(self, vgs: float | F64, vds: float, noisy: bool = True) -> F64:
        """Drain current of every device at gate bias `vgs` and drain bias `vds` (amperes)."""
        t = self.cal.transfer
        over = (vgs - self.threshold()) / t.ss_v
        ich = vds * self.k * (t.ss_v * np.logaddexp(0.0, over)) ** t.alpha
        if vds > 0:
            ich = ich / (1.0 + ich * t.series_resistance_ohm / vds)
        i = ich + t.floor_a_per_v * vds
        if noisy:
            nz = self.cal.noise
            n = self._rng.standard_normal((2, *self.shape))
            i = i * (1.0 + nz.read_sigma_rel * n[0]) + nz.read_floor_a * n[1]
        return i

    def read(self, vds: float, vgs: float = 0.0, noisy: bool = True) -> F64:
        """A read holds `vgs` for the read time: large read biases disturb the state a little."""
        t = self.cal.transfer
        if vgs != 0.0:
            self.pulse(np.full(self.shape, vgs), np.full(self.shape, t.read_time_s), noisy=False)
        else:
            self.advance(t.read_time_s)
        return self.current(vgs, vds, noisy=noisy)
