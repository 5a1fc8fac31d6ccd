"""The compiled small-array step of the floating-gate model against its numpy code.

Both paths run side by side in one process on the same seed (`FloatingGateArray(native=...)`)
and must agree within float32 rounding: numpy's vectorised exp/log/tanh/pow differ from libm
in the last bit on some inputs, so after hundreds of steps the shifts differ by a few float32
ulps (measured: at most ~3e-6 V on shifts of several volts, currents ~5e-6 relative after
2,000 random steps). The tolerances below are a few times that and far below any physical
spread of the model (pulse noise 0.05 V, read noise 1 %), and any real mistake (a wrong
noise window, a missed retention clock, a wrong width term) is orders of magnitude larger.
The clock is float64 in both and must match exactly.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from neuroflow_hil import native
from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.driver.errors import ConfigError, LimitError
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.physics.fgt import FloatingGateArray

REPO = Path(__file__).resolve().parent.parent
SHIFT_ATOL_V = 3e-5
CURRENT_RTOL = 5e-5
MOVED_RTOL = 1e-5


def pair(rows: int = 4, cols: int = 4, seed: int = 3, calibration=None):
    cal = calibration or load_calibration(None)
    a = FloatingGateArray(cal, rows, cols, seed=seed, native=True)
    b = FloatingGateArray(cal, rows, cols, seed=seed, native=False)
    return a, b


def assert_same_state(a: FloatingGateArray, b: FloatingGateArray) -> None:
    assert a.clock_s == b.clock_s
    np.testing.assert_allclose(a.shift(), b.shift(), rtol=0, atol=SHIFT_ATOL_V)
    np.testing.assert_allclose(a.threshold(), b.threshold(), rtol=0, atol=SHIFT_ATOL_V)
    np.testing.assert_allclose(a.moved_v, b.moved_v, rtol=MOVED_RTOL, atol=1e-6)


def test_the_kernel_builds_here_and_is_the_path_in_use() -> None:
    # CI has a C compiler (it builds the firmware) and installs Python's C headers: the
    # compiled path must be there, not skipped.
    assert native.extension("fgt_module") is not None, native.status("fgt_module")
    m = FloatingGateArray(load_calibration(None), 4, 4, seed=1)
    assert m.native
    assert SimChip("sim://", seed=1).model.native
    # The numpy code draws its noise windows through the pool's cursor; the kernel keeps its
    # own. Only the kernel's moves when the model steps, so the numpy code did not run.
    cursor = m._noise._next
    for _ in range(5):
        m.pulse_and_read(np.full((4, 4), -7.5), 1e-4, 1.0)
    assert m._noise._next == cursor
    assert m._st.noise_next == cursor + 10  # one window per pulse and one per read


@pytest.mark.parametrize("split", [False, True], ids=["frame step", "pulse then read"])
def test_amplitudes_read_in_place_or_through_the_state_buffer(split: bool) -> None:
    a, b = pair(seed=6)
    rng = np.random.default_rng(8)
    for k in range(200):
        amps = rng.uniform(-10, 10, (4, 4))
        a._amps_in.fill(np.nan)
        if k % 2:  # C-contiguous float64: read in place, the state's buffer stays untouched
            arg = amps
        else:  # another layout or type: copied into the state's buffer first
            arg = np.asfortranarray(amps) if k % 4 == 0 else amps.astype(np.float32)
            amps = np.asarray(arg, dtype=np.float64)
        if split:
            a.pulse(arg, 1e-4)
            ia = a.read(1.0, ceiling_a=1e-5)
        else:
            ia = a.pulse_and_read(arg, 1e-4, 1.0, ceiling_a=1e-5)
        if k % 2:
            assert np.isnan(a._amps_in).all()
        else:
            np.testing.assert_array_equal(a._amps_in, amps)
        ib = b.pulse_and_read(amps, 1e-4, 1.0, ceiling_a=1e-5)
        np.testing.assert_allclose(ia, ib, rtol=CURRENT_RTOL)
    assert_same_state(a, b)


def test_the_extension_refuses_bad_arguments_before_changing_anything() -> None:
    m = FloatingGateArray(load_calibration(None), 4, 4, seed=2)
    ext = native.extension("fgt_module")
    clock, shift = m.clock_s, m.shift().copy()
    out = np.empty((4, 4))
    bad_calls = [
        lambda: ext.pulse(m._sp, clock, np.zeros(15), 1e-4, 1),  # one value short
        lambda: ext.pulse(m._sp, clock, np.zeros((4, 4), np.float32), 1e-4, 1),
        lambda: ext.step(m._sp, clock, None, 1e-4, 1.0, 0.0, 1.0, 1, np.empty(16, np.float32)),
        lambda: ext.read(m._sp, clock, 1.0, 0.0, 1.0, 1, out[:, ::2]),  # not contiguous
        lambda: ext.read(m._sp, clock, "1 V", 0.0, 1.0, 1, out),
        lambda: ext.current(m._sp, clock, 1.0, 0.0, 1.0, 1),  # out missing
        lambda: ext.shift(m._sp),
    ]
    for call in bad_calls:
        with pytest.raises(TypeError):
            call()
    assert m.clock_s == clock and m._st.noise_next == m._noise._next
    np.testing.assert_array_equal(m.shift(), shift)


def test_numpy_path_on_request_and_for_large_arrays() -> None:
    cal = load_calibration(None)
    assert not FloatingGateArray(cal, 4, 4, native=False).native
    assert FloatingGateArray(cal, 32, 32).native  # the largest the kernel takes
    big = FloatingGateArray(cal, 33, 33)  # beyond it numpy is faster
    assert not big.native
    with pytest.raises(ConfigError, match="too large"):
        FloatingGateArray(cal, 33, 33, native=True)


def random_steps(a: FloatingGateArray, b: FloatingGateArray, steps: int, seed: int,
                 noisy: bool = True) -> int:
    """Drive both arrays with the same long random sequence of every kind of operation;
    returns how many currents were compared."""
    rng = np.random.default_rng(seed)
    shape = a.shape
    compared = 0
    for k in range(steps):
        amps = rng.uniform(-15.0, 15.0, shape)
        kind = k % 6
        if kind in (1, 4):  # only some cells pulsed: the others keep state and clock
            amps[rng.random(shape) < 0.5] = 0.0
        if k % 17 == 0:
            amps[:] = 0.0  # a frame without pulses
        if kind == 2:
            widths: object = rng.uniform(1e-5, 2e-3, shape)  # per cell
            widths[rng.random(shape) < 0.2] = 1e-4
        elif kind == 3:
            widths = float(rng.choice([1e-4, 1e-3, 5e-5]))
        else:  # a broadcast scalar, as Chip passes it
            widths = np.broadcast_to(np.float64(rng.choice([1e-4, 1e-3])), shape)
        a.pulse(amps, widths, noisy=noisy)
        b.pulse(amps, widths, noisy=noisy)
        if k % 11 == 0:
            wait = float(10.0 ** rng.uniform(-3, 4))
            a.advance(wait)
            b.advance(wait)
        vgs = [0.0, 0.0, 2.0, -1.5][k % 4]
        ceiling = [None, 1e-5, 1e-6][k % 3]
        vds = [1.0, 0.1, 2.0][k % 3]
        ia = a.read(vds, vgs, noisy=noisy, ceiling_a=ceiling)
        ib = b.read(vds, vgs, noisy=noisy, ceiling_a=ceiling)
        np.testing.assert_allclose(ia, ib, rtol=CURRENT_RTOL, atol=1e-15)
        compared += ia.size
        if ceiling is not None:
            assert ia.max() <= ceiling
        if k % 5 == 0:  # a read with one gate bias per device (the emulated board's switches)
            vg = np.where(rng.random(shape) < 0.5, rng.uniform(-3, 3, shape), 0.0)
            np.testing.assert_allclose(a.current(vg, 1.0, noisy=noisy),
                                       b.current(vg, 1.0, noisy=noisy), rtol=CURRENT_RTOL)
        if k % 7 == 0:
            assert_same_state(a, b)
    assert_same_state(a, b)
    return compared


@pytest.mark.parametrize("noisy", [True, False])
def test_long_random_sequences_agree_with_numpy(noisy: bool) -> None:
    a, b = pair(seed=3)
    random_steps(a, b, 600, seed=11, noisy=noisy)
    # the wear refresh ran many times (every 32 pulses) and moved the window
    assert float(np.min(a._wear)) < 1.0
    np.testing.assert_allclose(a._wear, b._wear, rtol=1e-5)


def test_electron_barrier_and_rate_of_their_own_and_other_shapes() -> None:
    cal = load_calibration(None)
    cal = cal.with_params(programming={"rate_pos_scale": 3.0, "tunnel_scale_pos_v": 0.9})
    a, b = pair(rows=3, cols=5, seed=8, calibration=cal)
    random_steps(a, b, 300, seed=5)
    a1, b1 = pair(rows=1, cols=1, seed=2)
    random_steps(a1, b1, 200, seed=6)
    a2, b2 = pair(rows=32, cols=32, seed=2)
    random_steps(a2, b2, 60, seed=7)


def test_no_retention_loss_calibration() -> None:
    cal = load_calibration(None).with_params(retention={"loss_per_decade": 0.0})
    a, b = pair(seed=4, calibration=cal)
    random_steps(a, b, 200, seed=9)


def test_same_seed_same_noise_and_results_kept_stay_intact() -> None:
    a, b = pair(seed=21)
    rng = np.random.default_rng(2)
    kept_a, kept_b = [], []
    for _ in range(300):  # more results than one block of handed-out arrays
        amps = rng.uniform(-10, 10, (4, 4))
        kept_a.append(a.pulse_and_read(amps, 1e-4, 1.0, ceiling_a=1e-5))
        kept_b.append(b.pulse_and_read(amps, 1e-4, 1.0, ceiling_a=1e-5))
    np.testing.assert_allclose(np.array(kept_a), np.array(kept_b), rtol=CURRENT_RTOL)
    assert len({id(x) for x in kept_a}) == len(kept_a)
    # the noise is really drawn (the same operations without it differ by far more)
    c = FloatingGateArray(load_calibration(None), 4, 4, seed=21)
    quiet = c.read(1.0, noisy=False)
    assert np.max(np.abs(c.read(1.0) / quiet - 1)) > 1e-3


def test_reset_state_in_place() -> None:
    a, b = pair(seed=5)
    random_steps(a, b, 100, seed=1)
    a.reset_state(-2.0)
    b.reset_state(-2.0)
    np.testing.assert_array_equal(a.shift(), np.full((4, 4), -2.0))
    assert a.clock_s == 0.0 and not a.moved_v.any()
    random_steps(a, b, 100, seed=2)


def test_sim_chip_both_paths_through_the_driver() -> None:
    chips = [SimChip("sim://", seed=9, native=True), SimChip("sim://", seed=9, native=False)]
    assert [c.model.native for c in chips] == [True, False]
    rng = np.random.default_rng(4)
    for k in range(200):
        amps = rng.uniform(-10, 10, (4, 4))
        width = 1e-4 if k % 2 else rng.uniform(1e-5, 1e-3, (4, 4))
        out = [c.pulse_and_read(amps, width, vgs_v=0.5 if k % 3 == 0 else 0.0) for c in chips]
        np.testing.assert_allclose(out[0], out[1], rtol=CURRENT_RTOL)
        if k % 10 == 0:
            for c in chips:
                c.apply_pulses(amps, 1e-3)
                c.wait(100.0)
            np.testing.assert_allclose(chips[0].read_currents(), chips[1].read_currents(),
                                       rtol=CURRENT_RTOL)
    sweeps = [c.sweep_transfer((1, 2), np.linspace(-8, 8, 33)) for c in chips]
    np.testing.assert_allclose(sweeps[0], sweeps[1], rtol=CURRENT_RTOL)
    assert_same_state(chips[0].model, chips[1].model)


def test_driver_checks_refuse_bad_amplitudes_before_the_model() -> None:
    chip = SimChip("sim://", seed=1)
    before = chip.model.clock_s
    for bad, why in ((np.nan, "finite"), (np.inf, "finite"), (-np.inf, "finite"),
                     (1e308, "exceeds"), (15.01, "exceeds"), (-15.01, "exceeds")):
        amps = np.full((4, 4), 1.0)
        amps[2, 3] = bad
        if bad == 1e308:
            amps[:] = 1e308  # a finite matrix whose sum overflows
        with pytest.raises(LimitError, match=why):
            chip.pulse_and_read(amps, 1e-4)
    assert chip.model.clock_s == before
    # the compiled peak (C-contiguous float64) and the Python checks (any other layout)
    assert native.extension("limits_module") is not None, native.status("limits_module")
    assert chip._peak_abs is not None
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = rng.uniform(-20, 20, (4, 4)) * rng.choice([0.0, 1.0], (4, 4))
        assert chip._peak_abs(m) == np.abs(m).max()
    for bad, why in ((np.nan, "finite"), (np.inf, "finite"), (15.5, "exceeds")):
        amps = np.full((4, 4), 1.0)
        amps[0, 1] = bad
        for arg in (amps.T, amps.T.copy()):  # a transposed view is not C-contiguous
            with pytest.raises(LimitError, match=why):
                chip.pulse_and_read(arg, 1e-4)
    assert chip.model.clock_s == before
    np.testing.assert_array_equal(chip.pulse_and_read(np.full((4, 4), 2.0).T, 1e-4).shape,
                                  (4, 4))
    big = SimChip("sim://?rows=16&cols=16", rows=16, cols=16)  # NaN: the compiled pass, then numpy
    amps = np.zeros((16, 16))
    amps[3, 3] = np.nan
    with pytest.raises(LimitError, match="finite"):
        big.pulse_and_read(amps, 1e-4)


_FALLBACK = """
import json, numpy as np
from neuroflow_hil.native import extension
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.physics.fgt import FloatingGateArray
from neuroflow_hil.driver.errors import ConfigError
m = FloatingGateArray(load_calibration(None), 4, 4, seed=13)
try:
    FloatingGateArray(load_calibration(None), 4, 4, seed=13, native=True)
    refused = ""
