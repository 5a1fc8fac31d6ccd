"""`McuChip` against the host-port firmware on a real pty (analog side: the simulated chip via
the bridge): open/info, idempotent retries, firmware refusals as exceptions, heartbeat and
watchdog, safe state on close, unplugged and silent boards, the CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cobs.cobs import decode as cobs_decode

from neuroflow_hil import open_chip
from neuroflow_hil.backends import mcu
from neuroflow_hil.backends.mcu import McuChip, serial_target
from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError, LimitError
from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.codec import MsgType
from neuroflow_hil.protocol.errors import FirmwareLimitError
from neuroflow_hil.protocol.framing import DELIMITER, encode_frame

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def em():
    with emulation(kind="host", seed=4) as e:
        yield e


@pytest.fixture()
def chip(em):
    with open_chip(f"serial://{em.url}?heartbeat=0") as c:
        yield c


def test_registry_opens_serial_url_and_info(chip, em):
    assert isinstance(chip, McuChip)
    info = chip.info
    assert info.backend == "mcu" and info.firmware_version
    assert (info.rows, info.cols) == (4, 4)
    assert info.board == "qemu-mps2"  # the board the firmware names, loaded from boards/
    assert info.extra["virtual_time"] is True
    assert info.limits.vgs_max_abs_v == 15.0


def test_faults_option_wraps_the_link(em):
    model = em.bridge.board_model
    url = f"serial://{em.url}?heartbeat=0&timeout=0.01&retries=100&faults=corrupt=0.005,seed=2"
    with open_chip(url) as c:
        start = model.pulse_count
        for k in range(200):
            c.pulse_and_read(np.full(c.shape, 1.0 if k % 2 else -1.0), 1e-5)
        assert c.client.stats.sends > c.client.stats.requests  # faults happened...
        c.link.enabled = False
        assert c.status().frames_applied == c.frames_applied  # ...and nothing was lost
        assert _eventually(lambda: model.pulse_count - start == 200)
        assert c.info.extra["status"]["rx_crc_errors"] + c.info.extra["status"][
            "rx_framing_errors"] > 0
    with pytest.raises(ConfigError, match="unknown fault setting 'flip'"):
        open_chip(f"serial://{em.url}?faults=flip=0.1")


def test_bad_timeout_or_retries(em):
    for opt in ("timeout=0", "retries=-1", "timeout=abc"):
        with pytest.raises(ConfigError):
            open_chip(f"serial://{em.url}?{opt}")


def test_url_targets():
    assert serial_target("serial:///dev/ttyACM0?timeout=0.1") == "/dev/ttyACM0"
    assert serial_target("socket://127.0.0.1:5555?retries=2") == "socket://127.0.0.1:5555"
    assert serial_target("rfc2217://host:7000") == "rfc2217://host:7000"
    with pytest.raises(ConfigError):
        serial_target("serial://")
    with pytest.raises(ConfigError, match="unknown option"):
        open_chip("serial:///dev/null?speed=3")


def test_retried_pulse_frame_is_answered_but_applied_once(chip, em):
    """Re-send the identical PULSE frame (same seq, same CRC) by hand: the board answers it
    again, byte for byte, from its cache, and the physics sees one pulse."""
    client = chip.client
    before_fw = chip.status()
    before_phys = em.bridge.board_model.pulse_count
    seq = 0x1234
    amps = np.full(16, -5000)
    wire = DELIMITER + encode_frame(
        codec.encode(MsgType.PULSE, seq, codec.pulse_frame(amps, np.full(16, 100)))
    )
    replies = []
    with client.lock:
        for _ in range(3):
            client.channel.send_raw(wire)
            replies.append(client.channel.recv(1.0))
    assert replies[0] == replies[1] == replies[2]
    frame = codec.decode(replies[0])
    assert (frame.type, frame.seq) == (MsgType.PULSE | 0x80, seq)
    done = codec.parse_pulse_reply(frame.payload)
    after = chip.status()
    assert done.frames_applied == before_fw.frames_applied + 1 == after.frames_applied
    assert after.retries_served == before_fw.retries_served + 2
    assert em.bridge.board_model.pulse_count == before_phys + 1


def test_firmware_refusal_is_a_limit_error(chip, em):
    """Bypass the host checks: the firmware itself refuses 16 V and names field and cell."""
    before = em.bridge.board_model.pulse_count
    amps = np.zeros(16, dtype=np.int64)
    amps[6] = 16000
    with pytest.raises(FirmwareLimitError) as exc:
        chip.client.request(MsgType.PULSE, codec.pulse_frame(amps, np.full(16, 100)))
    assert isinstance(exc.value, LimitError)
    msg = str(exc.value)
    assert "LIMIT" in msg and "amplitude = 16000 mV" in msg and "row 1, col 2" in msg
    assert em.bridge.board_model.pulse_count == before


def test_host_refuses_before_sending(chip, em):
    sends = chip.client.stats.sends
    with pytest.raises(LimitError):
        chip.pulse_and_read(np.full(chip.shape, 20.0), 1e-3)
    assert chip.client.stats.sends == sends


def test_board_file_stricter_than_firmware_is_refused(em, tmp_path):
    strict = (REPO / "boards" / "qemu-mps2.toml").read_text().replace(
        "vgs_max_abs_v = 15.0", "vgs_max_abs_v = 10.0"
    )
    path = tmp_path / "strict.toml"
    path.write_text(strict)
    with pytest.raises(ConfigError, match="looser limits.*vgs_max_abs_v 15 > 10"):
        open_chip(f"serial://{em.url}?heartbeat=0&board={path}")


def test_looser_board_file_gets_the_firmware_limits(em, tmp_path):
    # a board file with only limits (no analog parts to check against them)
    loose = (REPO / "boards" / "sim.toml").read_text().replace(
        "vgs_max_abs_v = 15.0", "vgs_max_abs_v = 20.0"
    )
    path = tmp_path / "loose.toml"
    path.write_text(loose)
    with open_chip(f"serial://{em.url}?heartbeat=0&board={path}") as c:
        assert c.limits.vgs_max_abs_v == 15.0
        with pytest.raises(LimitError):
            c.apply_pulses(np.full(c.shape, 17.0), 1e-3)


def test_heartbeat_keeps_the_watchdog_fed(em):
    watchdog_s = 0.5  # boards/qemu-mps2.toml
    with open_chip(f"serial://{em.url}") as c:
        trips = c.status().watchdog_trips
        time.sleep(3 * watchdog_s)
        assert c.status().watchdog_trips == trips
    with open_chip(f"serial://{em.url}?heartbeat=0") as c:
        trips = c.status().watchdog_trips
        time.sleep(3 * watchdog_s)
        st = c.status()
        assert st.watchdog_trips > trips
        # not latched: the next request runs normally
        assert c.read_currents().shape == c.shape


def _eventually(cond, within_s: float = 5.0) -> bool:
    """The bridge applies the firmware's posted SPI writes on its own thread, a moment after
    the firmware has answered the host: poll for the state instead of racing it."""
    end = time.monotonic() + within_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_close_leaves_every_gate_and_the_drain_at_zero(em):
    model = em.bridge.board_model
    c = open_chip(f"serial://{em.url}?heartbeat=0")
    c.set_vds(1.5)
    assert _eventually(lambda: abs(model.bias_dac.volts(0) - 1.5) < 1e-3)
    c.close()
    assert _eventually(lambda: model.bias_dac.volts(0) == 0.0)
    assert not np.any(model.gate_voltages())
    assert model.switch_word == 0


def test_wait_advances_virtual_time(chip, em):
    before = em.bridge.board_model.model.clock_s
    chip.wait(1e4)
    chip.read_currents()  # a conversion: the bridge has seen everything before it
    assert em.bridge.board_model.model.clock_s - before >= 1e4 - 1


def test_long_sweep_is_split_into_requests(chip):
    v = np.concatenate([np.linspace(-5, 5, 300), np.linspace(5, -5, 300)])
    requests = chip.client.stats.requests
    cur = chip.sweep_transfer((1, 1), v, dwell_s=1e-4)
    assert cur.shape == v.shape and np.all(np.isfinite(cur))
    assert chip.client.stats.requests - requests == -(-v.size // chip.max_sweep_points)
    assert cur[299] > 10 * cur[0]


def test_sweep_outlasting_every_reply_timeout_is_waited_for(em, monkeypatch):
    """A sweep that takes far longer than every try's reply timeout together (as under a
    loaded emulator): each re-send is answered BUSY, the driver keeps waiting, and the sweep
    runs once. The analog side is made slow (1 ms per conversion) to stand in for the load;
    the driver's per-point allowance is zeroed so its timeout is the bare 5 ms."""
    model = em.bridge.board_model
    convert = model._convert

    def slow_convert(t_ns: int) -> None:
        time.sleep(0.001)
        convert(t_ns)

    monkeypatch.setattr(model, "_convert", slow_convert)
    monkeypatch.setattr(mcu, "EMULATED_POINT_COST_S", 0.0)
    v = np.linspace(-5, 5, 200)  # >= 200 ms of conversions; 4 tries of 5 ms would give up
    with open_chip(f"serial://{em.url}?heartbeat=0&timeout=0.005&retries=3") as c:
        stats = c.client.stats
        requests = stats.requests
        reference = c.sweep_transfer((2, 2), v, dwell_s=1e-4)
        assert stats.timeouts >= 1 and stats.busy >= 1  # the retry met the running sweep
        assert stats.requests == requests + 1
        assert np.all(np.isfinite(reference)) and reference[-1] > 10 * reference[0]
        assert c.status().state == 0  # idle: nothing left running or queued


