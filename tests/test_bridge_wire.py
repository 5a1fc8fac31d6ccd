"""Bridge version 5 on a real TCP socket: SPI_WRITES (a run of words in one frame) and READS (a
whole readout in one request, one answer frame per SPI item) act exactly as the single-word
frames they stand for, and malformed ones are refused with a clear error."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from bridge_client import BridgeClient, dac_word

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.firmware.bridge import VERSION, BridgeServer

(OP_HELLO, OP_SPI_WRITE, OP_SPI_XFER, OP_GPIO_SET, OP_GPIO_GET, OP_SKIP, OP_SYNC,
 OP_SPI_READ, OP_SPI_WRITES, OP_READS) = range(10)
GATE, BIAS, SWITCH, GAIN, ADC0, ADC1 = range(6)


class Client(BridgeClient):
    """Speaks BRIDGE.md like the firmware's bridge client."""

    def hello(self) -> bytes:
        self.send(OP_HELLO, 0, b"NFAB" + struct.pack("<H", VERSION))
        return self.reply()


def _word(ch: int, volts: float, lo: float = -15.0, hi: float = 15.0) -> bytes:
    return dac_word(ch, volts, lo, hi)


def _setup(c: Client, batched: bool) -> None:
    spans = b"".join(bytes([0x10 + ch, 0, 4]) for ch in range(16))  # +-15 V everywhere
    if batched:
        c.send(OP_SPI_WRITES, GATE, b"\x03" + spans)
    else:
        for k in range(16):
            c.send(OP_SPI_WRITE, GATE, spans[3 * k : 3 * k + 3])
    c.send(OP_SPI_WRITE, BIAS, bytes([0x10, 0, 3]))
    c.send(OP_SPI_WRITE, BIAS, _word(0, 1.0, -10.0, 10.0))
    c.send(OP_SPI_WRITE, GAIN, (0x55555555).to_bytes(4, "big"))


def _frames(c: Client, batched: bool, rng: np.random.Generator, frames: int) -> list[bytes]:
    """Pulse-and-read frames as the firmware sends them; the ADC bytes read back."""
    got = []
    for k in range(frames):
        amps = rng.uniform(0.5, 3.0, 16) * (1 if k % 2 else -1)
        words = b"".join(_word(ch, a) for ch, a in enumerate(amps))
        if batched:
            c.send(OP_SPI_WRITES, GATE, b"\x03" + words, dt_ns=500)
        else:
            for ch in range(16):
                c.send(OP_SPI_WRITE, GATE, words[3 * ch : 3 * ch + 3], dt_ns=500 if ch == 0 else 0)
        c.send(OP_SPI_WRITE, SWITCH, b"\xff\xff", dt_ns=1000)
        c.send(OP_SPI_WRITE, SWITCH, b"\x00\x00", dt_ns=10_000)
        c.send(OP_GPIO_SET, 0, b"\x00", dt_ns=100)
        c.send(OP_GPIO_SET, 0, b"\x01")
        if batched:
            c.send(OP_READS, 0, bytes([OP_GPIO_GET << 4 | 1, OP_SPI_READ << 4 | ADC0, 16,
                                       OP_SPI_READ << 4 | ADC1, 16]), dt_ns=4150)
            tag0, a0 = c.answer()
            tag1, a1 = c.answer()
            assert tag0 == tag1 == OP_READS << 4 and len(a0) == 17 and len(a1) == 16
            assert a0[0] == 0  # BUSY low, then ADC0's 16 bytes
            got.append(a0[1:] + a1)
        else:
            c.send(OP_GPIO_GET, 1, dt_ns=4150)
            c.send(OP_SPI_READ, ADC0, b"\x10")
            c.send(OP_SPI_READ, ADC1, b"\x10")
            assert c.answer() == (OP_GPIO_GET << 4 | 1, b"\x00")
            got.append(c.answer()[1] + c.answer()[1])
    return got


def test_batched_frames_move_the_same_physics_as_single_words() -> None:
    results = []
    for batched in (False, True):
        with BridgeServer(load_board("neuroflow-r1"), seed=7) as bridge:
            c = Client(bridge.port)
            assert c.hello()[:4] == b"NFAB"
            _setup(c, batched)
            codes = _frames(c, batched, np.random.default_rng(3), 40)
            c.sock.close()
            model = bridge.board_model
            results.append((codes, model.model.shift(), model.pulse_count, model.conversions,
                            [p.amps_v for p in model.pulses], model.model.clock_s))
    single, batch = results
    assert single[0] == batch[0]  # every ADC byte
    np.testing.assert_array_equal(single[1], batch[1])  # every device's state, bit for bit
    assert single[2] == batch[2] == 40 and single[3] == batch[3] == 40
    for a, b in zip(single[4], batch[4], strict=True):
        np.testing.assert_array_equal(a, b)
    assert single[5] == batch[5]
    assert any(b != 0 for codes in batch[0] for b in codes)  # currents were read, not zeros


def test_reads_answers_one_frame_per_spi_item_levels_first() -> None:
    with BridgeServer(load_board("qemu-mps2"), seed=1) as bridge:
        c = Client(bridge.port)
        c.hello()
        c.send(OP_GPIO_SET, 0, b"\x00")
        c.send(OP_GPIO_SET, 0, b"\x01")
        # BUSY, ADC1 via SPI_XFER (MOSI bytes given), BUSY twice after the last SPI item
        c.send(OP_READS, 0, bytes([OP_GPIO_GET << 4 | 1, OP_SPI_XFER << 4 | ADC1, 16])
               + bytes(16) + bytes([OP_GPIO_GET << 4 | 1, OP_GPIO_GET << 4 | 1]), dt_ns=5000)
        tag, first = c.answer()
        assert tag == OP_READS << 4 and len(first) == 17 and first[0] == 0
        assert first[1:] == bridge.board_model._adc_read(1, 16)
        assert c.answer() == (OP_READS << 4, b"\x00\x00")  # trailing levels: a frame of their own
        c.sock.close()


