"""The default calibration reproduces the Fig. 2 targets of the source paper (DESIGN.md table).

Every tolerance is stated next to its assertion. Reads are at V_ds = 1 V and V_gs = 0 V
unless a test says otherwise.
"""

from __future__ import annotations

import numpy as np
import pytest

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization import protocols as proto
from neuroflow_hil.physics.calibration import load_calibration

READ_NOISE_REL = 0.01  # the default calibration's relative read noise (noise.read_sigma_rel)


@pytest.fixture()
def chip():
    with SimChip(seed=11) as c:
        yield c


def test_2b_clockwise_window_11p2_v_for_10_v_sweep(chip):
    windows = []
    for cell in [(0, 0), (1, 2), (2, 1), (3, 3)]:
        res = proto.transfer(chip, cell, v_max=10.0)
        fwd, bwd = proto.threshold_voltages(res)
        assert fwd < bwd, "clockwise loop: the backward branch turns off at a higher V_gs"
        windows.append(bwd - fwd)
    # paper: 11.2 V; tolerance ±0.5 V on the mean of four devices, ±1.5 V on each
    assert abs(np.mean(windows) - 11.2) <= 0.5, windows
    assert all(abs(w - 11.2) <= 1.5 for w in windows), windows


def test_2b_s4_window_grows_with_max_vgs(chip):
    v_maxes = (6.0, 8.0, 10.0, 12.0, 15.0)
    windows = [proto.memory_window(proto.transfer(chip, (0, 0), v_max=v)) for v in v_maxes]
    assert all(b > a + 0.3 for a, b in zip(windows, windows[1:], strict=False)), windows


def _branch_steps(res: proto.TransferResult) -> tuple[np.ndarray, np.ndarray]:
    """The steps of ln I_ds along the forward and along the backward branch of a sweep."""
    log_i = np.log(res.ids)
    return np.diff(log_i[: res.turn + 1]), np.diff(log_i[res.turn :])


@pytest.mark.parametrize("v_max", [5.0, 7.5, 10.0, 12.5, 15.0])
def test_s4_every_sweep_branch_is_monotonic_within_read_noise(chip, v_max):
    """No dip or bump: the forward branch never falls and the backward branch never rises by
    more than three standard deviations of the difference of two reads."""
    res = proto.transfer(chip, (0, 0), v_max=v_max)
    tol = 3 * np.sqrt(2) * READ_NOISE_REL
    forward, backward = _branch_steps(res)
    assert forward.min() > -tol, (res.vgs[np.argmin(forward)], forward.min())
    assert backward.max() < tol, (res.vgs[res.turn + np.argmax(backward)], backward.max())
    # and the loop is open: clockwise, the backward branch turns off at a higher V_gs
    fwd, bwd = proto.threshold_voltages(res)
    assert bwd > fwd


@pytest.mark.parametrize("v_max", [5.0, 10.0, 15.0])
def test_s4_branches_are_monotonic_in_the_physics_itself(v_max):
    """Without read noise the branches never turn back at all (to float32 rounding): what
    is left of a dip in the noisy test above is the reads' own noise."""
    quiet = load_calibration().with_params(noise={"read_sigma_rel": 0.0, "read_floor_a": 0.0})
    with SimChip(calibration=quiet, seed=11) as c:
        res = proto.transfer(c, (0, 0), v_max=v_max)
    forward, backward = _branch_steps(res)
    assert forward.min() > -1e-3 and backward.max() < 1e-3


def test_2b_transfer_spans_off_to_on(chip):
    res = proto.transfer(chip, (0, 0), v_max=10.0)
    # n-type channel: off at the ≈ 1e-9 A leakage floor (within half a decade), tens of µA at
    # +10 V (the seed's on/off ≈ 1e-9 / 1e-5 A at V_ds = 1 V)
    assert abs(np.log10(res.ids.min()) + 9) <= 0.5, res.ids.min()
    assert 1e-5 < res.ids.max() < 1e-4