def test_one_width_frames_go_as_the_compact_message_and_apply_the_same(chip, em):
    """A scalar width (or equal widths on the pulsed cells) is sent as PULSE_READ_UNIFORM; the
    bridge sees the same pulse as with per-cell widths, and different widths still work."""
    model = em.bridge.board_model
    amps = np.zeros(chip.shape)
    amps[0, 1], amps[2, 3] = -7.5, 5.0
    sent = []
    send_raw = chip.channel.send_raw
    chip.channel.send_raw = lambda data: (sent.append(data), send_raw(data))[1]
    try:
        for uniform, width in ((True, 2e-4), (True, np.where(amps != 0, 2e-4, 9.0)),
                               (False, 2e-4), (True, np.where(amps < 0, 1e-4, 3e-4))):
            chip.uniform_pulse_read = uniform
            before = model.pulse_count
            cur = chip.pulse_and_read(amps, width)
            assert model.pulse_count == before + 1 and np.all(np.isfinite(cur))
            applied = model.pulses[-1]
            np.testing.assert_allclose(applied.amps_v, amps, atol=1e-3)
            want = np.where(amps != 0, np.broadcast_to(width, amps.shape), 0.0)
            # (edges are stamped on the host clock: a loaded machine stretches them a little)
            np.testing.assert_allclose(applied.widths_s, want, rtol=0.05)
    finally:
        chip.channel.send_raw = send_raw
        chip.uniform_pulse_read = True
    kinds = [codec.decode(cobs_decode(w.strip(b"\x00"))).type for w in sent]
    assert kinds == [MsgType.PULSE_READ_UNIFORM, MsgType.PULSE_READ_UNIFORM, MsgType.PULSE_READ,
                     MsgType.PULSE_READ]
    assert len(sent[0]) < len(sent[2]) / 2 + 1


