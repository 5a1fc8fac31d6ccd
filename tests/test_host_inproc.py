"""The host-port firmware with its analog bridge in its own process (host_inproc).

Real processes, a real pty, the real firmware library: nothing is mocked.
"""

from __future__ import annotations

import contextlib
import os
import signal

import numpy as np
import pytest
from processes import wait_gone

from neuroflow_hil.driver.errors import ChipConnectionError, ChipError, ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.firmware.emulate import emulation


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(8)
    return [rng.uniform(0.5, 9.0, (4, 4)) * (1 if k % 2 else -1) for k in range(n)]


def test_bridge_in_the_firmware_process_gives_the_socket_bridges_currents() -> None:
    frames = _frames(40)
    got = {}
    for inproc in (False, True):
        with emulation("host", seed=11, bridge_inproc=inproc) as em, \
                open_chip(f"serial://{em.url}?heartbeat=0") as chip:
            single = np.stack([chip.pulse_and_read(a, 1e-4) for a in frames[:20]])
            many = chip.pulse_and_read_many(frames[20:], 1e-4)
            got[inproc] = np.concatenate([single, many])
            assert chip.status().frames_applied == len(frames)
    # same firmware, physics and seed; only the real time between frames differs (retention
    # runs on the firmware's clock: <= 0.11 % measured, also on a loaded machine), while a
    # pulse lost, doubled, cut short or sent to another cell moves a reading by far more
    np.testing.assert_allclose(got[True], got[False], rtol=0.01)


def test_it_stops_on_sigterm_and_a_killed_one_is_a_clear_error() -> None:
    with emulation("host", seed=2, bridge_inproc=True) as em:
        chip = open_chip(f"serial://{em.url}?heartbeat=0&timeout=0.2&retries=1")
        chip.pulse_and_read(_frames(1)[0], 1e-4)
        os.kill(em.pid, signal.SIGTERM)
        assert wait_gone(em.pid, 10)
        with pytest.raises(ChipConnectionError):
            chip.pulse_and_read(_frames(1)[0], 1e-4)
        with contextlib.suppress(ChipError):
            chip.close()


def test_bridge_inproc_is_for_the_host_port_only() -> None:
    with pytest.raises(ConfigError, match="host port only"), emulation("qemu", bridge_inproc=True):
        pass
