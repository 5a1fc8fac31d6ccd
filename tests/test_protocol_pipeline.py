"""Pipelined pulse-and-read frames (PROTOCOL.md section 3a) end to end: `pulse_and_read_many` on
`sim://` and on the host-port firmware over a real pty (firmware, analog bridge and simulated
chip in their own processes and threads), against N single `pulse_and_read` calls."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tomli_w
import tomllib
from cobs.cobs import decode as cobs_decode

from neuroflow_hil import open_chip
from neuroflow_hil.backends.mcu import McuChip
from neuroflow_hil.driver.errors import LimitError
from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.codec import STREAM_BIT, MsgType
from neuroflow_hil.protocol.errors import DutyCycleError

N = 40
BOARDS = Path(__file__).resolve().parent.parent / "boards"


def _frames(shape, n: int = N, seed: int = 0) -> np.ndarray:
    """Random small +/- frames with some cells left alone, as in the vision loop."""
    rng = np.random.default_rng(seed)
    amps = rng.uniform(0.5, 3.0, (n, *shape)) * np.where(np.arange(n) % 2, 1.0, -1.0)[:, None, None]
    amps[rng.random((n, *shape)) < 0.2] = 0.0
    return amps


def _singles(chip, amps, width) -> np.ndarray:
    return np.stack([chip.pulse_and_read(a, width) for a in amps])


@pytest.mark.parametrize("width", [1e-5, "per_cell"])
def test_sim_many_equals_single_calls(width):
    with open_chip("sim://?seed=7") as a, open_chip("sim://?seed=7") as b:
        w = np.full(a.shape, 2e-5) if width == "per_cell" else width
        amps = _frames(a.shape)
        np.testing.assert_array_equal(a.pulse_and_read_many(amps, w), _singles(b, amps, w))


@pytest.mark.parametrize("width", [1e-5, "per_cell"])
def test_firmware_many_equals_single_calls(width, tmp_path):
    """Same seed, same frames: the pipelined stream moves the same physics as one frame at a
    time (widths per cell go as PULSE_READ, one width as PULSE_READ_UNIFORM).

    The emulated board runs on the firmware's real-time clock, so the two runs leave other gaps
    between frames; the device here keeps its charge exactly (no retention loss), so those gaps
    cannot move the last bit of a reading and the two must agree bit for bit."""
    keeps = tmp_path / "no-retention-loss.toml"
    load_calibration().with_params(retention={"loss_per_decade": 0.0}).save(keeps)
    results = []
    for pipelined in (True, False):
        with emulation(kind="host", seed=5, calibration=keeps) as em, McuChip.from_url(
            f"serial://{em.url}?heartbeat=0"
        ) as chip:
            w = np.tile([1e-5, 2e-5, 3e-5, 4e-5], (chip.shape[0], 1)) if width == "per_cell" else width
            amps = _frames(chip.shape)
            model = em.bridge.board_model
            start_phys, start_fw = model.pulse_count, chip.frames_applied
            if pipelined:
                assert chip.window == 8
                out = chip.pulse_and_read_many(amps, w)
            else:
                out = _singles(chip, amps, w)
            assert chip.frames_applied - start_fw == N
            assert chip.status().frames_applied - start_fw == N
            chip.read_currents()  # the bridge has seen every pulse before this conversion
            assert model.pulse_count - start_phys == N
            if pipelined:
                stats = chip.client.stats
                assert stats.sends == stats.requests  # a clean link: nothing re-sent
            results.append(out)
    np.testing.assert_array_equal(results[0], results[1])


@pytest.fixture(scope="module")
def em():
    with emulation(kind="host", seed=6) as e:
        yield e


@pytest.fixture()
def chip(em):
    with McuChip.from_url(f"serial://{em.url}?heartbeat=0") as c:
        yield c


def test_frames_really_are_in_flight_together(chip):
    """The driver writes several stream frames before the first reply (one write for the first
    window), the first an ordinary request, the rest with the STREAM bit."""
    writes = []
    send_raw = chip.channel.send_raw
    chip.channel.send_raw = lambda data: (writes.append(data), send_raw(data))[1]
    try:
        chip.pulse_and_read_many(_frames(chip.shape, 20), 1e-5)
    finally:
        chip.channel.send_raw = send_raw
    first = [cobs_decode(f) for f in writes[0].split(b"\x00") if f]
    assert len(first) == chip.window
    types = [codec.decode(f).type for f in first]
    assert types[0] == MsgType.PULSE_READ_UNIFORM
    assert set(types[1:]) == {MsgType.PULSE_READ_UNIFORM | STREAM_BIT}
    seqs = [codec.decode(f).seq for f in first]
    assert seqs == [(seqs[0] + k) % codec.SEQ_MODULO for k in range(chip.window)]
    assert len(writes) < 20


def test_stream_across_the_sequence_wrap(chip, em):
    """Sequence numbers wrap from 0xFFFE to 0 in the middle of a stream: the firmware's
    predecessor rule and the driver's bookkeeping both follow."""
    model = em.bridge.board_model
    chip.client._seq = 0xFFFA
    before = model.pulse_count
    out = chip.pulse_and_read_many(_frames(chip.shape, 16), 1e-5)
    assert out.shape == (16, *chip.shape)
    assert chip.client.stats.out_of_order == 0
    assert chip.client._seq == (0xFFFA + 16) % codec.SEQ_MODULO
    chip.read_currents()
    assert model.pulse_count - before == 16
    assert chip.status().frames_applied == chip.frames_applied


