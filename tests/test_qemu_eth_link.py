"""The emulated board's fast link: host protocol on QEMU's LAN9118, analog bridge on pipes.

Real QEMU, real sockets, real pipes, the real bridge process: nothing here is mocked.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time

import numpy as np
import pytest
from processes import wait_gone

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.driver.errors import ChipConnectionError, ChipError, ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.firmware.emulate import HELLO_WIRE, emulation
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.codec import MsgType
from neuroflow_hil.protocol.eth_link import QemuEthLink, parse_address
from neuroflow_hil.protocol.framing import DELIMITER, encode_frame


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    return [rng.uniform(0.5, 9.0, (4, 4)) * (1 if k % 2 else -1) for k in range(n)]


def test_eth_link_gives_the_uart_links_currents_and_one_physics_pulse_per_frame() -> None:
    frames = _frames(12)
    got = {}
    for link in ("uart", "eth", "eth-tcp"):
        with emulation("qemu", seed=11, link=link) as em, open_chip(em.url) as chip:
            scheme = {"uart": "socket://", "eth": "qemu-eth:///", "eth-tcp": "qemu-eth://127."}
            assert em.url.startswith(scheme[link])
            got[link] = np.stack([chip.pulse_and_read(a, 1e-4, vds_v=1.0) for a in frames])
            assert em.bridge.board_model.pulse_count == len(frames)
            assert chip.status().frames_applied == len(frames)
            assert em.bridge.errors == []
    # the same firmware, bridge and seed; only the real time between frames differs (the
    # devices' retention runs on the firmware's clock), which moves a reading by < 0.1 %; a
    # lost, doubled or misplaced pulse by far more
    np.testing.assert_allclose(got["eth"], got["uart"], rtol=0.01)
    np.testing.assert_allclose(got["eth-tcp"], got["uart"], rtol=0.01)


def test_eth_link_watchdog_returns_the_bias_to_0v_when_the_host_goes_silent() -> None:
    with emulation("qemu", seed=3, link="eth") as em:
        link = QemuEthLink(parse_address(em.url))
        try:
            link.write(HELLO_WIRE)
            set_vds = codec.encode(MsgType.SET_VDS, 1, codec.set_vds(1000))
            link.write(DELIMITER + encode_frame(set_vds))
            log = em.bridge.board_model.bias_log
            end = time.monotonic() + 30
            while time.monotonic() < end:
                values = [round(v, 3) for _, v in log]
                if 1.0 in values and values[-1] == 0.0:
                    break
                time.sleep(0.02)
        finally:
            link.close()
        values = [v for _, v in log]
        assert values[-2:] == [pytest.approx(1.0, abs=1e-3), 0.0], values
        held = log[-1][0] - log[-2][0]  # on the firmware's clock
        watchdog = load_board("qemu-mps2").limits.watchdog_timeout_s
        assert watchdog * 0.99 <= held < watchdog + 1.0
        assert em.bridge.board_model.switch_word == 0


def test_eth_link_recovers_from_byte_faults_without_losing_or_repeating_a_frame() -> None:
    n = 300
    with emulation("qemu", seed=4, link="eth") as em, \
            open_chip(em.url + "?retries=100&faults=corrupt=0.01,drop=0.002,duplicate=0.002,seed=3") as chip:
        for a in _frames(n):
            chip.pulse_and_read(a, 1e-4)
        stats = chip.client.stats
        assert stats.sends > stats.requests  # faults happened and were retried
        assert chip.status().frames_applied == n
        assert em.bridge.board_model.pulse_count == n


def test_a_dead_bridge_or_emulator_is_a_clear_error_not_a_hang() -> None:
    with emulation("qemu", seed=4, link="eth", bridge_process=True) as em:
        chip = open_chip(em.url + "?timeout=0.2&retries=2&heartbeat=0")
        chip.pulse_and_read(_frames(1)[0], 1e-4)
        os.kill(em.bridge_pid, signal.SIGKILL)
        t0 = time.monotonic()
        with pytest.raises(ChipError):
            for a in _frames(5):
                chip.pulse_and_read(a, 1e-4)
        assert time.monotonic() - t0 < 30
        with contextlib.suppress(ChipError):
            chip.close()
    with emulation("qemu", seed=4, link="eth") as em:
        chip = open_chip(em.url + "?timeout=0.2&retries=1&heartbeat=0")
        os.kill(em.pid, signal.SIGKILL)
        with pytest.raises(ChipConnectionError):
            chip.pulse_and_read(_frames(1)[0], 1e-4)
        with contextlib.suppress(ChipError):
            chip.close()


def test_eth_link_is_for_qemu_only_and_needs_host_and_port() -> None:
    with pytest.raises(ConfigError, match="eth"), emulation("host", link="eth"):
        pass
    with pytest.raises(ConfigError, match="host:port"):
        open_chip("qemu-eth://nowhere")
    with pytest.raises(ChipConnectionError, match="cannot connect"):
        open_chip("qemu-eth:///nonexistent/eth.sock")


def test_pipelined_frames_over_the_eth_link_recover_from_faults_in_order() -> None:
    n = 200
    frames = _frames(n)
    with emulation("qemu", seed=6, link="eth") as em, \
            open_chip(em.url + "?retries=100&heartbeat=0&faults=corrupt=0.005,drop=0.001,seed=9") as chip:
        got = chip.pulse_and_read_many(frames, 1e-4)
        assert got.shape == (n, 4, 4) and np.isfinite(got).all()
        assert chip.status().frames_applied == n
        pulses = em.bridge.board_model.pulses
        assert len(pulses) == n
        # applied once each and in order: every frame's sign alternates like the requests
        signs = [np.sign(p.amps_v[p.amps_v != 0][0]) for p in pulses]
        assert signs == [1 if k % 2 else -1 for k in range(n)]


_CALLER = (
    "import sys, time\n"
    "from neuroflow_hil.firmware.emulate import emulation\n"
    "with emulation('qemu', seed=1, link='eth') as em:\n"
    "    print(em.pid, em.url, flush=True)\n"
    "    time.sleep(600)\n"
)


def test_a_sigkilled_caller_leaves_no_emulator_and_no_socket_folder() -> None:
    import subprocess
    import sys
    from pathlib import Path

    child = subprocess.Popen([sys.executable, "-c", _CALLER], stdout=subprocess.PIPE, text=True)
    try:
        pid_text, url = child.stdout.readline().split()
        folder = Path(parse_address(url)).parent  # type: ignore[arg-type]
        assert folder.is_dir()
        child.kill()  # no finally, no atexit in the caller: the guard cleans up
        child.wait()
        assert wait_gone(int(pid_text), 10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and folder.exists():
            time.sleep(0.05)
        assert not folder.exists()
    finally:
        if child.poll() is None:
            child.kill()

