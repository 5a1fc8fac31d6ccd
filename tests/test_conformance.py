"""The driver contract, run unchanged against every backend in `tests/backends.py`."""

from __future__ import annotations

import numpy as np
import pytest

from neuroflow_hil import ChipClosedError, LimitError, open_chip

# Pulses that move any healthy device clearly and stay well inside every board's limits.
PROGRAM_V = 10.0
PROGRAM_W = 1e-3


@pytest.fixture()
def chip(chip_url):
    with open_chip(chip_url) as c:
        yield c


def _pulse_all(chip, volts, width=PROGRAM_W, times=1):
    for _ in range(times):
        chip.apply_pulses(np.full(chip.shape, volts), width)


class TestConformance:
    def test_info_shape_and_limits(self, chip):
        info = chip.info
        assert (info.rows, info.cols) == chip.shape
        assert info.rows >= 1 and info.cols >= 1
        lim = info.limits
        assert 0 < lim.vgs_max_abs_v <= 40
        assert 0 < lim.pulse_width_min_s <= lim.pulse_width_max_s
        assert lim.vds_min_v <= 1.0 <= lim.vds_max_v
        assert info.backend and info.url

    def test_read_shape_units(self, chip):
        cur = chip.read_currents(vds_v=1.0)
        assert cur.shape == chip.shape
        assert cur.dtype == np.float64
        assert np.all(np.isfinite(cur))
        # Drain currents of this device family: femtoamperes to milliamperes.
        assert np.all(cur > -1e-9) and np.all(cur < 1e-2)

    def test_negative_pulses_raise_current_positive_lower_it(self, chip):
        _pulse_all(chip, +PROGRAM_V, times=4)
        low = chip.read_currents()
        _pulse_all(chip, -PROGRAM_V, times=4)
        high = chip.read_currents()
        assert np.all(high > 3 * low), (low, high)
        _pulse_all(chip, +PROGRAM_V, times=4)
        low2 = chip.read_currents()
        assert np.all(low2 < high / 3)

    def test_zero_amplitude_means_no_pulse(self, chip):
        _pulse_all(chip, +PROGRAM_V, times=4)
        before = chip.read_currents()
        amps = np.zeros(chip.shape)
        amps[0, 0] = -PROGRAM_V
        for _ in range(4):
            chip.apply_pulses(amps, PROGRAM_W)
        after = chip.read_currents()
        assert after[0, 0] > 3 * before[0, 0]
        rest = np.ones(chip.shape, bool)
        rest[0, 0] = False
        if rest.any():
            np.testing.assert_allclose(after[rest], before[rest], rtol=0.2, atol=1e-11)

    def test_reads_do_not_change_state(self, chip):
        _pulse_all(chip, -PROGRAM_V, times=2)
        reads = np.array([chip.read_currents() for _ in range(20)])
        spread = reads.std(axis=0) / reads.mean(axis=0)
        assert np.all(spread < 0.1)
        drift = np.abs(reads[-1] - reads[0]) / reads[0]
        assert np.all(drift < 0.1)

    def test_pulse_and_read_matches_separate_calls(self, chip):
        _pulse_all(chip, +PROGRAM_V, times=4)
        amps = np.full(chip.shape, -PROGRAM_V)
        cur = chip.pulse_and_read(amps, PROGRAM_W, vds_v=1.0)
        assert cur.shape == chip.shape
        again = chip.read_currents()
        np.testing.assert_allclose(cur, again, rtol=0.1, atol=1e-11)

    def test_transfer_sweep(self, chip):
        v = np.concatenate([np.linspace(-5, 5, 21), np.linspace(5, -5, 21)])
        cur = chip.sweep_transfer((0, 0), v, vds_v=1.0, dwell_s=1e-3)
        assert cur.shape == v.shape
        # n-type channel: current grows with gate voltage on the forward branch
        assert cur[20] > 10 * cur[0]

    @pytest.mark.parametrize(
        "amps_scale, width",
        [(2.0, 1e-3), (1.0, 1e3), (1.0, 0.0), (np.nan, 1e-3)],
        ids=["amplitude", "width-long", "width-zero", "nan"],
    )
    def test_limits_refused_and_nothing_changes(self, chip, amps_scale, width):
        before = chip.read_currents()
        amps = np.full(chip.shape, -chip.limits.vgs_max_abs_v * amps_scale)
        with pytest.raises(LimitError):
            chip.apply_pulses(amps, width)
        with pytest.raises(LimitError):
            chip.pulse_and_read(amps, width)
        after = chip.read_currents()
        np.testing.assert_allclose(after, before, rtol=0.1, atol=1e-11)

    def test_bad_shapes_and_biases_refused(self, chip):
        r, c = chip.shape
        with pytest.raises(LimitError):
            chip.apply_pulses(np.zeros((r + 1, c)), PROGRAM_W)
        with pytest.raises(LimitError):
            chip.read_currents(vds_v=chip.limits.vds_max_v + 1.0)
        with pytest.raises(LimitError):
            chip.sweep_transfer((r, c), [0.0, 1.0])
        with pytest.raises(LimitError):
            chip.sweep_transfer((0, 0), [0.0, chip.limits.vgs_max_abs_v + 1.0])

    def test_safe_state(self, chip):
        chip.safe()
        cur = chip.read_currents()
        assert cur.shape == chip.shape

    def test_closed_chip_refuses_calls(self, chip_url):
        chip = open_chip(chip_url)
        chip.close()
        chip.close()  # idempotent
        assert chip.closed
        for call in (
            lambda: chip.read_currents(),
            lambda: chip.apply_pulses(np.zeros(chip.shape), PROGRAM_W),
            lambda: chip.info,
            lambda: chip.safe(),
        ):
            with pytest.raises(ChipClosedError):
                call()
