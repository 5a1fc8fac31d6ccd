"""Board files, the generated board header, the ARM ports, the analog bridge and the launcher.

Everything here is real: gcc and arm-none-eabi-gcc compile, QEMU runs the firmware and the
core tests (semihosting), the analog bridge is a TCP server, the launcher's processes are
real processes that a test kills with SIGKILL.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from bridge_client import BridgeClient, dac_word
from processes import alive, wait_gone

from neuroflow_hil.driver.boards import load_board, parse_board
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.firmware import boardgen
from neuroflow_hil.firmware.bridge import BridgeServer
from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.physics.fgt import FloatingGateArray

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parent.parent
FW = REPO / "firmware"
BOARDS = ("neuroflow-r1", "qemu-mps2")
VECTORS = {v["name"]: v for v in json.loads((FW / "vectors" / "frames.json").read_text())["vectors"]}


def _raw(name: str) -> dict:
    return tomllib.loads((REPO / "boards" / f"{name}.toml").read_text())


# ----- board files ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", BOARDS)
def test_board_files_parse_with_their_hardware(name: str) -> None:
    board = load_board(name)
    raw = _raw(name)
    hw = board.hardware
    assert hw is not None
    assert (board.rows, board.cols) == (4, 4)
    assert [list(r) for r in hw.channel_map] == raw["channels"]["map"]
    assert hw.tia.gains_v_per_a == tuple(raw["tia"]["gains_v_per_a"])
    assert hw.gate_dac.span_min_v == -15.0 and hw.gate_dac.span_max_v == 15.0
    assert (hw.usb_vid, hw.usb_pid) == (raw["usb"]["vid"], raw["usb"]["pid"])
    assert hw.mcu.port in {p.name for p in (FW / "ports").iterdir()}


def test_sim_board_has_no_hardware_tables() -> None:
    assert load_board("sim").hardware is None


def _mutate(data: dict, path: str, value: object) -> dict:
    table, key = path.split(".")
    data = json.loads(json.dumps(data))
    if value is None:
        del data[table][key]
    else:
        data[table][key] = value
    return data


BAD_FIELDS = [
    ("dac.span_max_v", 12.0, "dac.span_max_v"),  # not an LTC2688 span
    ("dac.span_min_v", -10.0, "dac.span_max_v"),  # +-10 V cannot reach the 15 V limit
    ("channels.map", [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 14]], "channels.map"),
    ("channels.map", [[0, 1, 2, 3]], "channels.map"),
    ("tia.gains_v_per_a", [1e6, 1e4], "tia.gains_v_per_a"),
    ("tia.settle_s", [1e-6], "tia.settle_s"),
    ("adc.range_v", 7.0, "adc.range_v"),
    ("adc.devices", 1, "adc.devices"),
    ("usb.vid", None, "usb.vid"),
    ("usb.pid", 0x10000, "usb.pid"),
    ("mcu.core", "z80", "mcu.core"),
    ("timeouts.watchdog_s", 2.0, "timeouts.watchdog_s"),
    ("switch.devices", 1, "switch.devices"),
    ("limits.vgs_max_abs_v", "high", "vgs_max_abs_v"),
]


@pytest.mark.parametrize(("path", "value", "named"), BAD_FIELDS)
def test_bad_board_file_names_the_field(path: str, value: object, named: str) -> None:
    data = _mutate(_raw("neuroflow-r1"), path, value)
    with pytest.raises(ConfigError, match=re.escape(named)):
        parse_board(data, Path("bad.toml"))


def test_bad_board_file_is_one_error_line_in_the_cli(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(_mutate(_raw("neuroflow-r1"), "adc.range_v", 7.0)))
    res = subprocess.run(
        [sys.executable, "-m", "neuroflow_hil.cli", "firmware", "header", str(bad)],
        capture_output=True, text=True,
    )
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "adc.range_v" in res.stderr
    assert "Traceback" not in res.stderr


# ----- generated header ----------------------------------------------------------------------
_PRINTER = r"""
#include <stdio.h>
#include "board.h"
static const double gains[] = NF_TIA_GAINS_V_PER_A;
static const int map[] = NF_CHANNEL_OF_CELL;
int main(void) {
    printf("{\"name\": \"%s\", \"rows\": %d, \"cols\": %d, \"channels\": %d,", NF_BOARD_NAME,
           NF_BOARD_ROWS, NF_BOARD_COLS, NF_BOARD_CHANNELS);
    printf("\"vgs_max_abs_v\": %.17g, \"vgs_max_abs_mv\": %d,", NF_LIMIT_VGS_MAX_ABS_V,
           NF_LIMIT_VGS_MAX_ABS_MV);
    printf("\"pulse_width_min_ns\": %llu, \"pulse_width_max_ns\": %llu,",
           NF_LIMIT_PULSE_WIDTH_MIN_NS, NF_LIMIT_PULSE_WIDTH_MAX_NS);
    printf("\"vds_min_mv\": %d, \"vds_max_mv\": %d, \"compliance_a\": %.17g,",
           NF_LIMIT_VDS_MIN_MV, NF_LIMIT_VDS_MAX_MV, NF_LIMIT_COMPLIANCE_A);
    printf("\"duty_ppm\": %u, \"watchdog_ms\": %u, \"read_vgs_max_abs_mv\": %d,",
           NF_LIMIT_DUTY_CYCLE_MAX_PPM, NF_LIMIT_WATCHDOG_TIMEOUT_MS, NF_LIMIT_READ_VGS_MAX_ABS_MV);
    printf("\"dac_min_mv\": %d, \"dac_max_mv\": %d, \"dac_span_code\": %d,", NF_DAC_SPAN_MIN_MV,
           NF_DAC_SPAN_MAX_MV, NF_DAC_SPAN_CODE);
    printf("\"adc_range_v\": %.17g, \"adc_bits\": %d, \"usb\": [%u, %u],", NF_ADC_RANGE_V,
           NF_ADC_BITS, NF_BOARD_USB_VID, NF_BOARD_USB_PID);
    printf("\"gains\": [");
    for (int i = 0; i < NF_TIA_GAIN_COUNT; i++) printf("%s%.17g", i ? ", " : "", gains[i]);
    printf("], \"map\": [");
    for (int i = 0; i < NF_BOARD_ROWS * NF_BOARD_COLS; i++) printf("%s%d", i ? ", " : "", map[i]);
    printf("]}\n");
    return 0;
}
"""


@pytest.mark.parametrize("name", BOARDS)
def test_generated_header_compiles_and_equals_the_board_file(name: str, tmp_path: Path) -> None:
    boardgen.write_header(name, tmp_path / "board.h")
    (tmp_path / "main.c").write_text(_PRINTER)
    exe = tmp_path / "printer"
    subprocess.run(
        ["gcc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-I", str(tmp_path),
         str(tmp_path / "main.c"), "-o", str(exe)],
        check=True,
    )
    got = json.loads(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)
    raw = _raw(name)
    lim = raw["limits"]
    assert got["name"] == raw["board"]["name"]
    assert (got["rows"], got["cols"], got["channels"]) == (4, 4, raw["channels"]["count"])
    assert got["vgs_max_abs_v"] == lim["vgs_max_abs_v"]
    assert got["vgs_max_abs_mv"] == round(lim["vgs_max_abs_v"] * 1000)
    assert got["read_vgs_max_abs_mv"] == round(lim["read_vgs_max_abs_v"] * 1000)
    assert got["pulse_width_min_ns"] == round(lim["pulse_width_min_s"] * 1e9)
    assert got["pulse_width_max_ns"] == round(lim["pulse_width_max_s"] * 1e9)
    assert (got["vds_min_mv"], got["vds_max_mv"]) == (
        round(lim["vds_min_v"] * 1000), round(lim["vds_max_v"] * 1000))
    assert got["compliance_a"] == lim["compliance_a"]
    assert got["duty_ppm"] == round(lim["duty_cycle_max"] * 1e6)
    assert got["watchdog_ms"] == round(lim["watchdog_timeout_s"] * 1000)
    assert (got["dac_min_mv"], got["dac_max_mv"]) == (
        round(raw["dac"]["span_min_v"] * 1000), round(raw["dac"]["span_max_v"] * 1000))
    assert got["dac_span_code"] == 4  # LTC2688 SoftSpan +-15 V
    assert got["adc_range_v"] == raw["adc"]["range_v"] and got["adc_bits"] == raw["adc"]["bits"]
    assert got["usb"] == [raw["usb"]["vid"], raw["usb"]["pid"]]
    assert got["gains"] == raw["tia"]["gains_v_per_a"]
    assert got["map"] == [ch for row in raw["channels"]["map"] for ch in row]


def test_header_generation_is_stable(tmp_path: Path) -> None:
    out = boardgen.write_header("neuroflow-r1", tmp_path / "board.h")
    before = out.stat().st_mtime_ns
    boardgen.write_header("neuroflow-r1", out)
    assert out.stat().st_mtime_ns == before  # unchanged text: make does not rebuild


# ----- ARM builds ----------------------------------------------------------------------------
def _size(elf: Path) -> dict[str, int]:
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    text, data, bss = (int(x) for x in out[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


@pytest.mark.parametrize(
    ("port", "args", "elf", "flash", "ram"),
    [
        ("qemu-mps2", ["CPU=cortex-m3"], "qemu-mps2-cortex-m3/firmware.elf", 4 << 20, 4 << 20),
        ("qemu-mps2", ["CPU=cortex-m4"], "qemu-mps2-cortex-m4/firmware.elf", 4 << 20, 4 << 20),
        ("stm32g4", [], "stm32g4/firmware.elf", 512 << 10, 96 << 10),
    ],
)
def test_arm_port_builds_and_fits(port: str, args: list[str], elf: str, flash: int, ram: int) -> None:
    res = subprocess.run(["make", "-C", str(FW / "ports" / port), *args], capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    size = _size(FW / "build" / elf)
    print(f"{port} {args}: {size}")
    assert 2000 < size["text"] + size["data"] <= flash
    assert size["data"] + size["bss"] + 8192 <= ram
    nm = subprocess.run(["arm-none-eabi-nm", str(FW / "build" / elf)], capture_output=True,
                        text=True, check=True).stdout
    # the datasheet drivers and the core are linked in, not stubbed out
    for sym in ("nf_ltc2688_write", "nf_adg1414_set", "nf_ad7606_sample", "nf_core_rx"):
        assert sym in nm


def test_cli_builds_the_board_image_and_reports_its_size(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "neuroflow_hil.cli", "firmware", "build", "--port", "stm32g4"],
        capture_output=True, text=True,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert re.search(r"text\s+data\s+bss", res.stdout)  # arm-none-eabi-size's report
    assert "stm32g4/firmware.elf" in res.stdout
    out = tmp_path / "board.h"
    res = subprocess.run(
        [sys.executable, "-m", "neuroflow_hil.cli", "firmware", "header", "neuroflow-r1",
         "-o", str(out)],
        capture_output=True, text=True, check=True,
    )
    assert out.read_text() == boardgen.render_header(load_board("neuroflow-r1"))


# ----- shared analog drivers ------------------------------------------------------------------
@pytest.mark.parametrize("name", BOARDS)
def test_analog_drivers_under_sanitizers(name: str, tmp_path: Path) -> None:
    """Datasheet words, BUSY handling, and the board layer's own limit refusal (host build)."""
    boardgen.write_header(name, tmp_path / "board.h")
    common = FW / "ports" / "common"
    exe = tmp_path / "test_drivers"
    subprocess.run(
        ["gcc", "-std=c11", "-O1", "-g", "-Wall", "-Wextra", "-Werror",
         "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
         "-I", str(tmp_path), "-I", str(common), "-I", str(FW / "core" / "include"),
         str(common / "tests" / "test_drivers.c"),
         *(str(common / f) for f in ("ltc2688.c", "adg1414.c", "ad7606.c", "analog_board.c")),
         "-o", str(exe)],
        check=True,
    )
    res = subprocess.run([str(exe)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    checks, failed = map(int, re.search(r"(\d+) checks, (\d+) failed", res.stdout).groups())
    assert checks > 30 and failed == 0


# ----- core tests on the emulated Cortex-M ---------------------------------------------------
def test_semihosting_returns_the_exit_code(tmp_path: Path) -> None:
    """The runner's verdict is trustworthy: a program returning 3 makes QEMU exit with 3."""
    (tmp_path / "three.c").write_text('#include <stdio.h>\nint main(void){puts("x");return 3;}\n')
    port = FW / "ports" / "qemu-mps2"
    elf = tmp_path / "three.elf"
    subprocess.run(
        ["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-DNF_SEMIHOSTING", "-nostartfiles",
         "-T", str(port / "mps2.ld"), "--specs=nano.specs", "--specs=rdimon.specs",
         str(port / "startup.c"), str(tmp_path / "three.c"), "-o", str(elf)],
        check=True,
    )
    res = subprocess.run(
        ["qemu-system-arm", "-M", "mps2-an385", "-semihosting-config", "enable=on,target=native",
         "-nographic", "-monitor", "none", "-serial", "none", "-kernel", str(elf)],
        capture_output=True, text=True, timeout=60,
    )
    assert res.returncode == 3 and res.stdout.strip() == "x"


@pytest.mark.parametrize("cpu", ["cortex-m3", "cortex-m4"])
def test_core_unit_tests_pass_on_emulated_cortex_m(cpu: str) -> None:
    """`neuroflow-hil firmware test --target qemu`: every core test image under semihosting."""
    res = subprocess.run(
        [sys.executable, "-m", "neuroflow_hil.cli", "firmware", "test", "--target", "qemu",
         "--cpu", cpu],
        capture_output=True, text=True, timeout=600,
    )
    print(res.stdout[-3000:])
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    runs = re.findall(r"(\d+) checks, (\d+) failed", res.stdout)
    images = re.findall(r"== (test_\w+)\.elf on (mps2-an38[56])", res.stdout)
    tests = sorted([p.stem for p in (FW / "core" / "tests").glob("test_*.c")] + ["test_drivers"])
    assert sorted(name for name, _ in images) == tests  # every test image ran ...
    assert {m for _, m in images} == {"mps2-an385" if cpu == "cortex-m3" else "mps2-an386"}
    assert len(runs) == len(tests) and all(int(f) == 0 and int(c) > 0 for c, f in runs)


# ----- analog bridge -------------------------------------------------------------------------
class _Firmware(BridgeClient):
    """Speaks BRIDGE.md like the C client does, so the bridge can be checked on its own."""

    def hello(self, op: int = 0) -> bytes:
        self.send(op, 0, b"NFAB\x05\x00")  # op 6: SYNC
        return self.reply()

    def spans(self) -> None:
        """SoftSpan +-15 V on the gate DAC, +-10 V on the bias DAC (power-on is 0..5 V)."""
        for ch in range(16):
            self.send(1, 0, bytes([0x10 + ch, 0, 4]))
        self.send(1, 1, bytes([0x10, 0, 3]))

    def dac(self, dev: int, ch: int, volts: float, lo: float, hi: float) -> None:
        self.send(1, dev, dac_word(ch, volts, lo, hi))

    def convert(self) -> list[int]:
        self.send(3, 0, b"\x01")
        self.send(3, 0, b"\x00")
        codes = []
        for dev in (4, 5):
            self.send(2, dev, bytes(16))
            codes += struct.unpack(">8h", self.reply())
        return codes


def test_bridge_answers_datasheet_words_with_the_sim_physics() -> None:
    board = load_board("neuroflow-r1")  # serpentine channel map: cell != channel
    with BridgeServer(board, seed=5) as bridge:
        fw = _Firmware(bridge.port)
        assert fw.hello() == b"NFAB\x05\x00\x10"
        fw.spans()
        for ch in range(16):
            fw.dac(0, ch, -7.5 if ch == 4 else 0.0, -15.0, 15.0)
        fw.dac(1, 0, 1.0, -10.0, 10.0)
        fw.send(1, 2, b"\x00\x10", dt_ns=1000)  # close channel 4's switch
        fw.send(1, 2, b"\x00\x00", dt_ns=100_000)  # open it 100 us later
        fw.send(1, 3, (0x55555555).to_bytes(4, "big"))  # TIA gain index 1 everywhere
        codes = fw.convert()
        # readback of a DAC code clocks out in the next frame, as on the LTC2688
        fw.send(2, 0, bytes([0x80 | 0x04, 0, 0]))
        fw.reply()
        fw.send(2, 0, bytes([0xFF, 0, 0]))
        readback = fw.reply()
        fw.sock.close()
        model = bridge.board_model
        assert model.pulse_count == 1
        applied = model.pulses[-1]
        cell = board.hardware.cell_of_channel()[4]  # channel 4 is cell (1, 3)
        assert cell == (1, 3)
        assert applied.amps_v[cell] == pytest.approx(-7.5, abs=1e-3)
        assert applied.widths_s[cell] == pytest.approx(100e-6)
        assert np.count_nonzero(applied.amps_v) == 1
        assert readback[1:] == round((-7.5 + 15) / 30 * 65536).to_bytes(2, "big")

    # the same pulse on a FloatingGateArray with the same seed gives the same state
    ref = FloatingGateArray(load_calibration(None), 4, 4, seed=5)
    amps = np.zeros((4, 4))
    amps[cell] = model.pulses[-1].amps_v[cell]
    widths = np.where(amps != 0, 100e-6, 0.0)
    ref.advance(1e-6)
    ref.pulse(amps, widths)
    np.testing.assert_allclose(model.model.shift(), ref.shift(), rtol=1e-12, atol=1e-15)
    assert model.model.shift()[cell] < ref.shift()[0, 0]  # potentiated: threshold moved down
    # ADC codes are the currents through gain 1e6 V/A into the +-10 V AD7606
    cur = model.currents()
    expect = np.clip(np.round(np.clip(cur * 1e6, -10, 10) / 10 * 32768), -32768, 32767)
    assert codes == [int(c) for c in expect]


def test_bridge_reuses_a_reading_while_the_firmware_autoranges() -> None:
    with BridgeServer(load_board("qemu-mps2"), seed=2) as bridge:
        fw = _Firmware(bridge.port)
        fw.hello()
        fw.spans()
        fw.dac(1, 0, 1.0, -10.0, 10.0)
        per_gain = []
        for g in range(4):
            word = sum(g << (2 * ch) for ch in range(16))
            fw.send(1, 3, word.to_bytes(4, "big"), dt_ns=1000)
            per_gain.append(np.array(fw.convert(), dtype=float))
        fw.sock.close()
        assert bridge.board_model.conversions == 4
    gains = np.array([1e4, 1e6, 1e8, 1e10])
    # one noise draw: every unsaturated, resolvable code shows the same current
    for a in range(4):
        for b in range(a + 1, 4):
            ok = (np.abs(per_gain[b]) < 32767) & (np.abs(per_gain[a]) > 200)
            np.testing.assert_allclose(per_gain[a][ok] / gains[a], per_gain[b][ok] / gains[b],
                                       rtol=0.01)


def test_bridge_sync_answers_like_hello_and_changes_nothing() -> None:
    """SYNC (a firmware finding its place in the answer stream again) leaves a gate that is on
    on; HELLO (a rebooted firmware) opens every switch."""
    with BridgeServer(load_board("qemu-mps2"), seed=1) as bridge:
        fw = _Firmware(bridge.port)
        fw.hello()
        fw.spans()
        fw.send(1, 2, b"\x00\x01", dt_ns=1000)  # close channel 0's switch
        assert fw.hello(op=6) == b"NFAB\x05\x00\x10"
        assert bridge.board_model.switch_word == 1 and bridge.resyncs == 1
        fw.hello()
        assert bridge.board_model.switch_word == 0 and bridge.resyncs == 1


def test_bridge_skip_ages_the_chip_in_virtual_time() -> None:
    with BridgeServer(load_board("qemu-mps2"), seed=1) as bridge:
        fw = _Firmware(bridge.port)
        fw.hello()
        fw.send(5, 0, struct.pack("<Q", 10_000 * 10**9), dt_ns=1000)  # WAIT 1e4 s
        fw.send(4, 1)  # GPIO_GET BUSY: a round trip, so the SKIP has been handled
        fw.reply()
        assert bridge.board_model.model.clock_s == pytest.approx(1e4, rel=1e-9)
        fw.send(1, 2, b"\x00\x01", dt_ns=1000)  # close channel 0's switch ...
        fw.send(5, 0, struct.pack("<Q", 10**9))  # ... and skip: refused, the bridge hangs up
        assert fw.sock.recv(1) == b""
    assert "SKIP while a gate switch is closed" in bridge.errors[0]


def test_bridge_rejects_a_malformed_frame_with_a_clear_error() -> None:
    with BridgeServer(load_board("qemu-mps2"), seed=0) as bridge:
        fw = _Firmware(bridge.port)
        fw.hello()
        fw.send(1, 0, b"\x40\x00")  # LTC2688 frames are 3 bytes
        assert fw.sock.recv(1) == b""  # the bridge hangs up
    assert bridge.errors and "3 bytes" in bridge.errors[0]


# ----- firmware under QEMU with the bridge ---------------------------------------------------
def _wire(name: str) -> bytes:
    return b"\x00" + bytes.fromhex(VECTORS[name]["wire_hex"])


def _recv_frame(sock) -> bytes:
    from cobs import cobs

    buf = b""
    while True:
        chunk = sock.recv(4096)
        assert chunk, "firmware closed the connection"
        buf += chunk
        while b"\x00" in buf:
            frame, buf = buf.split(b"\x00", 1)
            if frame:
                body = cobs.decode(frame)
                assert zlib.crc32(body[:-4]) == int.from_bytes(body[-4:], "little")
                return body


class _Pty:
    """The host-port firmware's pty, read and written like the TCP socket."""

    def __init__(self, path: str) -> None:
        import serial

        self.port = serial.Serial(path.removeprefix("serial://"), timeout=5)

    def sendall(self, data: bytes) -> None:
        self.port.write(data)

    def recv(self, n: int) -> bytes:
        first = self.port.read(1)
        return first + self.port.read(self.port.in_waiting)

    def close(self) -> None:
        self.port.close()


def _connect(url: str):
    if url.startswith("socket://"):
        host, port = url.removeprefix("socket://").split(":")
        sock = socket.create_connection((host, int(port)))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock
    return _Pty(url)


@pytest.mark.parametrize("kind", ["qemu", "host"])
def test_emulated_firmware_drives_the_simulated_chip_once_per_frame(kind: str) -> None:
    pulse = VECTORS["pulse_request"]["fields"]
    with emulation(kind, seed=3) as em:
        link = _connect(em.url)
        try:
            replies = []
            for name in ("hello_request", "set_vds_request", "pulse_request", "pulse_request",
                         "read_request"):
                link.sendall(_wire(name))
                replies.append(_recv_frame(link))
        finally:
            link.close()
        model = em.bridge.board_model
        assert [r[1] for r in replies] == [0x81, 0x83, 0x84, 0x84, 0x85]
        assert replies[2] == replies[3]  # the retry is answered again ...
        assert model.pulse_count == 1  # ... and never applied twice
        applied = model.pulses[0]
        amps = np.array(pulse["amp_mv"], dtype=float).reshape(4, 4) / 1000
        widths = np.array(pulse["width_us"], dtype=float).reshape(4, 4) * 1e-6
        on = (amps != 0) & (widths > 0)
        # 16-bit DAC codes: within one LSB of the requested amplitude
        np.testing.assert_allclose(applied.amps_v[on], amps[on], atol=30 / 65536 * 1.01)
        assert not applied.amps_v[~on].any()
        # virtual time, the clock held during the operation: exact widths however slowly the
        # emulator or the host process runs
        np.testing.assert_allclose(applied.widths_s[on], widths[on], rtol=1e-6, atol=1e-7)
        assert model.max_abs_gate_v <= 15.0
        assert em.bridge.errors == []
        pid = em.pid
    assert wait_gone(pid)


def test_qemu_watchdog_returns_the_bias_to_0v_when_the_host_goes_silent() -> None:
    """The port's clock (TIMER1 + SysTick wake-ups) drives the core's host watchdog."""
    with emulation("qemu", seed=3) as em:
        link = _connect(em.url)
        try:
            for name in ("hello_request", "set_vds_request"):
                link.sendall(_wire(name))
                _recv_frame(link)
            log = em.bridge.board_model.bias_log
            # silence: wait (bounded) for the firmware to drop the bias on its own
            end = time.monotonic() + 30
            def dropped() -> bool:
                values = [v for _, v in log]
                return 1.0 in [round(v, 3) for v in values] and values[-1] == 0.0

            while not dropped() and time.monotonic() < end:
                time.sleep(0.02)
        finally:
            link.close()
        values = [v for _, v in log]
        assert values[-2:] == [pytest.approx(1.0, abs=1e-3), 0.0], values
        held = log[-1][0] - log[-2][0]  # on the firmware's clock, not this test's
        watchdog = load_board("qemu-mps2").limits.watchdog_timeout_s
        assert watchdog * 0.99 <= held < watchdog + 1.0
        assert em.bridge.board_model.switch_word == 0


def test_qemu_realtime_timer_build_times_pulses_with_timer0() -> None:
    pulse = VECTORS["pulse_request"]["fields"]
    with emulation("qemu", seed=3, realtime_timer=True) as em:
        link = _connect(em.url)
        try:
            replies = []
            # the READ's ADC round trip orders the bridge after the pulse's last edge
            for name in ("hello_request", "set_vds_request", "pulse_request", "read_request"):
                link.sendall(_wire(name))
                replies.append(_recv_frame(link))
        finally:
            link.close()
        assert replies[2][1] == 0x84 and replies[3][1] == 0x85
        applied = em.bridge.board_model.pulses[0]
    widths = np.array(pulse["width_us"], dtype=float).reshape(4, 4) * 1e-6
    amps = np.array(pulse["amp_mv"], dtype=float).reshape(4, 4)
    on = (amps != 0) & (widths > 0)
    # emulated real time: widths carry QEMU's latency; the 1 s pulses stay the longest
    assert (applied.amps_v[on] != 0).all() and not applied.amps_v[~on].any()
    longest = widths == widths.max()
    assert applied.widths_s[longest].min() >= 0.99 * widths.max()
    assert applied.widths_s[longest].min() >= applied.widths_s[~longest].max()


def test_bridge_in_its_own_process_serves_the_firmware_and_is_stopped() -> None:
    with emulation("host", seed=3, bridge_process=True) as em:
        assert em.bridge is None and em.bridge_pid and alive(em.bridge_pid)
        link = _connect(em.url)
        try:
            for name in ("hello_request", "set_vds_request", "pulse_request", "read_request"):
                link.sendall(_wire(name))
                assert _recv_frame(link)[1] == VECTORS[name]["type"] | 0x80
        finally:
            link.close()
        pids = (em.pid, em.bridge_pid)
    assert all(wait_gone(p) for p in pids)


@pytest.mark.parametrize("kind", ["qemu", "host"])
def test_emulated_board_answers_like_sim_with_the_same_seed(kind: str) -> None:
    """The firmware's DAC codes, switch edges and autoranged ADC readings, bridged to the
    physics, give the currents `sim://` gives for the same seed and the same calls."""
    from neuroflow_hil.driver.registry import open_chip

    amps = np.zeros((4, 4))
    amps[0, 0], amps[1, 1], amps[2, 2], amps[3, 3] = -7.5, 7.5, -15.0, -10.0
    with emulation(kind, seed=11) as em, \
            open_chip(em.url if "://" in em.url else f"serial://{em.url}") as mcu, \
            open_chip("sim://?seed=11") as sim:
        assert em.bridge is not None
        for _ in range(4):
            got = mcu.pulse_and_read(amps, 1e-3, vds_v=1.0)
            # Between requests the emulated chip ages in real time (the host's gaps: boot,
            # this test, a busy machine), `sim://` only when told to: give it the same idle
            # time before its pulse, or retention alone moves a weak cell by > 1 % after a
            # stall of a few seconds.
            # The same for the time between the pulse and the read: the firmware reads some
            # milliseconds after the pulse (more when the machine is busy), while a weak cell
            # just programmed still relaxes. The time is that of the sample the readings
            # come from: the autoranging reads that follow reuse it.
            board = em.bridge.board_model
            idle = board.pulses[-1].t_s - sim.model.clock_s
            if idle > 0:
                sim.wait(idle)
            sim.apply_pulses(amps, 1e-3)
            gap = board.sampled_at_s - sim.model.clock_s
            if gap > 0:
                sim.wait(gap)
            want = sim.read_currents(vds_v=1.0)
            # 16-bit ADC on the autoranged TIA gain: a reading is >= 1 % of its range
            np.testing.assert_allclose(got, want, rtol=0.01)
        assert not np.allclose(got[0, 0], mcu.read_currents(1.0)[1, 1])  # cells differ


@pytest.mark.parametrize("kind", ["qemu", "host"])
def test_repeated_frames_pulse_for_exactly_their_width(kind: str) -> None:
    """A frame whose amplitudes equal the last one's writes no DAC code before its edge; its
    pulses still last their width to the nanosecond on the emulated clock (they once came out
    2-4 us short of 1 ms, the time the switches took to latch)."""
    from neuroflow_hil.driver.registry import open_chip

    amps = np.zeros((4, 4))
    amps[0, 0], amps[1, 1], amps[3, 2] = -7.5, 7.5, 5.0
    with emulation(kind, seed=2) as em, \
            open_chip(em.url if "://" in em.url else f"serial://{em.url}") as mcu:
        assert em.bridge is not None
        board = em.bridge.board_model
        for width_s in (1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 1e-4, 1e-3):
            count = board.pulse_count
            mcu.pulse_and_read(amps, width_s, vds_v=1.0)
            assert board.pulse_count == count + 1
            applied = board.pulses[-1]
            on = amps != 0
            assert not applied.widths_s[~on].any()
            assert (np.rint(applied.widths_s[on] * 1e9) == round(width_s * 1e9)).all(), \
                applied.widths_s[on]


def test_a_tighter_board_file_makes_the_firmware_refuse_the_pulse(tmp_path: Path) -> None:
    """One source of truth: the limit in the TOML reaches the firmware through board.h."""
    data = _raw("qemu-mps2")
    data["board"]["name"] = "qemu-mps2-5v"
    data["limits"]["vgs_max_abs_v"] = 5.0
    data["limits"]["read_vgs_max_abs_v"] = 5.0
    board = tmp_path / "qemu-mps2-5v.toml"
    board.write_text(tomli_w.dumps(data))
    with emulation("qemu", seed=1, board=board) as em:
        link = _connect(em.url)
        try:
            replies = []
            for name in ("hello_request", "set_vds_request", "pulse_request", "read_request"):
                link.sendall(_wire(name))
                replies.append(_recv_frame(link))
        finally:
            link.close()
        assert replies[3][1] == 0x85  # the read's ADC round trip: the bridge is up to date
        assert replies[2][1] == 0xFF  # ERROR ...
        assert replies[2][6] == VECTORS["error_limit_reply"]["fields"]["code"]  # ... LIMIT
        assert em.bridge.board_model.pulse_count == 0
        assert b"qemu-mps2-5v" in replies[0]  # HELLO names the board it was built for


# ----- launcher cleanup ----------------------------------------------------------------------
_CHILD = """
import sys, time
from neuroflow_hil.firmware.emulate import emulated_board, emulation
with emulation(sys.argv[1], seed=1) as em:
    print(em.pid, em.url, flush=True)
    time.sleep(600)
"""


@pytest.mark.parametrize("kind", ["qemu", "host"])
def test_firmware_is_killed_when_the_caller_is_sigkilled(kind: str) -> None:
    child = subprocess.Popen([sys.executable, "-c", _CHILD, kind], stdout=subprocess.PIPE,
                             text=True)
    try:
        line = child.stdout.readline()
        pid = int(line.split()[0])
        assert alive(pid)
        child.kill()  # SIGKILL: no finally, no atexit in the caller
        child.wait()
        assert wait_gone(pid), f"firmware pid {pid} survived its caller"
    finally:
        if child.poll() is None:
            child.kill()


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "kill"])
def test_cli_emulate_prints_the_url_and_stops_cleanly(stop: signal.Signals) -> None:
    # started as a shell starts a background job: SIGINT ignored on entry
    launcher = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
        "sys.argv = ['neuroflow-hil', 'firmware', 'emulate', '--seed', '4']; "
        "runpy.run_module('neuroflow_hil.cli', run_name='__main__')"
    )
    proc = subprocess.Popen([sys.executable, "-c", launcher], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        host, port = url.removeprefix("socket://").split(":")
        with socket.create_connection((host, int(port))) as sock:
            sock.sendall(_wire("hello_request"))
            assert _recv_frame(sock)[1] == 0x81
        qemu = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)],
                                               capture_output=True, text=True).stdout.split()]
        proc.send_signal(stop)
        assert proc.wait(timeout=30) == 130
        assert all(wait_gone(p) for p in qemu)
    finally:
        if proc.poll() is None:
            proc.kill()
