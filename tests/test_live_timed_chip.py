"""The timing proxy the live loop puts in front of a chip: same limits, same answers, timings."""

from __future__ import annotations

import numpy as np
import pytest

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.driver.errors import LimitError
from neuroflow_hil.live.timed_chip import TimedChip


def test_proxy_answers_like_the_chip_and_splits_sim_timings() -> None:
    a, b = SimChip(seed=4), SimChip(seed=4)
    timed = TimedChip(b)
    amps = np.zeros((4, 4))
    amps[1, 2] = -7.5
    assert np.array_equal(a.pulse_and_read(amps, 1e-3), timed.pulse_and_read(amps, 1e-3))
    t = timed.take_timings()
    assert set(t) == {"pulses", "read"} and all(v >= 0 for v in t.values())
    assert timed.take_timings() == {}
    assert timed.limits == b.limits and timed.shape == b.shape and timed.scheme == "sim"


def test_out_of_limit_pulse_never_reaches_the_chip() -> None:
    inner = SimChip(seed=4)
    timed = TimedChip(inner)
    before = inner.read_currents()
    with pytest.raises(LimitError):
        timed.pulse_and_read(np.full((4, 4), inner.limits.vgs_max_abs_v + 1), 1e-3)
    # only read noise between the two reads: a pulse this strong would move I_ds by decades
    assert np.allclose(inner.read_currents(), before, rtol=0.05)
    assert timed.take_timings() == {}


def test_closing_the_proxy_makes_the_chip_safe_but_leaves_it_open() -> None:
    inner = SimChip(seed=4)
    timed = TimedChip(inner)
    timed.close()
    assert timed.closed and not inner.closed
    inner.close()