except ConfigError as exc:
    refused = str(exc)
rng = np.random.default_rng(0)
out = [m.pulse_and_read(rng.uniform(-9, 9, (4, 4)), 1e-4, 1.0).tolist() for _ in range(50)]
from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.driver.errors import LimitError
chip = SimChip("sim://", seed=1)
limits = []
for bad in (float("nan"), 15.5):
    try:
        chip.pulse_and_read(np.full((4, 4), bad), 1e-4)
    except LimitError as exc:
        limits.append(str(exc))
print(json.dumps({"extension": extension("fgt_module") is not None, "native": m.native,
                  "refused": refused, "out": out, "compiled_check": chip._peak_abs is not None,
                  "limits": limits}))
"""


def test_native_off_in_a_subprocess_runs_the_numpy_code() -> None:
    env = {**os.environ, "NEUROFLOW_HIL_NATIVE": "0"}
    res = subprocess.run([sys.executable, "-c", _FALLBACK], env=env, cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    assert got["extension"] is False and got["native"] is False
    assert "NEUROFLOW_HIL_NATIVE=0" in got["refused"]
    assert got["compiled_check"] is False  # the driver checks in Python, refusing the same
    assert "finite" in got["limits"][0] and "exceeds" in got["limits"][1]
    # the same numpy code in this process gives the same numbers, bit for bit
    m = FloatingGateArray(load_calibration(None), 4, 4, seed=13, native=False)
    rng = np.random.default_rng(0)
    want = [m.pulse_and_read(rng.uniform(-9, 9, (4, 4)), 1e-4, 1.0).tolist() for _ in range(50)]
    assert got["out"] == want


def test_bench_physics_prints_its_json() -> None:
    """scripts/bench_physics.py keeps working and keeps its JSON shape (numbers not checked)."""
    res = subprocess.run([sys.executable, str(REPO / "scripts" / "bench_physics.py"),
                          "--cold-steps", "2", "--hot-steps", "20"],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["native"]["in_use"] == "extension" and data["numpy"]["in_use"] == "numpy"
    assert data["256x256"]["in_use"] == "numpy"
    for path in ("native", "numpy"):
        assert set(data[path]["cold"]) == {"step", "checks", "model_step"}
        assert data[path]["hot"]["median_us"] > 0
    assert set(data["ratio_native_over_numpy"]) == {"hot", "cold"}
