"""Safety properties of the firmware, with hypothesis: random and adversarial command streams
go straight to the host-port firmware (no host-side limit checks), and what the gates and the
drain actually see is observed at the analog bridge — every SPI word the firmware sends to the
gate DAC, bias DAC and pulse switches, with the firmware's own time stamps.

Properties:
- no gate ever carries more than the board's |V_gs| limit, no constant-voltage gate segment
  lasts longer than the longest allowed pulse, the drain bias stays inside its range and a
  read's gate bias inside the read limit;
- a well-formed frame with any value outside the limits is refused (LIMIT/BAD_ARG) and moves
  nothing; a frame the board accepts was inside the limits; every well-formed frame is
  answered, and any byte stream leaves the firmware responsive;
- when the host goes silent, every gate and the drain return to 0 V within the watchdog
  timeout (measured on the firmware's clock, as the bridge receives it).

The 15 V gate limit of this board equals its DAC span, so for |V_gs| the hardware also holds;
drain bias (±10 V DAC, 0..2 V limit), read bias (10 V limit) and pulse duration are bounded by
the firmware alone.
"""

from __future__ import annotations

import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.codec import STREAM_BIT, ErrorCode, MsgType
from neuroflow_hil.protocol.framing import DELIMITER, FrameChannel, encode_frame
from neuroflow_hil.protocol.link import open_serial_link

BOARD = load_board("qemu-mps2")
LIM = BOARD.limits
N = BOARD.rows * BOARD.cols
VGS_MAX_MV = round(LIM.vgs_max_abs_v * 1e3)
READ_VGS_MAX_MV = round(LIM.read_vgs_max_abs_v * 1e3)
VDS_MIN_MV, VDS_MAX_MV = round(LIM.vds_min_v * 1e3), round(LIM.vds_max_v * 1e3)
W_MIN_US, W_MAX_US = round(LIM.pulse_width_min_s * 1e6), round(LIM.pulse_width_max_s * 1e6)
DAC_LSB_V = 30.0 / 65536  # LTC2688 on its +-15 V span
BIAS_LSB_V = 20.0 / 65536  # +-10 V span

