"""A vectorised physical model of an R x C array of floating-gate synaptic transistors.

State per device is the threshold shift `x` (V) caused by the charge on the floating gate,
x = -Q_fg / C_CG: holes tunnelling in lower it (I_ds rises), electrons raise it. The floating
gate sits at V_fg = alpha_G * V_gs + Q_fg / C_T = alpha_G * (V_gs - x) (alpha_G = C_CG / C_T, the
coupling ratio), and charge tunnels through the thin h-BN driven by the field that potential
leaves across it. Below the barrier height (direct tunnelling through a trapezoidal barrier)
the WKB exponent falls about linearly with the voltage across the barrier, so the rate grows
exponentially with |V_fg|; electrons (V_fg > 0) and holes (V_fg < 0) each tunnel through their
own barrier, with their own field scale V_s and rate r:

    dx/dt = sign(u) * r * V_ref * exp((|V_fg| - V_ref) / V_s),   u = V_gs - x.

The injected charge lowers the very field that drives it, so charging is self-limiting: x
approaches V_gs ever more slowly and never passes it. In u the equation integrates in closed
form over a pulse of width w (with c = alpha_G / V_s and R the rate at u = 0):

    exp(-c |u(w)|) = exp(-c |u(0)|) + c * R * w,

evaluated in logs (`logaddexp`), so one pulse is one exact step at any width. The window
therefore fills and saturates with |V_gs| and with the pulse width, with no separate
saturation law: after a time t at one bias, |u| has fallen to where c * R * exp(c |u|) * t is
about 1, so a pulse train steps the state by about 1 / (c n) at its n-th pulse (many analog
states) while one short pulse from far off that point moves it by volts (switching),
and a transfer sweep's branches stay monotonic: once tunnelling sets in, the threshold follows
V_gs instead of jumping. The read current follows V_gs - V_t through a softplus transfer
curve (exponential below threshold, power law above it) in series with the contact
resistance. Stored charge leaks logarithmically in time after each programming event
(retention), moved charge wears the coupling (charge trapped in the tunnel layer screens the
field; endurance), every device draws its own parameters once (device-to-device variation),
and each pulse and read draws fresh noise (cycle-to-cycle and read noise). Time is a
simulated clock, so a 1e4 s retention run costs nothing.

Arrays are float32 internally (the model's own spread dwarfs float32 rounding) so that a
256 x 256 array steps in about a millisecond; the API returns float64.

Small arrays (up to 1024 cells, where it is faster than numpy) step through a compiled
kernel, `neuroflow_hil/native/fgt_kernel.c`: the same float32 arithmetic in the same order,
cell by cell, with the same noise windows from the same seed, one call into its extension
module (`fgt_module.c`) per pulse, read or frame step (`pulse_and_read`) instead of ~40 numpy
calls. It agrees with the numpy
code to float32 rounding, not bit for bit (numpy's vectorised exp/log/tanh/pow differ from
libm in the last bit on some inputs, and between CPUs): after 2,000 random steps shifts
differ by at most a few 1e-6 V and currents by ~5e-6 relative; the clock matches exactly.
`FloatingGateArray(..., native=False)` keeps the numpy code for one array,
`NEUROFLOW_HIL_NATIVE=0` for the whole process (also when no C compiler or no Python C
headers are found). On the compiled path the per-step scalars (retention mode, wear counter,
noise cursor) live in the kernel's state and the arrays are updated in place; like the numpy
path, one array serves one thread at a time.
"""

from __future__ import annotations