def test_silent_port_is_a_clear_connection_error():
    master, slave = os.openpty()
    try:
        with pytest.raises(ChipConnectionError, match="no neuroflow firmware answers"):
            open_chip(f"serial://{os.ttyname(slave)}?timeout=0.02&retries=1")
    finally:
        os.close(master)
        os.close(slave)


def test_missing_device_is_a_clear_connection_error():
    with pytest.raises(ChipConnectionError, match="cannot open"):
        open_chip("serial:///dev/ttyNONEXISTENT0")


def test_unplugged_board_mid_session():
    with emulation(kind="host", seed=1) as e:
        c = open_chip(f"serial://{e.url}?heartbeat=0&timeout=0.05&retries=2")
        c.read_currents()
        os.killpg(e.pid, signal.SIGKILL)  # the board goes away without a word
        with pytest.raises(ChipConnectionError) as exc:
            for _ in range(3):
                c.pulse_and_read(np.full(c.shape, 1.0), 1e-4)
        assert "board" in str(exc.value)
        with pytest.raises(ChipConnectionError):
            c.close()  # cannot reach SAFE; says so, and still releases the port
        assert c.closed


def test_cli_info_over_the_pty(em):
    res = subprocess.run(
        [sys.executable, "-c", "from neuroflow_hil.cli import main; main()", "info",
         "--chip", f"serial://{em.url}"],
        capture_output=True, text=True, timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert "mcu backend" in res.stdout and "firmware version" in res.stdout
    bad = subprocess.run(
        [sys.executable, "-c", "from neuroflow_hil.cli import main; main()", "info",
         "--chip", "serial:///dev/ttyNONEXISTENT0"],
        capture_output=True, text=True, timeout=60,
    )
    assert bad.returncode == 2
    assert bad.stderr.startswith("error: cannot open") and "Traceback" not in bad.stderr