def test_every_frame_is_checked_before_the_first_is_sent(chip, em):
    model = em.bridge.board_model
    amps = _frames(chip.shape, 10)
    amps[7, 1, 2] = chip.limits.vgs_max_abs_v + 0.5
    before_phys, before_fw = model.pulse_count, chip.status().frames_applied
    with pytest.raises(LimitError, match="exceeds the board limit"):
        chip.pulse_and_read_many(amps, 1e-5)
    amps[7, 1, 2] = np.nan
    with pytest.raises(LimitError, match="finite"):
        chip.pulse_and_read_many(amps, 1e-5)
    amps[7, 1, 2] = 1.0
    with pytest.raises(LimitError, match="pulse width"):
        chip.pulse_and_read_many(amps, chip.limits.pulse_width_max_s * 2)
    with pytest.raises(LimitError, match="shape"):
        chip.pulse_and_read_many(amps[:, :2], 1e-5)
    assert model.pulse_count == before_phys
    assert chip.status().frames_applied == before_fw
    assert chip.pulse_and_read_many(amps[:0], 1e-5).shape == (0, *chip.shape)


def test_window_option_one_sends_one_at_a_time(em):
    with McuChip.from_url(f"serial://{em.url}?heartbeat=0&window=1") as chip:
        assert chip.window == 1
        writes = []
        send_raw = chip.channel.send_raw
        chip.channel.send_raw = lambda data: (writes.append(data), send_raw(data))[1]
        chip.pulse_and_read_many(_frames(chip.shape, 5), 1e-5)
        chip.channel.send_raw = send_raw
        assert len(writes) == 5


def test_refused_frame_ends_the_stream_there(tmp_path):
    """A board whose duty-cycle budget runs out mid-stream: the caller gets the firmware's
    refusal for that frame, the frames before it were applied (their readouts come with the
    exception), nothing after it ran, and the driver's count still matches the board's. (Under
    QEMU, which builds firmware for any board file.)"""
    data = tomllib.loads((BOARDS / "qemu-mps2.toml").read_text())
    data["board"]["name"] = "qemu-mps2-duty"
    data["limits"]["duty_cycle_max"] = 0.01  # a 10 ms budget, refilled at 1 % of the time
    board = tmp_path / "qemu-mps2-duty.toml"
    board.write_text(tomli_w.dumps(data))
    with emulation(kind="qemu", seed=2, board=board) as em, McuChip.from_url(
        f"{em.url}?heartbeat=0&board={board}"
    ) as chip:
        model = em.bridge.board_model
        n = 30
        amps = np.full((n, *chip.shape), -1.0)
        with pytest.raises(DutyCycleError, match="duty") as info:
            chip.pulse_and_read_many(amps, 1e-3)  # 1 ms each: about ten fit the budget
        done = info.value.readouts.shape[0]
        assert 5 < done < n
        assert chip.status().frames_applied == chip.frames_applied == done
        chip.read_currents()
        assert model.pulse_count == done
        assert np.all(np.isfinite(info.value.readouts))
