"""The firmware core: its C unit tests under AddressSanitizer/UBSan, the protocol vectors, a
libFuzzer smoke run, and the host-port firmware speaking the protocol over a real pty with
the simulated chip behind the analog bridge (no mocks: real processes, ptys and sockets).

The protocol bytes here come from `firmware/vectors/generate.py` (the reference written from
PROTOCOL.md), not from the Python driver's codec, so this checks the firmware on its own.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import re
import select
import struct
import subprocess
import sys
import time
import tty
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.firmware.bridge import BridgeServer
from neuroflow_hil.firmware.emulate import emulation

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "firmware"
HOST_FW = FIRMWARE / "build" / "host" / "nf_host"

_spec = importlib.util.spec_from_file_location("nf_vectors", FIRMWARE / "vectors" / "generate.py")
assert _spec and _spec.loader
ref = importlib.util.module_from_spec(_spec)
sys.modules["nf_vectors"] = ref
_spec.loader.exec_module(ref)

T = ref.TYPES
N = 16


def _make(*targets: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", "-C", str(FIRMWARE), *targets], capture_output=True, text=True, timeout=timeout
    )


# ----- C side -------------------------------------------------------------------------------
def test_vectors_and_their_c_tables_are_current() -> None:
    res = subprocess.run(
        [sys.executable, str(FIRMWARE / "vectors" / "generate.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr


def test_core_unit_tests_pass_under_asan_and_ubsan() -> None:
    res = _make("test")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    for exe in (FIRMWARE / "build" / "tests").glob("test_*"):  # really built with both
        libs = subprocess.run(["ldd", str(exe)], capture_output=True, text=True).stdout
        assert "libasan" in libs and "libubsan" in libs, exe
    results = re.findall(r"(\d+) checks, (\d+) failed", out)
    assert len(results) >= 6, out[-2000:]  # codec, dispatch, duty, faults, retry, watchdog
    assert all(int(failed) == 0 and int(checks) > 0 for checks, failed in results)


def test_sanitizers_catch_a_core_overflow(tmp_path: Path) -> None:
    """The unit-test flags really trap memory errors (a deliberately broken caller)."""
    src = tmp_path / "overflow.c"
    src.write_text(
        '#include "nf_cobs.h"\n'
        "int main(void) { unsigned char in[8] = {1,2,3,4,5,6,7,8}; unsigned char out[4];\n"
        "  return (int)nf_cobs_encode(in, 8, out, 64); }\n"
    )
    exe = tmp_path / "overflow"
    subprocess.run(
        [
            "cc",
            "-std=c11",
            "-g",
            "-fsanitize=address,undefined",
            f"-I{FIRMWARE}/core/include",
            str(src),
            str(FIRMWARE / "core" / "src" / "nf_cobs.c"),
            "-o",
            str(exe),
        ],
        check=True,
    )
    res = subprocess.run([str(exe)], capture_output=True, text=True)
    assert res.returncode != 0
    assert "stack-buffer-overflow" in res.stderr


def test_fuzzer_smoke_run_finds_nothing() -> None:
    res = _make("fuzz-smoke")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    runs = re.search(r"stat::number_of_executed_units: (\d+)", out)
    assert runs and int(runs.group(1)) > 10_000, out[-2000:]
    assert "invariant violated" not in out and "ERROR:" not in out


# ----- host port over a pty -----------------------------------------------------------------
class Link:
    """Stop-and-wait protocol client on a pyserial port (flush byte before each request)."""

    def __init__(self, port: serial.SerialBase) -> None:
        self.port = port
        self.buf = b""

    def send_raw(self, data: bytes) -> None:
        self.port.write(data)

    def send(self, type_: int, seq: int, payload: bytes = b"") -> bytes:
        wire = b"\x00" + ref.wire(ref.frame(type_, seq, payload))
        self.port.write(wire)
        return wire

    def reply(self, timeout: float = 5.0) -> tuple[int, int, bytes, bytes]:
        """(type, seq, payload, wire bytes) of the next frame the firmware sends."""
        end = time.monotonic() + timeout
        while b"\x00" not in self.buf:
            if time.monotonic() > end:
                raise TimeoutError("no reply from the firmware")
            self.buf += self.port.read(max(1, self.port.in_waiting))
        raw, self.buf = self.buf.split(b"\x00", 1)
        dec = ref.cobs_decode(raw)
        assert struct.unpack_from("<I", dec, len(dec) - 4)[0] == zlib.crc32(dec[:-4])
        return dec[1], struct.unpack_from("<H", dec, 2)[0], dec[6:-4], raw + b"\x00"

    def call(self, type_: int, seq: int, payload: bytes = b"") -> tuple[int, bytes]:
        self.send(type_, seq, payload)
        t, s, p, _ = self.reply()
        assert s == seq
        return t, p


def eventually(predicate, timeout: float = 10.0) -> bool:
    """The bridge serves the firmware on its own thread: wait until it has caught up."""
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def pulse_read(amps_mv: list[int], widths_us: list[int], vds: int = 1000) -> bytes:
    return struct.pack("<hh", vds, 0) + ref.pulse_frame(amps_mv, widths_us)


def currents(payload: bytes) -> tuple[int, list[float]]:
    frames = struct.unpack_from("<I", payload)[0]
    return frames, list(struct.unpack_from(f"<{N}f", payload, 4))


@pytest.fixture(scope="module")
def host_fw():
    """The host-port firmware (stdin/stdout on a pty, the launcher's way) with its bridge."""
    with emulation(kind="host", seed=3) as em:
        port = serial.serial_for_url(em.url, timeout=0.05)
        try:
            yield em, Link(port)
        finally:
            port.close()


def test_hello_and_info_state_the_board_file(host_fw) -> None:
    em, link = host_fw
    t, p = link.call(T["HELLO"], 1)
    assert t == T["HELLO"] | 0x80
    version, rows, cols, caps, max_payload, window = struct.unpack_from("<BBBBHB", p)
    fw_len = p[12]
    board = p[14 + fw_len : 14 + fw_len + p[13 + fw_len]].decode()
    # capabilities VIRTUAL_TIME | PIPELINE, and the pipelining window (protocol revision e)
    assert (version, rows, cols, caps, max_payload, window) == (1, 4, 4, 3, 1024, 8)
    lim = load_board(board).limits
    t, p = link.call(T["INFO"], 2)
    vgs, read_vgs, vds_min, vds_max, wmin, wmax, compliance, duty, wd = struct.unpack_from("<HHhhIIfII", p)
    assert vgs == round(lim.vgs_max_abs_v * 1e3) and read_vgs == round(lim.read_vgs_max_abs_v * 1e3)
    assert (vds_min, vds_max) == (round(lim.vds_min_v * 1e3), round(lim.vds_max_v * 1e3))
    assert (wmin, wmax) == (round(lim.pulse_width_min_s * 1e6), round(lim.pulse_width_max_s * 1e6))
    assert compliance == pytest.approx(lim.compliance_a, rel=1e-6)
    assert duty == round(lim.duty_cycle_max * 1e6) and wd == round(lim.watchdog_timeout_s * 1e3)


def test_pulses_move_the_simulated_chip(host_fw) -> None:
    em, link = host_fw
    link.call(T["HELLO"], 10)
    _, p = link.call(T["PULSE_READ"], 11, pulse_read([0] * N, [0] * N))
    _, before = currents(p)
    _, p = link.call(T["PULSE_READ"], 12, pulse_read([-7500] * N, [1000] * N))
    _, after_neg = currents(p)
    assert all(a > b for a, b in zip(after_neg, before, strict=True))  # potentiation
    _, p = link.call(T["PULSE_READ"], 13, pulse_read([7500] * N, [1000] * N))
    _, after_pos = currents(p)
    assert all(a < b for a, b in zip(after_pos, after_neg, strict=True))  # depression
    assert min(after_pos) > 1e-12 and max(after_neg) < 1e-3


def test_retried_pulse_frame_is_answered_again_never_applied_twice(host_fw) -> None:
    em, link = host_fw
    model = em.bridge.board_model
    link.call(T["HELLO"], 20)
    frame = pulse_read([-5000] * N, [200] * N)
    link.send(T["PULSE_READ"], 21, frame)
    _, _, first, first_wire = link.reply()
    pulses = model.pulse_count
    for _ in range(3):  # the host lost the reply and retries the identical frame
        link.send(T["PULSE_READ"], 21, frame)
        _, seq, again, again_wire = link.reply()
        assert seq == 21 and again_wire == first_wire
    assert model.pulse_count == pulses
    _, p = link.call(T["PULSE_READ"], 22, frame)  # a new seq is a new frame
    assert currents(p)[0] == currents(first)[0] + 1
    assert model.pulse_count == pulses + 1
    t, p = link.call(T["STATUS"], 23)
    assert struct.unpack_from("<I", p, 24)[0] >= 3  # retries_served


def test_garbage_on_the_line_costs_one_frame(host_fw) -> None:
    em, link = host_fw
    link.send_raw(bytes([0x55, 0xAA, 0x13, 0x00]))  # noise ending in a delimiter
    t, seq, p, _ = link.reply()
    assert t == 0xFF and seq == 0xFFFF and p[0] in (ref.ERRORS["FRAMING"], ref.ERRORS["BAD_CRC"])
    wire = ref.wire(ref.frame(T["HEARTBEAT"], 31, b""))
    link.send_raw(b"\x37\x42" + wire)  # garbage glued to the front of a frame: it is lost
    link.reply()
    t, p = link.call(T["HEARTBEAT"], 32)  # and the next one is fine
    assert t == T["HEARTBEAT"] | 0x80


def test_out_of_limit_frame_refused_and_nothing_applied(host_fw) -> None:
    em, link = host_fw
    model = em.bridge.board_model
    pulses, peak = model.pulse_count, model.max_abs_gate_v
    amps = [0] * N
    amps[7] = 15001
    t, p = link.call(T["PULSE"], 40, ref.pulse_frame(amps, [100] * N))
    code, req, field, _, index, value = struct.unpack("<BBBBHi", p)
    assert (t, code, req, field, index, value) == (0xFF, ref.ERRORS["LIMIT"], T["PULSE"], 1, 7, 15001)
    assert model.pulse_count == pulses and model.max_abs_gate_v == peak


def test_watchdog_returns_drain_to_zero_when_the_host_is_silent(host_fw) -> None:
    em, link = host_fw
    model = em.bridge.board_model
    t, p = link.call(T["STATUS"], 50)
    trips = struct.unpack_from("<I", p, 12)[0]
    link.call(T["SET_VDS"], 51, struct.pack("<h", 1500))
    # a read needs an ADC answer from the bridge, so the bias write before it has landed
    link.call(T["READ"], 52, struct.pack("<hh", 1500, 0))
    assert model.bias_dac.volts(load_board("qemu-mps2").raw["bias_dac"]["channel"]) == pytest.approx(
        1.5, abs=1e-3
    )
    time.sleep(3 * 0.5)  # three watchdog timeouts of silence
    t, p = link.call(T["STATUS"], 53)
    assert struct.unpack_from("<I", p, 12)[0] == trips + 1
    assert struct.unpack_from("<h", p, 28)[0] == 0
    assert eventually(lambda: abs(model.bias_dac.volts(0)) < 1e-3 and model.switch_word == 0)


@contextlib.contextmanager
def _bridge_and_fw(args: list[str], **popen) -> Iterator[tuple[BridgeServer, subprocess.Popen]]:
    assert _make("host").returncode == 0
    with BridgeServer(load_board("qemu-mps2"), seed=1) as bridge:
        proc = subprocess.Popen([str(HOST_FW), "--bridge", str(bridge.port), *args], **popen)
        try:
            yield bridge, proc
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)