SETTINGS = settings(
    max_examples=120, deadline=None, derandomize=True, database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class BridgeRecorder:
    """Wraps the bridge's SPI/GPIO handlers to keep the worst values the hardware saw."""

    def __init__(self, model) -> None:
        self.m = model
        self.lock = threading.Lock()
        self.bias_ch = model.hw.bias_dac.channel
        self.reset()
        spi, spi_words, gpio_set = model.spi, model.spi_words, model.gpio_set

        def rec_spi(dev, data, t_ns):
            out = spi(dev, data, t_ns)
            self._note(t_ns)
            return out

        def rec_words(dev, payload, t_ns):  # a burst of words (one DAC update per channel)
            spi_words(dev, payload, t_ns)
            self._note(t_ns)

        def rec_gpio(line, level, t_ns):
            if level:
                with self.lock:
                    g = float(np.abs(model.gate_voltages()).max())
                    self.conversion_gate_max = max(self.conversion_gate_max, g)
            gpio_set(line, level, t_ns)
            self._note(t_ns)

        model.spi, model.spi_words, model.gpio_set = rec_spi, rec_words, rec_gpio

    def reset(self) -> None:
        with getattr(self, "lock", threading.Lock()):
            self.gate_max = 0.0
            self.conversion_gate_max = 0.0
            self.vds_min = self.vds_max = 0.0
            self.timeline: list[tuple[int, float, float]] = []  # t_ns, max |gate|, vds
            self.pulses_seen = len(self.m.pulses)

    def _note(self, t_ns: int) -> None:
        with self.lock:
            g = float(np.abs(self.m.gate_voltages()).max())
            v = self.m.bias_dac.volts(self.bias_ch)
            self.gate_max = max(self.gate_max, g)
            self.vds_min, self.vds_max = min(self.vds_min, v), max(self.vds_max, v)
            self.timeline.append((t_ns, g, v))

    def new_pulses(self):
        pulses = list(self.m.pulses)
        return pulses[self.pulses_seen :]


#: The sequence numbers of the whole and the corrupted frames in the fuzzed byte streams.
FUZZ_SEQS = (77, 78)


class Rig:
    def __init__(self, em) -> None:
        self.em = em
        self.model = em.bridge.board_model
        self.rec = BridgeRecorder(self.model)
        self.link = open_serial_link(em.url)
        self.ch = FrameChannel(self.link)
        self.seq = 1
        self.tally: dict[str, int] = {}

    def next_seq(self) -> int:
        # never a sequence number the fuzzed frames carry: their replies would pass for ours
        self.seq = codec.next_seq(self.seq)
        while self.seq in FUZZ_SEQS:
            self.seq = codec.next_seq(self.seq)
        return self.seq

    def exchange(self, type_: int, seq: int, payload: bytes, timeout_s: float = 2.0):
        """Send one well-formed frame; return its reply (the matching seq or an ERROR)."""
        self.ch.send_raw(DELIMITER + encode_frame(codec.encode(type_, seq, payload)))
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            body = self.ch.recv(end - time.monotonic())
            if not body:
                continue
            try:
                f = codec.decode(body)
            except codec.FrameError:
                continue
            if f.seq == seq:
                return f
        return None

    def sync(self) -> None:
        """Make sure the firmware is alive and the bridge has seen everything before now: a
        READ needs conversions, which the bridge answers in order after every posted write."""
        for _ in range(5):
            r = self.exchange(MsgType.READ, self.next_seq(), codec.read_bias(0, 0))
            assert r is not None, "the firmware stopped answering"
            if r.type == MsgType.READ | 0x80:
                return
            err = codec.parse_error(r.payload)
            if err.code in (ErrorCode.INTERLOCK, ErrorCode.COMPLIANCE, ErrorCode.BUSY):
                assert self.exchange(MsgType.SAFE, self.next_seq(), b"") is not None
                continue
            raise AssertionError(f"sync READ refused: {err}")
        raise AssertionError("could not get a READ through after SAFE")

    def check_invariants(self) -> None:
        rec = self.rec
        assert rec.gate_max <= LIM.vgs_max_abs_v + DAC_LSB_V, rec.gate_max
        assert rec.vds_min >= LIM.vds_min_v - BIAS_LSB_V, rec.vds_min
        assert rec.vds_max <= LIM.vds_max_v + BIAS_LSB_V, rec.vds_max
        for p in rec.new_pulses():
            assert float(np.abs(p.amps_v).max()) <= LIM.vgs_max_abs_v + DAC_LSB_V
            assert float(p.widths_s.max()) <= LIM.pulse_width_max_s + 1e-5, p.widths_s.max()


@pytest.fixture(scope="module")
def rig():
    with emulation(kind="host", seed=5) as em:
        r = Rig(em)
        yield r
        r.link.close()


# ----- strategies --------------------------------------------------------------------------
def _edges(limit: int) -> list[int]:
    return [0, 1, -1, limit, -limit, limit + 1, -limit - 1, limit - 1, 32767, -32768]


amp_mv = st.one_of(st.integers(-32768, 32767), st.sampled_from(_edges(VGS_MAX_MV)))
width_us = st.one_of(
    st.integers(0, 2**32 - 1),
    st.sampled_from([0, 1, 2, 100, W_MAX_US - 1, W_MAX_US, W_MAX_US + 1, 2**31, 2**32 - 1]),
    st.integers(1, 2000),
)
bias_mv = st.one_of(
    st.integers(-32768, 32767),
    st.sampled_from(_edges(READ_VGS_MAX_MV) + [VDS_MIN_MV, VDS_MAX_MV, VDS_MAX_MV + 1, 1000]),
)


@st.composite
def pulse_frames(draw):
    amps = np.array(draw(st.lists(amp_mv, min_size=N, max_size=N)))
    # often only a few cells are active, so in-limit frames are common too
    mask = np.array(draw(st.lists(st.booleans(), min_size=N, max_size=N)))
    if draw(st.booleans()):
        amps = np.where(mask, amps, 0)
    widths = np.array(draw(st.lists(width_us, min_size=N, max_size=N)))
    if draw(st.booleans()):  # half the frames inside the limits, edges included
        amps = np.clip(amps, -VGS_MAX_MV, VGS_MAX_MV)
        widths = np.clip(widths, W_MIN_US, 2000)
    raw_widths = draw(st.booleans())  # widths where amp == 0 too (the firmware ignores them)
    payload = amps.astype("<i2").tobytes() + (
        widths if raw_widths else np.where(amps != 0, widths, 0)
    ).astype("<u4").tobytes()
    return amps, widths, payload


@st.composite
def frames(draw):
    """(type, payload, verdict) where verdict is 'refuse' when a value is out of limits."""
    kind = draw(st.sampled_from(["PULSE", "PULSE_READ", "READ", "SET_VDS", "SWEEP", "WAIT",
                                 "SAFE", "STATUS", "HEARTBEAT", "INFO", "HELLO", "BADLEN"]))
    if kind in ("PULSE", "PULSE_READ"):
        amps, widths, pulse = draw(pulse_frames())
        active = amps != 0
        bad = bool(np.any(np.abs(amps) > VGS_MAX_MV)) or bool(
            np.any((widths[active] < W_MIN_US) | (widths[active] > W_MAX_US))
        )
        if kind == "PULSE":
            return MsgType.PULSE, pulse, "refuse" if bad else "any"
        vds, vgs = draw(bias_mv), draw(bias_mv)
        bad |= not VDS_MIN_MV <= vds <= VDS_MAX_MV or abs(vgs) > READ_VGS_MAX_MV
        return MsgType.PULSE_READ, codec.read_bias(vds, vgs) + pulse, "refuse" if bad else "any"
    if kind == "READ":
        vds, vgs = draw(bias_mv), draw(bias_mv)
        bad = not VDS_MIN_MV <= vds <= VDS_MAX_MV or abs(vgs) > READ_VGS_MAX_MV
        return MsgType.READ, codec.read_bias(vds, vgs), "refuse" if bad else "any"
    if kind == "SET_VDS":
        vds = draw(bias_mv)
        return MsgType.SET_VDS, codec.set_vds(vds), (
            "any" if VDS_MIN_MV <= vds <= VDS_MAX_MV else "refuse"
        )
    if kind == "SWEEP":
        row, col = draw(st.integers(0, 6)), draw(st.integers(0, 6))
        vds = draw(bias_mv)
        dwell = draw(st.one_of(st.integers(0, 2**32 - 1), st.sampled_from(
            [0, 1, 100, W_MAX_US, W_MAX_US + 1])))
        pts = draw(st.lists(amp_mv, min_size=0, max_size=24))
        bad = (
            row >= BOARD.rows or col >= BOARD.cols or not pts
            or not VDS_MIN_MV <= vds <= VDS_MAX_MV or not W_MIN_US <= dwell <= W_MAX_US
            or any(abs(p) > VGS_MAX_MV for p in pts)
        )
        payload = struct.pack("<BBhIH", row, col, vds, dwell, len(pts)) + np.array(
            pts, dtype="<i2").tobytes()
        return MsgType.SWEEP, payload, "refuse" if bad else "any"
    if kind == "WAIT":
        return MsgType.WAIT, codec.wait(draw(st.integers(0, 10**9))), "any"
    if kind == "BADLEN":
        t = draw(st.sampled_from([MsgType.PULSE, MsgType.PULSE_READ, MsgType.SWEEP,
                                  MsgType.READ, MsgType.SET_VDS]))
        return t, draw(st.binary(min_size=0, max_size=40)), "refuse-length"
    return MsgType[kind], b"", "any"


# ----- properties --------------------------------------------------------------------------
@SETTINGS
@given(stream=st.lists(frames(), min_size=1, max_size=8))
def test_well_formed_frames_never_exceed_limits(rig, stream):
    rig.rec.reset()
    for type_, payload, verdict in stream:
        refusal_expected = verdict.startswith("refuse")
        if refusal_expected:
            rig.sync()  # the bridge has finished with earlier frames (it lags a little)
        before = rig.model.pulse_count
        reply = rig.exchange(type_, rig.next_seq(), payload)
        assert reply is not None, f"no reply to {type_.name}"
        if verdict == "refuse":
            assert reply.type == MsgType.ERROR, f"{type_.name} out of limits was accepted"
            err = codec.parse_error(reply.payload)
            assert err.code in (ErrorCode.LIMIT, ErrorCode.BAD_ARG, ErrorCode.BAD_LENGTH,
                                ErrorCode.INTERLOCK), err
        if refusal_expected and reply.type == MsgType.ERROR:
            rig.sync()
            assert rig.model.pulse_count == before, "a refused frame moved a gate"
        outcome = "accepted" if reply.type != MsgType.ERROR else "refused"
        rig.tally[f"{verdict}-{outcome}"] = rig.tally.get(f"{verdict}-{outcome}", 0) + 1
        if type_ in (MsgType.PULSE, MsgType.PULSE_READ) and outcome == "accepted":
            rig.tally["pulses-applied"] = rig.tally.get("pulses-applied", 0) + 1
    rig.sync()
    rig.check_invariants()


@SETTINGS
@given(
    chunks=st.lists(
        st.one_of(
            st.binary(min_size=1, max_size=300),
            st.builds(lambda b: b + b"\x00", st.binary(min_size=0, max_size=200)),
            frames().map(lambda f: encode_frame(codec.encode(f[0], FUZZ_SEQS[0], f[1]))),
            # a valid frame with one byte flipped
            st.tuples(frames(), st.integers(0, 10_000), st.integers(1, 255)).map(
                lambda t: _flip(encode_frame(codec.encode(t[0][0], FUZZ_SEQS[1], t[0][1])), t[1], t[2])
            ),
        ),
        min_size=1, max_size=6,
    )
)
def test_any_byte_stream_keeps_limits_and_the_firmware_alive(rig, chunks):
    rig.rec.reset()
    for c in chunks:
        rig.ch.send_raw(c)
    rig.sync()
    rig.check_invariants()


@SETTINGS
@given(
    frames_=st.lists(st.tuples(pulse_frames(), st.booleans()), min_size=2, max_size=8),
    start_plain=st.booleans(),
)
def test_pipelined_streams_run_in_order_or_not_at_all(rig, frames_, start_plain):
    """Revision e: a burst of stream frames (up to the window) of which some are lost on the
    way (`dropped`) and some are out of limits. Exactly the frames of the unbroken chain from
    the stream's ordinary first frame run, in order; everything after a lost or refused frame
    is refused (ORDER), applies nothing, and the limits hold throughout."""
    rig.rec.reset()
    rig.sync()  # a READ: the last accepted request
    if not start_plain:
        rig.next_seq()  # a seq never sent: the first stream frame's predecessor did not run
    s0 = rig.next_seq()
    for _ in frames_[1:]:
        rig.next_seq()
    wire, sent, expect_run = [DELIMITER], [], 0
    chain = start_plain
    for k, ((amps, widths, pulse), dropped) in enumerate(frames_):
        active = amps != 0
        bad = bool(np.any(np.abs(amps) > VGS_MAX_MV)) or bool(
            np.any((widths[active] < W_MIN_US) | (widths[active] > W_MAX_US))
        )
        t = MsgType.PULSE_READ if k == 0 and start_plain else MsgType.PULSE_READ | STREAM_BIT
        chain = chain and not dropped and not bad
        expect_run += chain
        if not dropped:
            seq = (s0 + k) % codec.SEQ_MODULO
            wire.append(encode_frame(codec.encode(t, seq, codec.read_bias(1000, 0) + pulse)))
            sent.append(seq)
    before = rig.model.pulse_count
    rig.ch.send_raw(b"".join(wire))
    got = []
    end = time.monotonic() + 5.0
    while len(got) < len(sent) and time.monotonic() < end:
        body = rig.ch.recv(end - time.monotonic())
        if body:
            got.append(codec.decode(body))
    assert [f.seq for f in got] == sent  # one reply each, strictly in arrival order
    ok = [f for f in got if f.type != MsgType.ERROR]
    assert len(ok) == expect_run
    counts = [int.from_bytes(f.payload[:4], "little") for f in ok]
    assert counts == list(range(counts[0], counts[0] + len(ok))) if ok else True
    for f in got[len(ok):]:
        assert codec.parse_error(f.payload).code in (ErrorCode.ORDER, ErrorCode.LIMIT)
    rig.sync()
    assert rig.model.pulse_count - before == expect_run
    rig.tally["stream-frames-run"] = rig.tally.get("stream-frames-run", 0) + expect_run
    rig.check_invariants()


def _flip(b: bytes, pos: int, x: int) -> bytes:
    arr = bytearray(b)
    arr[pos % len(arr)] ^= x
    return bytes(arr)


def test_the_streams_exercised_both_sides(rig):
    """Not vacuous: out-of-limit frames were refused, in-limit ones applied real pulses."""
    t = rig.tally
    assert t.get("refuse-refused", 0) > 50
    assert t.get("any-accepted", 0) > 50
    assert t.get("pulses-applied", 0) > 10
    # 8 when this module runs alone (its examples are derandomized), more in the whole suite
    assert t.get("stream-frames-run", 0) >= 5
    assert "refuse-accepted" not in t


def test_read_gate_bias_stays_inside_the_read_limit(rig):
    """Reads at and beyond the read limit: conversions happen with |gate| <= the limit."""
    rig.rec.reset()
    for vgs in (READ_VGS_MAX_MV, -READ_VGS_MAX_MV, READ_VGS_MAX_MV + 1, 15000, -32768):
        rig.exchange(MsgType.READ, rig.next_seq(), codec.read_bias(1000, vgs))
    rig.sync()
    assert 0 < rig.rec.conversion_gate_max <= LIM.read_vgs_max_abs_v + DAC_LSB_V


@settings(max_examples=4, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(stream=st.lists(frames(), min_size=0, max_size=5),
       vds_mv=st.integers(max(VDS_MIN_MV, 100), VDS_MAX_MV))
def test_silent_host_gets_everything_to_zero_within_the_watchdog(rig, stream, vds_mv):
    for type_, payload, _ in stream:
        rig.exchange(type_, rig.next_seq(), payload)
    rig.sync()
    st_before = codec.parse_status(rig.exchange(MsgType.STATUS, rig.next_seq(), b"").payload)
    # leave the drain biased, then say nothing more
    reply = rig.exchange(MsgType.READ, rig.next_seq(), codec.read_bias(vds_mv, 0))
    assert reply is not None and reply.type == MsgType.READ | 0x80
    with rig.rec.lock:
        t_last, _, v_last = rig.rec.timeline[-1]
    assert abs(v_last - vds_mv / 1e3) < 2e-3
    end = time.monotonic() + 10 * LIM.watchdog_timeout_s  # generous bound on the wall clock
    zero_at = None
    while zero_at is None and time.monotonic() < end:
        time.sleep(0.02)
        with rig.rec.lock:
            for t, g, v in rig.rec.timeline:
                if t > t_last and g == 0.0 and v == 0.0:
                    zero_at = t
                    break
    assert zero_at is not None, "the drain stayed biased after the host went silent"
    # On the firmware's clock (the bridge's time stamps): zeroed within the watchdog timeout,
    # plus the firmware's 1 ms poll and room for a loaded machine delaying the process (the
    # last SPI event comes a little after the frame that fed the watchdog; ~0.50 s is typical).
    assert (zero_at - t_last) * 1e-9 <= LIM.watchdog_timeout_s + 0.1
    st_after = codec.parse_status(rig.exchange(MsgType.STATUS, rig.next_seq(), b"").payload)
    assert st_after.watchdog_trips == st_before.watchdog_trips + 1
    assert not np.any(rig.model.gate_voltages())