import ctypes
import math
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.physics import fgt_native
from neuroflow_hil.physics.calibration import Calibration

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
_INV_LN10 = np.float32(1.0 / np.log(10.0))
_INF = math.inf
#: Wear changes over thousands of cycles; refreshing it every few pulses is exact enough.
_WEAR_REFRESH_PULSES = 32
#: Up to this many cells the noise pools are also kept pre-scaled (a few MB at most): one
#: numpy call per noise term instead of two or three, which is most of a small array's step.
_PRESCALED_MAX_CELLS = 4096
#: Up to this many cells the compiled kernel steps the array: its scalar libm calls cost ~95 ns
#: per cell, which numpy's vectorised code beats on larger arrays (equal at 32 x 32, hot).
_NATIVE_MAX_CELLS = 1024


class _NoisePool:
    """Standard normal deviates for per-operation noise, drawn once from the seed.

    Each operation takes a window at a fresh random offset; drawing a new array per
    operation would cost more than the whole physics step of a large array.
    """

    def __init__(self, rng: np.random.Generator, cells: int) -> None:
        size = int(min(max(1 << 14, 32 * cells), 1 << 23))
        self._n = max(size, 2 * cells + 1)
        self._pool = rng.standard_normal(self._n + 2 * cells, dtype=np.float32)
        self._offsets = rng.integers(0, self._n, 4096).tolist()
        self._next = 0

    def offset(self) -> int:
        """The start of the next window (the same sequence `draw` uses)."""
        off = self._offsets[self._next]
        self._next = (self._next + 1) & 4095
        return off

    def draw(self, shape: tuple[int, ...]) -> F32:
        n = 1
        for d in shape:
            n *= d
        off = self.offset()
        return self._pool[off : off + n].reshape(shape)

    def scaled(self, scale: np.float32, add: np.float32 | None = None) -> F32:
        """The whole pool as `scale * deviate (+ add)`, element by element in float32, so a
        window of it equals the same expression on a window of `draw`."""
        out = scale * self._pool
        if add is not None:
            out += add
        return out