@pytest.mark.parametrize(
    ("op", "payload", "message"),
    [
        (OP_SPI_WRITES, b"\x03\x40\x00", "no whole number of words"),
        (OP_SPI_WRITES, b"\x00", "no whole number of words"),
        (OP_SPI_WRITES, b"\x02\x40\x00", "3 bytes"),  # LTC2688 words are 24 bit
        (OP_READS, bytes([OP_SPI_READ << 4 | ADC0]), "cut short"),
        (OP_READS, bytes([OP_SKIP << 4]), "READS item with op 5"),
    ],
)
def test_malformed_batch_frames_are_refused_with_a_clear_error(op, payload, message) -> None:
    with BridgeServer(load_board("qemu-mps2"), seed=0) as bridge:
        c = Client(bridge.port)
        c.hello()
        c.send(op, GATE if op == OP_SPI_WRITES else 0, payload)
        assert c.sock.recv(1) == b""  # the bridge hangs up
        c.sock.close()
    assert bridge.errors and message in bridge.errors[0], bridge.errors


def test_usual_pulse_shortcut_equals_the_general_bookkeeping() -> None:
    """Every switch closing at one edge and opening at the next takes the bridge's shortcut;
    the same gates closed and opened in two steps at the same times take the general path.
    Both are one physics pulse with the same amplitudes and widths."""
    results = []
    for split in (False, True):
        with BridgeServer(load_board("qemu-mps2"), seed=4) as bridge:
            c = Client(bridge.port)
            c.hello()
            _setup(c, batched=True)
            rng = np.random.default_rng(9)
            for k in range(6):
                amps = rng.uniform(0.5, 3.0, 16) * (1 if k % 2 else -1)
                words = b"".join(_word(ch, a) for ch, a in enumerate(amps))
                c.send(OP_SPI_WRITES, GATE, b"\x03" + words, dt_ns=500)
                if split:
                    c.send(OP_SPI_WRITE, SWITCH, b"\x00\xff", dt_ns=1000)
                    c.send(OP_SPI_WRITE, SWITCH, b"\xff\xff")
                    c.send(OP_SPI_WRITE, SWITCH, b"\xf0\x0f", dt_ns=7000 + 100 * k)
                    c.send(OP_SPI_WRITE, SWITCH, b"\x00\x00")
                else:
                    c.send(OP_SPI_WRITE, SWITCH, b"\xff\xff", dt_ns=1000)
                    c.send(OP_SPI_WRITE, SWITCH, b"\x00\x00", dt_ns=7000 + 100 * k)
            c.send(OP_GPIO_GET, 1)  # a round trip: everything before it has been handled
            c.answer()
            c.sock.close()
            m = bridge.board_model
            results.append((m.pulse_count, [(p.t_s, p.amps_v, p.widths_s) for p in m.pulses],
                            m.model.shift(), m.model.clock_s))
    (n_a, pulses_a, shift_a, clock_a), (n_b, pulses_b, shift_b, clock_b) = results
    assert n_a == n_b == 6
    for (ta, aa, wa), (tb, ab, wb) in zip(pulses_a, pulses_b, strict=True):
        assert ta == tb
        np.testing.assert_array_equal(aa, ab)
        np.testing.assert_array_equal(wa, wb)
        assert np.all(wa[aa != 0] > 7e-6)
    np.testing.assert_array_equal(shift_a, shift_b)
    assert clock_a == clock_b


def test_a_burst_keeps_each_word_s_datasheet_meaning() -> None:
    """Words other than write-and-update in an SPI_WRITES act as they would alone: a read
    command's data is clocked out by the next frame, a no-op changes nothing (no fresh
    reading: the same noise draw serves the next conversion)."""
    seen = []
    for batched in (False, True):
        with BridgeServer(load_board("qemu-mps2"), seed=2) as bridge:
            c = Client(bridge.port)
            c.hello()
            _setup(c, batched=True)
            words = _word(1, -2.5) + bytes([0x80 | 0x41, 0, 0])  # code ch 1, read it back
            if batched:
                c.send(OP_SPI_WRITES, GATE, b"\x03" + words, dt_ns=100)
            else:
                c.send(OP_SPI_WRITE, GATE, words[:3], dt_ns=100)
                c.send(OP_SPI_WRITE, GATE, words[3:])
            c.send(OP_SPI_XFER, GATE, bytes([0xFF, 0, 0]))  # the no-op clocks the data out
            readback = c.answer()
            codes = []
            for k in range(2):
                if k:  # no-ops only between the conversions: the reading is not drawn again
                    noops = bytes([0xFF, 0, 0]) * 3
                    if batched:
                        c.send(OP_SPI_WRITES, GATE, b"\x03" + noops)
                    else:
                        for w in range(3):
                            c.send(OP_SPI_WRITE, GATE, noops[3 * w : 3 * w + 3])
                c.send(OP_GPIO_SET, 0, b"\x00", dt_ns=100)
                c.send(OP_GPIO_SET, 0, b"\x01")
                c.send(OP_SPI_READ, ADC0, b"\x10", dt_ns=4150)
                codes.append(c.answer()[1])
            c.sock.close()
        seen.append((readback, codes))
    assert seen[0] == seen[1]
    readback, codes = seen[1]
    assert readback == (OP_SPI_XFER << 4 | GATE, bytes([0xC1]) + _word(1, -2.5)[1:])
    assert codes[0] == codes[1]  # one noise draw: the no-ops wrote nothing
