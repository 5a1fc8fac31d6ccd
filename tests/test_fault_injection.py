"""The driver against the host-port firmware on a real pty, through a fault-injecting port.

Checks the Must-show claim: over 10,000 pulse-and-read frames at 1 % byte corruption (both
directions) the driver recovers every time, no pulse frame is applied twice or lost — counted
by the firmware's applied-frame counter *and* by the analog bridge, which sees every physical
pulse — and whatever failure reaches the caller is a clear `ChipError`.
"""

from __future__ import annotations

import numpy as np
import pytest
import serial

from neuroflow_hil.backends.mcu import McuChip
from neuroflow_hil.driver.errors import ChipConnectionError, ChipError
from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.protocol.errors import BusyError
from neuroflow_hil.protocol.faults import FaultRates, FaultyLink, FaultyPort
from neuroflow_hil.protocol.link import PortLink, open_serial_link


@pytest.fixture(scope="module")
def board():
    with emulation(kind="host", seed=3) as em:
        yield em


def _faulty_chip(em, rates: FaultRates, seed: int, retries: int, timeout_s: float = 0.01,
                 pyserial_like: bool = True, faults_during_open: bool = True):
    """The chip behind a fault injector: the pyserial-like `FaultyPort` around pyserial's own
    port, or (cheaper per byte, for the long run) `FaultyLink` around the driver's link."""
    if pyserial_like:
        faulty = FaultyPort(serial.serial_for_url(em.url, timeout=0.002), rates, seed=seed)
        link = PortLink(faulty, name=em.url)
    else:
        faulty = link = FaultyLink(open_serial_link(em.url), rates, seed=seed)
    faulty.enabled = faults_during_open
    chip = McuChip.open_link(
        link, f"serial://{em.url}", {"retries": retries, "timeout": timeout_s, "heartbeat": 0}
    )
    faulty.enabled = True
    return chip, faulty


def _settle(chip, faulty) -> None:
    """Faults off and room to retry, then one clean exchange: the board's count is final and
    the driver's has caught up with it."""
    faulty.enabled = False
    chip.client.retries = 20
    chip.pulse_and_read(np.zeros(chip.shape), 1e-5)


def _pulses(shape, n: int) -> np.ndarray:
    """Alternating small +/- frames: every frame moves the devices a little, none saturates."""
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return sign[:, None, None] * np.full((n, *shape), 2.0)


def test_10000_frames_at_1_percent_corruption(board):
    model = board.bridge.board_model
    # ~12 % of round trips get through both ways untouched (0.99 ** 208 bytes), so a frame
    # takes ~8 sends on average and rarely 100+: the retry budget must cover that tail.
    chip, faulty = _faulty_chip(board, FaultRates(corrupt=0.01), seed=11, retries=300,
                                timeout_s=0.005, pyserial_like=False)
    try:
        n = 10_000
        start_fw = chip.status().frames_applied
        start_phys = model.pulse_count
        for amps in _pulses(chip.shape, n):
            cur = chip.pulse_and_read(amps, 1e-5)
            assert cur.shape == chip.shape and np.all(np.isfinite(cur))
        faulty.enabled = False
        st = chip.status()
        assert st.frames_applied - start_fw == n
        assert model.pulse_count - start_phys == n
        stats = chip.client.stats
        # the faults really happened and really were recovered from
        assert faulty.counts.corrupted > 0.005 * faulty.counts.bytes_seen
        assert stats.sends > 1.5 * stats.requests
        assert st.rx_crc_errors + st.rx_framing_errors > 0
        assert st.retries_served > 0  # re-sent frames the firmware answered from its cache
        print(
            f"\n{n} frames: {stats.sends} sends, {stats.timeouts} timeouts, "
            f"{stats.garbled_replies} garbled replies, {stats.garbled_requests} garbled requests, "
            f"{st.retries_served} served from the retry cache, {faulty.counts}"
        )
    finally:
        chip.close()