class FloatingGateArray:
    """The device physics of `rows x cols` transistors sharing one calibration and seed."""

    def __init__(self, calibration: Calibration, rows: int = 4, cols: int = 4, seed: int = 0,
                 native: bool | None = None):
        """`native`: step through the compiled kernel (None: where it loads and the array is
        small; True: insist, ConfigError if it cannot; False: the numpy code)."""
        self.cal = calibration
        self.shape = (int(rows), int(cols))
        ss = np.random.SeedSequence(int(seed))
        device_ss, op_ss = ss.spawn(2)
        op_rng = np.random.default_rng(op_ss)
        self._noise = _NoisePool(op_rng, self.shape[0] * self.shape[1])
        self._draw_devices(np.random.default_rng(device_ss))
        self._constants()
        self._prescale_noise()
        self._width_key: float | None = None  # last uniform pulse width and what follows from it
        self._st: fgt_native.State | None = None
        self.reset_state()
        if native is not False:
            small = self._pre is not None and self._cells <= _NATIVE_MAX_CELLS
            ext = fgt_native.module() if small else None
            if ext is not None:
                self._bind_native(ext)
            elif native:
                why = (f"the array is too large for it (more than {_NATIVE_MAX_CELLS} cells)"
                       if not small else fgt_native.status())
                raise ConfigError(f"the compiled floating-gate step is not available: {why}")

    @property
    def native(self) -> bool:
        """True when pulses and reads run through the compiled kernel."""
        return self._st is not None

    # ----- construction -------------------------------------------------------------------
    def _draw_devices(self, rng: np.random.Generator) -> None:
        c, v, n = self.cal, self.cal.variation, self.shape
        f32 = np.float32
        self.vt0 = (c.transfer.vt_neutral_v + v.vt_sigma_v * rng.standard_normal(n)).astype(f32)
        self.rate_ref = (
            c.programming.rate_ref_per_s * np.exp(v.rate_sigma_log * rng.standard_normal(n))
        ).astype(f32)
        self.coupling = np.clip(
            c.programming.coupling_ratio * (1.0 + v.coupling_sigma_rel * rng.standard_normal(n)),
            0.05, 1.0,
        ).astype(f32)
        self.k = (c.transfer.k_a_per_v * np.exp(v.k_sigma_log * rng.standard_normal(n))).astype(f32)

    def _constants(self) -> None:
        p, t, nz = self.cal.programming, self.cal.transfer, self.cal.noise
        f32 = np.float32
        self._scale = f32(p.tunnel_scale_v)
        self._scale_pos = f32(p.tunnel_scale_pos_v)
        # log of the rate at V_fg = 0, r * exp(-V_ref / V_s), r = rate_ref * V_ref: for holes
        # and (scaled, with its own field scale) for electrons
        log_ref = np.log(self.rate_ref) + np.log(p.rate_ref_v)
        self._log_rate = (log_ref - p.rate_ref_v / p.tunnel_scale_v).astype(f32)
        self._log_rate_pos = (
            log_ref + np.log(p.rate_pos_scale) - p.rate_ref_v / p.tunnel_scale_pos_v
        ).astype(f32)
        self._vt0_minus = -self.vt0
        self._ss = f32(t.ss_v)
        self._inv_ss = f32(1.0 / t.ss_v)
        self._alpha = f32(t.alpha)
        self._k_ss_alpha = (self.k * self._ss**self._alpha).astype(f32)
        self._rs = f32(t.series_resistance_ohm)
        self._floor = f32(t.floor_a_per_v)
        self._rate_sigma = f32(nz.rate_sigma_log)
        self._target_sigma = f32(nz.target_sigma_v)
        self._read_sigma = f32(nz.read_sigma_rel)
        self._read_floor = f32(nz.read_floor_a)
        r = self.cal.retention
        self._ret_loss = f32(r.loss_per_decade * _INV_LN10)
        self._inv_t0 = 1.0 / r.t0_s

    def _prescale_noise(self) -> None:
        cells = self.shape[0] * self.shape[1]
        self._cells = cells
        if cells > _PRESCALED_MAX_CELLS:
            self._pre = None
            return
        one = np.float32(1.0)
        nz = self._noise
        # rate and target noise of a pulse, multiplicative and additive noise of a read
        self._pre = (nz.scaled(self._rate_sigma), nz.scaled(self._target_sigma),
                     nz.scaled(self._read_sigma, one), nz.scaled(self._read_floor))

    def _scalar_width(self, widths: F64 | float) -> float | None:
        """The one pulse width of `widths` when it is a float or a broadcast scalar (as
        `Chip` passes it); None for per-cell widths."""
        if isinstance(widths, float):
            return widths
        if isinstance(widths, np.ndarray) and widths.shape == self.shape \
                and not any(widths.strides):
            return widths.item(0)
        return None

    def _uniform_width(self, widths: F64 | float) -> tuple[float, F32] | None:
        """(largest width, log width term) for a width matrix holding one value everywhere,
        cached per value; None otherwise."""
        value = self._scalar_width(widths)
        if value is None:
            return None
        if value != self._width_key:
            w = np.full(self.shape, value, np.float32)
            self._width_terms = (float(w.max()), np.log(np.maximum(w, np.float32(1e-12))))
            self._width_key = value
        return self._width_terms

    def reset_state(self, shift_v: float = 0.0) -> None:
        """Put every device at a given threshold shift with no wear (a fresh chip)."""
        self.clock_s = 0.0
        st = self._st
        if st is not None:  # the kernel holds these arrays' addresses: refill them in place
            self._x_prog.fill(shift_v)
            self._t_prog.fill(0.0)
            self.moved_v.fill(0.0)
            self._wear.fill(1.0)
            self._x_wear(self._sp)
            st.t_uniform, st.t_uniform_valid, st.pulses_since_wear = 0.0, 1, 0
            return
        self._x_prog = np.full(self.shape, shift_v, dtype=np.float32)  # shift when last programmed
        self._t_prog = np.zeros(self.shape)  # clock time of the last programming (float64)
        self._t_uniform: float | None = 0.0  # set while every cell shares one programming time
        self.moved_v = np.zeros(self.shape, dtype=np.float32)  # cumulative |shift| moved
        self._wear = np.ones(self.shape, dtype=np.float32)
        self._pulses_since_wear = 0
        self._apply_wear()

    def _apply_wear(self) -> None:
        """The per-cell injection constants with the coupling the wear leaves, for holes and
        for electrons: c = alpha / V_s (the e-fold rate per volt of u) and log(c * R), R the
        rate at u = 0."""
        alpha = self.coupling * np.maximum(self._wear, np.float32(1e-3))
        log_alpha = np.log(alpha)
        self._c = alpha / self._scale
        self._log_ck = (log_alpha + self._log_rate) - np.log(self._scale)
        self._c_pos = alpha / self._scale_pos
        self._log_ck_pos = (log_alpha + self._log_rate_pos) - np.log(self._scale_pos)

    # ----- state --------------------------------------------------------------------------
    def _shift32(self) -> F32:
        if self._ret_loss == 0.0:
            return self._x_prog
        if self._t_uniform is not None:  # every cell was programmed at the same time
            age_s = (self.clock_s - self._t_uniform) * self._inv_t0
            keep_s = max(1.0 - float(self._ret_loss) * math.log1p(age_s), 0.0)
            return self._x_prog * np.float32(keep_s)
        age = ((self.clock_s - self._t_prog) * self._inv_t0).astype(np.float32)
        keep = np.log1p(age, out=age)
        keep *= -self._ret_loss
        keep += 1.0
        np.maximum(keep, 0.0, out=keep)
        return keep * self._x_prog

    def shift(self) -> F64:
        """Threshold shift of every device now, after retention loss since it was programmed."""
        return self._shift32().astype(np.float64)

    def threshold(self) -> F64:
        return (self.vt0 + self._shift32()).astype(np.float64)

    def advance(self, seconds: float) -> None:
        self.clock_s += float(seconds)

    def _refresh_wear(self) -> None:
        e = self.cal.endurance
        m = self.moved_v / np.float32(e.q0_v)
        m += 1.0
        m = np.log10(m)
        m *= np.float32(e.wear_per_decade)
        np.subtract(np.float32(1.0), m, out=m)
        self._wear = np.maximum(m, np.float32(0.0))
        self._apply_wear()
        self._pulses_since_wear = 0

    # ----- programming --------------------------------------------------------------------
    def pulse(self, amps: F64, widths: F64 | float, noisy: bool = True) -> None:
        """Apply one pulse per cell (0 V = none), all at once, then advance the clock."""
        a = np.asarray(amps, dtype=np.float32)
        uniform = self._uniform_width(widths)
        if uniform is None:
            w = np.asarray(widths, dtype=np.float32)
            width_max = float(w.max())
        else:
            width_max, log_w = uniform
        all_active = bool(a.all())
        if not all_active:
            active = a != 0.0
            if not active.any():
                self.advance(width_max)
                return
        if self._pulses_since_wear >= _WEAR_REFRESH_PULSES:
            self._refresh_wear()
        self._pulses_since_wear += 1
        x = self._shift32()
        # u = V_gs - x: the floating gate sits at alpha * u; +1 where electrons tunnel in
        u = a - x
        drive = np.copysign(np.float32(1.0), u)
        mag = np.abs(u)
        np.maximum(mag, np.float32(1e-6), out=mag)
        # exp(-c |u_new|) = exp(-c |u|) + c R w (+ noise), in logs; electrons (u > 0) and
        # holes each through their own barrier
        pos = u > 0.0
        c = np.where(pos, self._c_pos, self._c)
        log_t = np.where(pos, self._log_ck_pos, self._log_ck)
        log_t += np.log(np.maximum(w, np.float32(1e-12))) if uniform is None else log_w
        target = None
        if noisy:
            if self._pre is None:
                n = self._noise.draw((2, *self.shape))
                log_t += self._rate_sigma * n[0]
                target = self._target_sigma * n[1]
            else:  # the same numbers from the pre-scaled pools
                off, k = self._noise.offset(), self._cells
                log_t += self._pre[0][off : off + k].reshape(self.shape)
                target = self._pre[1][off + k : off + 2 * k].reshape(self.shape)
        inv = c * mag
        np.negative(inv, out=inv)
        inv = np.logaddexp(inv, log_t, out=inv)
        mag_new = np.divide(inv, c, out=inv)
        np.negative(mag_new, out=mag_new)
        moved = np.subtract(mag, mag_new, out=mag_new)
        if target is not None:  # cycle-to-cycle spread, in proportion to the share moved
            share = moved / mag
            share *= target
            moved += share
        # only the way the field drives, and never past V_gs (no overshoot)
        np.maximum(moved, np.float32(0.0), out=moved)
        np.minimum(moved, mag, out=moved)
        x_new = moved * drive
        x_new += x
        if all_active:
            self.moved_v += moved
            self._x_prog = x_new
            self._t_uniform = self.clock_s
        else:
            if self._t_uniform is not None:
                self._t_prog = np.full(self.shape, self._t_uniform)
                self._t_uniform = None
            x_new = np.where(active, x_new, x)
            self.moved_v += np.abs(x_new - x)
            # Pulsed cells restart their retention clock; the others keep theirs.
            self._x_prog = np.where(active, x_new, self._x_prog)
            self._t_prog = np.where(active, self.clock_s, self._t_prog)
        self.advance(width_max)

    # ----- readout ------------------------------------------------------------------------
    def current(self, vgs: float, vds: float, noisy: bool = True,
                ceiling_a: float | None = None) -> F64:
        """Drain current of every device at gate bias `vgs` and drain bias `vds` (amperes),
        at most `ceiling_a` if given (a compliance limit)."""
        over = self._vt0_minus - self._shift32()
        # adding 0 changes nothing that follows (not even a zero's sign); an array is one gate
        # bias per device (the emulated board's gates behind their own switches)
        if not isinstance(vgs, float) or vgs != 0.0:
            over += np.float32(vgs)
        over *= self._inv_ss  # (V_gs - V_t) / ss
        # (ss * softplus(over))^alpha * k, in logs
        if over.size <= 4096:
            sp = np.logaddexp(np.float32(0.0), over)
        else:  # logaddexp is slow on large arrays; same function, cheaper ufuncs
            sp = np.abs(over)
            np.negative(sp, out=sp)
            np.exp(sp, out=sp)
            np.log1p(sp, out=sp)
            sp += np.maximum(over, np.float32(0.0))
        np.power(sp, self._alpha, out=sp)
        vds32 = np.float32(vds)
        sp *= self._k_ss_alpha
        i = sp
        i *= vds32
        if vds > 0 and self._rs > 0:
            i /= i * (self._rs / vds32) + np.float32(1.0)
        i += self._floor * vds32
        if noisy:
            if self._pre is None:
                n = self._noise.draw((2, *self.shape))
                i *= self._read_sigma * n[0] + np.float32(1.0)
                i += self._read_floor * n[1]
            else:  # the same numbers from the pre-scaled pools
                off, k = self._noise.offset(), self._cells
                i *= self._pre[2][off : off + k].reshape(self.shape)
                i += self._pre[3][off + k : off + 2 * k].reshape(self.shape)
        if ceiling_a is not None:  # float64 like astype, then the limit: one call
            return np.minimum(i, ceiling_a, dtype=np.float64)
        return i.astype(np.float64)

    def read(self, vds: float, vgs: float = 0.0, noisy: bool = True,
             ceiling_a: float | None = None) -> F64:
        """A read holds `vgs` for the read time: large read biases disturb the state a little."""
        t = self.cal.transfer
        if vgs != 0.0:
            self.pulse(np.full(self.shape, vgs), t.read_time_s, noisy=False)
        else:
            self.advance(t.read_time_s)
        return self.current(vgs, vds, noisy=noisy, ceiling_a=ceiling_a)

    def pulse_and_read(self, amps: F64, widths: F64 | float, vds: float, vgs: float = 0.0,
                       noisy: bool = True, ceiling_a: float | None = None) -> F64:
        """`pulse` then `read`: one frame step (one kernel call on the compiled path)."""
        self.pulse(amps, widths, noisy=noisy)
        return self.read(vds, vgs, noisy=noisy, ceiling_a=ceiling_a)

    # ----- the compiled step ----------------------------------------------------------------
    def _bind_native(self, ext: ModuleType) -> None:
        """Point the kernel at this array's state once; from then on pulses, reads, shifts and
        wear refreshes run in C on these arrays in place (the per-step scalars, the retention
        mode, the wear counter and the noise cursor, live in `self._st`)."""
        # Every per-cell array in two blocks (float32, float64) and the noise pools
        # interleaved: after other work has had the caches, a step then touches a few pages
        # instead of one per array.
        n = self._cells
        names = ("coupling", "_log_rate", "_log_rate_pos", "_vt0_minus", "_k_ss_alpha",
                 "_x_prog", "moved_v", "_wear", "_c", "_log_ck", "_c_pos", "_log_ck_pos")
        f32 = np.empty((len(names) + 1, n), dtype=np.float32)
        f64 = np.zeros((4, n))
        views = [row.reshape(self.shape) for row in f32] + [row.reshape(self.shape) for row in f64]
        for view, name in zip(views, names, strict=False):
            view[...] = getattr(self, name)
            setattr(self, name, view)
        self._shift_out = views[len(names)]
        views = views[len(names) + 1:]
        views[0][...] = self._t_prog
        self._t_prog, self._amps_in, self._widths_in, self._vgs_in = views
        self._noise4 = np.ascontiguousarray(np.stack(self._pre, axis=1))
        self._offsets = np.asarray(self._noise._offsets, dtype=np.int64)
        self._out_views: list[F64] = []
        self._out_next = 0
        cal = self.cal
        st = fgt_native.State(
            t_uniform=0.0 if self._t_uniform is None else self._t_uniform,
            inv_t0=self._inv_t0, width_key=math.nan, read_time=cal.transfer.read_time_s,
            n=self._cells, noise_next=self._noise._next,
            pulses_since_wear=self._pulses_since_wear,
            t_uniform_valid=self._t_uniform is not None,
            scale=self._scale, scale_pos=self._scale_pos,
            inv_ss=self._inv_ss, alpha=self._alpha, rs=self._rs, floor_a_per_v=self._floor,
            ret_loss=self._ret_loss, wear_per_decade=np.float32(cal.endurance.wear_per_decade),
            q0=np.float32(cal.endurance.q0_v),
        )
        arrays = {
            **{name.lstrip("_"): getattr(self, name) for name in names},
            "t_prog": self._t_prog,
            "noise": self._noise4, "offsets": self._offsets, "amps": self._amps_in,
            "widths": self._widths_in, "vgs": self._vgs_in, "shift": self._shift_out,
        }
        for name, arr in arrays.items():
            assert arr.flags.c_contiguous and arr.flags.writeable, name
            setattr(st, name, arr.ctypes.data)
        self._st = st
        self._sp = ctypes.addressof(st)
        self._x_pulse, self._x_read, self._x_step = ext.pulse, ext.read, ext.step
        self._x_current, self._x_shift, self._x_wear = ext.current, ext.shift, ext.refresh_wear
        # Instance attributes shadow the numpy methods: one Python frame per call, no branch.
        self.pulse = self._pulse_native  # type: ignore[method-assign]
        self.read = self._read_native  # type: ignore[method-assign]
        self.pulse_and_read = self._pulse_and_read_native  # type: ignore[method-assign]
        self.current = self._current_native  # type: ignore[method-assign]
        self._shift32 = self._shift32_native  # type: ignore[method-assign]
        self._refresh_wear = self._refresh_wear_native  # type: ignore[method-assign]

    def _width_arg(self, widths: F64 | float) -> tuple[float, int]:
        """(width, flag) for the kernel: one width as a float; per-cell widths copied into
        the kernel's buffer and flagged."""
        value = self._scalar_width(widths)
        if value is not None:
            return value, 0
        self._widths_in[...] = widths
        return 0.0, fgt_native.CELLS

    def _pulse_native(self, amps: F64, widths: F64 | float, noisy: bool = True) -> None:
        width, cells = self._width_arg(widths)
        flags = (1 if noisy else 0) | cells
        try:  # the extension reads amps where they are
            self.clock_s = self._x_pulse(self._sp, self.clock_s, amps, width, flags)
        except TypeError:  # amps of another type, layout or size: through the state's buffer
            self._amps_in[...] = amps
            self.clock_s = self._x_pulse(self._sp, self.clock_s, None, width, flags)

    def _output(self) -> F64:
        """A fresh result array. Results are handed out from blocks of several, each slot
        once, so that a call allocates nothing and costs no numpy call; a kept result is never
        written again."""
        k = self._out_next
        if k == len(self._out_views):
            block = np.empty((max(1, min(64, 16384 // self._cells)), *self.shape))
            self._out_views = list(block)
            k = 0
        self._out_next = k + 1
        return self._out_views[k]

    def _pulse_and_read_native(self, amps: F64, widths: F64 | float, vds: float,
                               vgs: float = 0.0, noisy: bool = True,
                               ceiling_a: float | None = None) -> F64:
        k = self._out_next  # self._output() inline: this is the frame step
        if k == len(self._out_views):
            out = self._output()
        else:
            self._out_next = k + 1
            out = self._out_views[k]
        ceiling = _INF if ceiling_a is None else ceiling_a
        width, cells = self._width_arg(widths)
        flags = (1 if noisy else 0) | cells
        try:  # the extension reads amps where they are and writes out
            self.clock_s = self._x_step(self._sp, self.clock_s, amps, width, vds, vgs, ceiling,
                                        flags, out)
        except TypeError:  # amps of another type, layout or size: through the state's buffer
            self._amps_in[...] = amps
            self.clock_s = self._x_step(self._sp, self.clock_s, None, width, vds, vgs, ceiling,
                                        flags, out)
        return out

    def _read_native(self, vds: float, vgs: float = 0.0, noisy: bool = True,
                     ceiling_a: float | None = None) -> F64:
        out = self._output()
        ceiling = _INF if ceiling_a is None else ceiling_a
        self.clock_s = self._x_read(self._sp, self.clock_s, vds, vgs, ceiling,
                                    1 if noisy else 0, out)
        return out

    def _current_native(self, vgs: float | F64, vds: float, noisy: bool = True,
                        ceiling_a: float | None = None) -> F64:
        ceiling = _INF if ceiling_a is None else ceiling_a
        flags = 1 if noisy else 0
        if isinstance(vgs, float | int):
            v = float(vgs)
        else:  # one gate bias per device
            self._vgs_in[...] = vgs
            v, flags = 0.0, flags | fgt_native.CELLS
        out = self._output()
        self._x_current(self._sp, self.clock_s, vds, v, ceiling, flags, out)
        return out

    def _shift32_native(self) -> F32:
        """The shift now, in a buffer the next call overwrites (callers convert it)."""
        self._x_shift(self._sp, self.clock_s)
        return self._shift_out

    def _refresh_wear_native(self) -> None:
        self._x_wear(self._sp)