def test_2c_pulse_trains_step_up_then_down_and_saturate(chip):
    proto.prepare(chip, 7.5, repeats=16)
    g = proto.pulse_train(chip, 16, 7.5, 1e-3, cells=[(1, 1)]).conductance_s[:, 1, 1]
    up, down = g[:16], g[16:]
    steps_up, steps_down = np.diff(up), np.diff(down)
    # step by step: every step goes the driven way, up to read noise once saturated
    tol = 3 * np.sqrt(2) * READ_NOISE_REL
    assert np.all(steps_up > -tol * up[1:]) and np.all(steps_down < tol * down[1:])
    assert np.sum(steps_up > 0) >= 14 and np.sum(steps_down < 0) >= 14
    assert up[-1] > 20 * up[0] and down[-1] < up[-1] / 20
    # saturating: the last steps are much smaller than the largest (< 50 %)
    assert steps_up[-3:].mean() < 0.5 * steps_up.max()
    assert np.abs(steps_down[-3:]).mean() < 0.5 * np.abs(steps_down).max()


def test_2d_delta_g_grows_with_amplitude_and_width(chip):
    amp = proto.amplitude_dependence(chip, width_s=1e-3)
    assert np.all(np.diff(amp.delta_g_s) > 0), amp.delta_g_s
    assert amp.delta_g_s[-1] > 100 * amp.delta_g_s[0]
    wid = proto.width_dependence(chip, amplitude_v=-7.5)
    # grows with width until the window is full (last point may saturate within noise)
    assert np.all(np.diff(wid.delta_g_s[:-1]) > 0), wid.delta_g_s
    assert wid.delta_g_s[-1] > 100 * wid.delta_g_s[0]


def test_2e_one_15v_100us_pulse_switches_low_to_high(chip):
    res = proto.switching(chip, amplitude_v=-15.0, width_s=1e-4)
    # read bias: V_gs = +5 V, V_ds = 2 V (protocols.SWITCHING_READ_*); paper: ≈ 60 µA change
    assert (res.vgs_read_v, res.vds_v) == (5.0, 2.0)
    assert res.current_a[0] < 1e-6
    assert abs(res.delta_a - 60e-6) <= 15e-6, res.delta_a


def test_2f_many_distinguishable_analog_states(chip):
    proto.prepare(chip, 7.5, 1e-4, repeats=100)
    tr = proto.pulse_train(chip, 100, 7.5, 1e-4, cells=[(2, 2)])
    i = tr.current_a[:, 2, 2]
    up, down = i[:100], i[100:]
    rel_steps = np.diff(up) / up[1:]
    # distinguishable: a step larger than 3 read-noise sigma (of the difference of two reads)
    distinct = int(np.sum(rel_steps > 3 * np.sqrt(2) * READ_NOISE_REL))
    assert distinct >= 40, distinct
    assert up[-1] > 30 * up[0]
    assert down[-1] < 3 * up[0], "100 positive pulses bring the device back near its start"


def test_2g_endurance_8000_cycles_keeps_both_states(chip):
    res = proto.endurance(chip, cycles=8000, read_every=500)
    low = np.median(res.low_a, axis=(1, 2))
    high = np.median(res.high_a, axis=(1, 2))
    assert res.cycle[-1] == 8000
    # within half a decade of 1e-9 A (low) and 1e-5 A (high) at every read, first to last
    assert np.all(np.abs(np.log10(low) + 9) <= 0.5), low
    assert np.all(np.abs(np.log10(high) + 5) <= 0.5), high


@pytest.mark.parametrize("state, level", [("high", 1e-5), ("low", 1e-9)])
def test_2h_retention_beyond_1e4_s(chip, state, level):
    res = proto.retention(chip, state, times_s=proto.log_time_grid(2e4, per_decade=4))
    m = np.median(res.current_a, axis=(1, 2))
    assert res.time_s[-1] >= 1e4
    assert abs(np.log10(m[0] / level)) <= 0.5
    # both states within a factor 2 of their first read after > 1e4 s
    assert np.all((m / m[0] < 2.0) & (m / m[0] > 0.5)), m


def test_2l_sixteen_devices_mean_curve_with_moderate_spread(chip):
    tr = proto.variation(chip, 16, 7.5, 1e-3)
    g = tr.conductance_s.reshape(32, -1)
    assert g.shape[1] == 16
    mean = g.mean(axis=1)
    assert mean[15] > 10 * mean[0] and mean[31] < mean[15] / 10
    cv = g.std(axis=1) / mean
    # visible but moderate device-to-device spread
    assert 0.05 < cv.mean() < 0.4, cv
    assert cv.max() < 0.6, cv


def test_same_seed_same_physics_other_seed_other_devices():
    def run(seed: int) -> np.ndarray:
        with SimChip(seed=seed) as c:
            return proto.pulse_train(c, 8, 7.5, 1e-3).current_a

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.allclose(run(5), run(6), rtol=1e-3)