def test_pipelined_frames_at_1_percent_corruption_drops_and_duplicates(board):
    """The same claim for `pulse_and_read_many` (up to 8 frames in flight, protocol revision
    e): 1 % of the bytes corrupted, plus dropped and doubled bytes, both ways. Every frame is
    applied exactly once and in order (the applied-frame counter of each reply is checked one
    by one), whatever was lost, re-sent, refused as out of order or answered from the cache."""
    model = board.bridge.board_model
    rates = FaultRates(corrupt=0.01, drop=0.002, duplicate=0.002)
    chip, faulty = _faulty_chip(board, rates, seed=13, retries=300, timeout_s=0.005,
                                pyserial_like=False)
    try:
        assert chip.window == 8
        n, chunk = 3000, 200
        start_fw = chip.status().frames_applied
        start_phys = model.pulse_count
        amps = _pulses(chip.shape, chunk)
        for _ in range(n // chunk):
            cur = chip.pulse_and_read_many(amps, 1e-5)
            assert cur.shape == (chunk, *chip.shape) and np.all(np.isfinite(cur))
        faulty.enabled = False
        st = chip.status()
        assert st.frames_applied - start_fw == n
        assert model.pulse_count - start_phys == n
        # every pulse the bridge saw is one of ours, in our order: +2 V, -2 V, +2 V, ...
        signs = [np.sign(p.amps_v[0, 0]) for p in list(model.pulses)[-n:]]
        assert signs == [1.0, -1.0] * (n // 2)
        stats = chip.client.stats
        c = faulty.counts
        assert c.corrupted > 0.005 * c.bytes_seen and c.dropped and c.duplicated
        assert stats.sends > 1.5 * stats.requests
        assert st.retries_served > 0  # frames whose reply was lost, answered from the cache
        print(
            f"\n{n} pipelined frames: {stats.sends} sends, {stats.timeouts} timeouts, "
            f"{stats.garbled_replies} garbled replies, {stats.stale_replies} stale, "
            f"{st.retries_served} served from the retry cache, {c}"
        )
    finally:
        chip.close()


def test_pipelined_failures_are_clear_and_accounted(board):
    """Too few retries: some streams fail part way, each with a `ChipConnectionError`
    carrying the readouts of the frames confirmed before it; the frames that reached the
    devices are at least those and at most everything sent."""
    model = board.bridge.board_model
    chip, faulty = _faulty_chip(board, FaultRates(corrupt=0.002), seed=8, retries=1,
                                faults_during_open=False)
    ok = failed = confirmed = 0
    try:
        start_phys = model.pulse_count
        amps = _pulses(chip.shape, 10)
        for _ in range(30):
            try:
                chip.pulse_and_read_many(amps, 1e-5)
                ok += 1
                confirmed += 10
            except ChipConnectionError as exc:
                assert "PULSE_READ_UNIFORM frame" in str(exc)
                confirmed += exc.readouts.shape[0]
                failed += 1
        _settle(chip, faulty)
        applied = model.pulse_count - start_phys
        assert ok > 0 and failed > 0
        assert confirmed <= applied <= 30 * 10
        assert chip.status().frames_applied == chip.frames_applied
    finally:
        chip.close()


def test_drops_duplicates_and_delays(board):
    model = board.bridge.board_model
    rates = FaultRates(corrupt=0.002, drop=0.002, duplicate=0.002, delay=0.01, delay_s=0.004)
    chip, faulty = _faulty_chip(board, rates, seed=5, retries=30)
    try:
        n = 1000
        start_phys = model.pulse_count
        start_fw = chip.frames_applied
        for amps in _pulses(chip.shape, n):
            chip.pulse_and_read(amps, 1e-5)
        faulty.enabled = False
        assert chip.status().frames_applied - start_fw == n
        assert model.pulse_count - start_phys == n
        c = faulty.counts
        assert c.dropped and c.duplicated and c.delayed and c.corrupted
    finally:
        chip.close()


def test_failures_the_caller_sees_are_clear_and_accounted(board):
    """Too few retries for the fault rate: some calls fail, each with a `ChipConnectionError`;
    the frames that did reach the devices are exactly the successes plus some of the failures."""
    model = board.bridge.board_model
    chip, faulty = _faulty_chip(board, FaultRates(corrupt=0.01), seed=2, retries=0,
                                faults_during_open=False)
    ok = failed = 0
    try:
        start_phys = model.pulse_count
        for amps in _pulses(chip.shape, 300):
            try:
                chip.pulse_and_read(amps, 1e-5)
                ok += 1
            except ChipError as exc:
                # no reply in time, or (the board still busy with a request given up on) BUSY
                assert isinstance(exc, (ChipConnectionError, BusyError)), repr(exc)
                assert "PULSE_READ" in str(exc)
                failed += 1
        _settle(chip, faulty)
        applied = model.pulse_count - start_phys
        assert ok > 0 and failed > 0
        assert ok <= applied <= ok + failed
        # the driver's own count has caught up with the board's
        assert chip.status().frames_applied == chip.frames_applied
    finally:
        chip.close()


def test_recovery_over_tcp_to_the_firmware_under_qemu():
    """The same recovery on the socket link (QEMU's UART over TCP), via the `faults=` option."""
    with emulation(kind="qemu", seed=2) as em:
        model = em.bridge.board_model
        url = f"{em.url}?heartbeat=0&timeout=0.05&retries=100&faults=corrupt=0.003,seed=4"
        with McuChip.from_url(url) as chip:
            start_phys, start_fw = model.pulse_count, chip.frames_applied
            for amps in _pulses(chip.shape, 200):
                chip.pulse_and_read(amps, 1e-5)
            chip.link.enabled = False
            assert chip.status().frames_applied - start_fw == 200
            assert chip.client.stats.sends > chip.client.stats.requests
            chip.read_currents()  # the bridge has seen every pulse before this conversion
            assert model.pulse_count - start_phys == 200
