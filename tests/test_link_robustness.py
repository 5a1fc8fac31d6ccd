"""The firmware-in-the-loop link under trouble: a byte lost or held up on the analog bridge's
stream (the emulated board's UART1 / TCP socket) and a long run on a loaded machine.

A real TCP relay sits between the firmware and the analog bridge and drops or delays bytes
of the bridge's answers; the firmware must find its place in the stream again and never hand
the host a current it did not measure. Runs the firmware under QEMU and the host port."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from neuroflow_hil import open_chip
from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.firmware.bridge import BridgeServer
from neuroflow_hil.firmware.emulate import _host, _qemu, emulation

BOARD = "qemu-mps2"


class Relay:
    """TCP relay firmware <-> bridge; `drop(k)` loses the k-th next byte of the bridge's
    answers, `stall(s)` holds the next answer bytes back for s seconds."""

    def __init__(self, bridge: BridgeServer) -> None:
        self.bridge = bridge
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._drop_at: int | None = None
        self._stall_s = 0.0
        self.dropped = 0
        self._socks: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    @property
    def errors(self) -> list[str]:  # what the launcher shows when the firmware does not start
        return self.bridge.errors

    def drop(self, k: int) -> None:
        with self._lock:
            self._drop_at = k

    def stall(self, seconds: float) -> None:
        with self._lock:
            self._stall_s = seconds

    def _serve(self) -> None:
        with contextlib.suppress(OSError):
            fw, _ = self._listener.accept()
            up = socket.create_connection(("127.0.0.1", self.bridge.port))
            for s in (fw, up):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._socks += [fw, up]
            threading.Thread(target=self._pump, args=(fw, up, False), daemon=True).start()
            self._pump(up, fw, True)

    def _pump(self, src: socket.socket, dst: socket.socket, answers: bool) -> None:
        with contextlib.suppress(OSError):
            while data := src.recv(65536):
                if answers:
                    data = self._meddle(data)
                dst.sendall(data)

    def _meddle(self, data: bytes) -> bytes:
        with self._lock:
            stall, self._stall_s = self._stall_s, 0.0
            if self._drop_at is not None:
                if self._drop_at < len(data):
                    k = self._drop_at
                    data = data[:k] + data[k + 1 :]
                    self._drop_at = None
                    self.dropped += 1
                else:
                    self._drop_at -= len(data)
        if stall:
            time.sleep(stall)
        return data

    def close(self) -> None:
        for s in (self._listener, *self._socks):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()


@contextlib.contextmanager
def relayed_board(kind: str) -> Iterator[tuple[str, BridgeServer, Relay]]:
    with BridgeServer(load_board(BOARD), seed=3) as bridge:
        bridge.conversions = Conversions(bridge)  # type: ignore[attr-defined]
        relay = Relay(bridge)
        try:
            runner = (_qemu(relay, "cortex-m3", 30.0, False, BOARD) if kind == "qemu"
                      else _host(relay, 30.0, BOARD))
            with runner as (url, _pid):
                yield (url if "://" in url else f"serial://{url}"), bridge, relay
        finally:
            relay.close()


class Conversions:
    """Keeps the currents of every ADC conversion of the bridge (the real one still runs)."""

    def __init__(self, bridge: BridgeServer) -> None:
        self.model = model = bridge.board_model
        self.history: list[np.ndarray] = []
        convert = model._convert

        def recorded(t_ns: int) -> None:
            convert(t_ns)
            self.history.append(model.currents())

        model._convert = recorded

    def cells(self, shape: tuple[int, int], k: int = -1) -> np.ndarray:
        """The currents of conversion k (the last by default) on the chip's grid."""
        out = np.full(shape, np.nan)
        out[self.model._cell_rows, self.model._cell_cols] = self.history[k]
        return out


def assert_reads_what_was_measured(got: np.ndarray, bridge: BridgeServer) -> None:
    want = bridge.conversions.cells(got.shape)
    # the firmware's autoranged 16-bit readout of the same currents
    assert np.allclose(got, want, rtol=2e-3, atol=2e-12), (got, want)


@pytest.mark.parametrize("kind", ["qemu", "host"])
def test_lost_or_late_bridge_bytes_cost_a_resync_never_a_hang_or_a_wrong_current(kind):
    rng = np.random.default_rng(5)
    with relayed_board(kind) as (url, bridge, relay), open_chip(url + "?heartbeat=0") as chip:
        amps = [rng.uniform(0.5, 2.0, chip.shape) * s for s in (1, -1) * 4]
        assert_reads_what_was_measured(chip.pulse_and_read(amps[0], 1e-5), bridge)
        # a conversion's answers are [tag, len, BUSY, ADC0 x 16] [tag, len, ADC1 x 16]: header
        # bytes, BUSY, inside the first ADC's data, the second header, the very last byte of a
        # batch (the firmware then waits for a byte that never comes: its bridge timeout)
        offsets = [0, 1, 2, 3, 9, 20, 36]
        for k, off in enumerate(offsets):
            relay.drop(off)
            got = chip.pulse_and_read(amps[k & 7], 1e-5)
            assert relay.dropped == k + 1
            assert_reads_what_was_measured(got, bridge)
        relay.stall(0.8)  # longer than the firmware's wait for an answer
        assert_reads_what_was_measured(chip.pulse_and_read(amps[1], 1e-5), bridge)
        assert bridge.resyncs == len(offsets) + 1
        v = np.linspace(-5, 5, 42)
        relay.drop(5)  # in the middle of a sweep: the point is read again
        first = len(bridge.conversions.history)
        sweep = chip.sweep_transfer((1, 2), v, dwell_s=1e-4)
        assert bridge.resyncs == len(offsets) + 2
        # every point is what one of the sweep's conversions measured, in order (the point
        # whose reply was lost was converted again)
        measured = [bridge.conversions.cells(chip.shape, k)[1, 2]
                    for k in range(first, len(bridge.conversions.history))]
        assert len(measured) > len(v)
        it = iter(measured)
        assert all(any(np.isclose(p, m, rtol=2e-3, atol=2e-12) for m in it) for p in sweep), (
            sweep, measured)
        assert chip.status().frames_applied == chip.frames_applied
        assert not bridge.errors


BURN = "import time\nt = time.time() + 60\nwhile time.time() < t: pass\n"


@pytest.fixture()
def loaded_machine() -> Iterator[None]:
    """Both cores busy with other work, as on a shared CI runner."""
    burners = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(2)]
    try:
        yield
    finally:
        for p in burners:
            p.kill()
            p.wait()


def test_long_run_under_load_completes(loaded_machine):
    """A long stream of pulse-and-read frames and sweeps to the firmware under QEMU while the
    machine is loaded: stalls of the emulator must be waited out, not called a dead board."""
    rng = np.random.default_rng(1)
    with emulation(kind="qemu", seed=2) as em, open_chip(em.url + "?heartbeat=0") as chip:
        amps = [rng.uniform(0.5, 2.0, chip.shape) * s for s in (1, -1) * 4]
        start = chip.frames_applied
        frames = 1000
        for k in range(frames):
            chip.pulse_and_read(amps[k & 7], 1e-5)
            if k % 400 == 399:
                cur = chip.sweep_transfer((k % 4, 3), np.linspace(-5, 5, 42), dwell_s=1e-4)
                assert np.all(np.isfinite(cur))
        assert chip.frames_applied - start == frames
        assert chip.status().frames_applied == chip.frames_applied
        assert em.bridge.board_model.pulse_count >= frames