def test_own_pty_mode_prints_its_path_and_serves_it() -> None:
    with _bridge_and_fw(["--pty"], stdout=subprocess.PIPE, text=True) as (bridge, proc):
        r, _, _ = select.select([proc.stdout], [], [], 30)
        assert r, "no pty line"
        line = proc.stdout.readline().split()
        assert line[0] == "pty" and os.path.exists(line[1])
        with serial.serial_for_url(line[1], timeout=0.05) as port:
            link = Link(port)
            t, _ = link.call(T["HELLO"], 1)
            assert t == T["HELLO"] | 0x80
            _, p = link.call(T["PULSE_READ"], 2, pulse_read([-7500] * N, [100] * N))
            assert currents(p)[0] == 1
        with serial.serial_for_url(line[1], timeout=0.05) as port:  # a second client later
            t, _ = Link(port).call(T["HELLO"], 3)
            assert t == T["HELLO"] | 0x80
        proc.terminate()
        assert proc.wait(timeout=10) == 0
        assert eventually(lambda: bridge.board_model.switch_word == 0)


def test_a_host_that_stops_reading_does_not_stall_the_watchdog() -> None:
    """Like a UART, the link drops replies nobody reads instead of holding the firmware up."""
    with _bridge_and_fw(["--pty"], stdout=subprocess.PIPE, text=True) as (bridge, proc):
        r, _, _ = select.select([proc.stdout], [], [], 30)
        assert r, "no pty line"
        path = proc.stdout.readline().split()[1]
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        read_cmd = b"\x00" + ref.wire(ref.frame(T["READ"], 1, struct.pack("<hh", 1500, 0)))
        os.write(fd, read_cmd)
        assert eventually(lambda: abs(bridge.board_model.bias_dac.volts(0) - 1.5) < 1e-3)
        junk = b"\x01\x00" * 4096  # each is a frame too short to parse: one error reply each
        end = time.monotonic() + 5
        sent = 0
        while time.monotonic() < end and sent < 400_000:  # ~4 MB of replies nobody reads
            try:
                sent += os.write(fd, junk)
            except BlockingIOError:
                time.sleep(0.001)
        assert sent > 100_000
        # silent now (and still not reading): the watchdog must drop the drain bias
        assert eventually(lambda: abs(bridge.board_model.bias_dac.volts(0)) < 1e-3, timeout=20)
        assert proc.poll() is None
        os.close(fd)


def test_stdin_eof_ends_the_firmware_in_the_safe_state() -> None:
    with _bridge_and_fw([], stdin=subprocess.PIPE, stdout=subprocess.PIPE) as (bridge, proc):
        assert proc.stdin and proc.stdout
        proc.stdin.write(b"\x00" + ref.wire(ref.frame(T["READ"], 1, struct.pack("<hh", 1000, 0))))
        proc.stdin.flush()
        assert proc.stdout.read(1)  # the reply: the bridge has applied the 1 V drain bias
        assert bridge.board_model.bias_dac.volts(0) == pytest.approx(1.0, abs=1e-3)
        proc.stdin.close()
        assert proc.wait(timeout=10) == 0
        assert eventually(lambda: abs(bridge.board_model.bias_dac.volts(0)) < 1e-3)


def test_missing_bridge_is_one_clear_error_line() -> None:
    assert _make("host").returncode == 0
    res = subprocess.run([str(HOST_FW)], capture_output=True, text=True, env={"PATH": "/usr/bin"})
    assert res.returncode == 2
    assert res.stderr.startswith("error: no analog bridge")
    res = subprocess.run([str(HOST_FW), "--bridge", "1"], capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.startswith("error: cannot reach the analog bridge")
