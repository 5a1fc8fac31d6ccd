"""The Python codec against firmware/vectors/*.json, byte for byte (the C core checks the same
files)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cobs import cobs

from neuroflow_hil.protocol import codec
from neuroflow_hil.protocol.codec import MsgType
from neuroflow_hil.protocol.framing import decode_frame, encode_frame

VECTORS = Path(__file__).resolve().parent.parent / "firmware" / "vectors"


def _load(name: str) -> list[dict]:
    return json.loads((VECTORS / f"{name}.json").read_text())["vectors"]


def _ids(vectors: list[dict]) -> list[str]:
    return [v["name"] for v in vectors]


CRC = _load("crc32")
COBS = _load("cobs")
FRAMES = _load("frames")
ERRORS = _load("errors")


@pytest.mark.parametrize("v", CRC, ids=_ids(CRC))
def test_crc32(v):
    assert codec.crc32(bytes.fromhex(v["data_hex"])) == int(v["crc"], 16)


@pytest.mark.parametrize("v", COBS, ids=_ids(COBS))
def test_cobs(v):
    encoded = bytes.fromhex(v["encoded_hex"])
    if v.get("valid", True) is False:
        with pytest.raises(cobs.DecodeError):
            decode_frame(encoded)
        return
    decoded = bytes.fromhex(v["decoded_hex"])
    assert encode_frame(decoded) == encoded + b"\x00"
    assert decode_frame(encoded) == decoded


def _request_payload(t: int, f: dict) -> bytes:
    if t in (MsgType.HELLO, MsgType.INFO, MsgType.STATUS, MsgType.SAFE, MsgType.HEARTBEAT):
        assert f == {}
        return b""
    if t == MsgType.SET_VDS:
        return codec.set_vds(f["vds_mv"])
    if t == MsgType.PULSE:
        return codec.pulse_frame(np.array(f["amp_mv"]), np.array(f["width_us"]))
    if t == MsgType.READ:
        return codec.read_bias(f["vds_mv"], f["vgs_mv"])
    if t == MsgType.PULSE_READ:
        return codec.read_bias(f["vds_mv"], f["vgs_mv"]) + codec.pulse_frame(
            np.array(f["amp_mv"]), np.array(f["width_us"])
        )
    if t == MsgType.PULSE_READ_UNIFORM:
        return codec.pulse_read_uniform(
            f["vds_mv"], f["vgs_mv"], f["width_us"], np.array(f["amp_mv"])
        )
    if t == MsgType.SWEEP:
        assert f["n"] == len(f["vgs_mv"])
        return codec.sweep(f["row"], f["col"], f["vds_mv"], f["dwell_us"], np.array(f["vgs_mv"]))
    if t == MsgType.WAIT:
        return codec.wait(f["duration_us"])
    raise AssertionError(f"no request builder for type {t:#x}")


def _check_reply_fields(t: int, payload: bytes, f: dict) -> None:
    n = 16  # the vectors describe a 4x4 board
    if t == MsgType.HELLO | 0x80:
        h = codec.parse_hello(payload)
        assert {k: getattr(h, k) for k in f} == f
    elif t == MsgType.INFO | 0x80:
        i = codec.parse_info(payload)
        for k, want in f.items():
            if k == "n_gains":
                assert len(i.gain_ohm) == want
            elif k == "gain_ohm":
                np.testing.assert_allclose(i.gain_ohm, want, rtol=1e-7)
            elif k == "compliance_a":
                assert i.compliance_a == pytest.approx(want, rel=1e-7)
            else:
                assert getattr(i, k) == want, k
    elif t in (MsgType.READ | 0x80, MsgType.PULSE_READ | 0x80, MsgType.PULSE_READ_UNIFORM | 0x80):
        r = codec.parse_readout(payload, n)
        assert r.frames_applied == f["frames_applied"]
        np.testing.assert_array_equal(r.current_a, np.float32(f["current_a"]).astype(np.float64))
        assert r.range.tolist() == f["range"]
    elif t == MsgType.PULSE | 0x80:
        p = codec.parse_pulse_reply(payload)
        assert (p.frames_applied, p.longest_us) == (f["frames_applied"], f["longest_us"])
    elif t == MsgType.SWEEP | 0x80:
        cur, rng = codec.parse_sweep_reply(payload, len(f["current_a"]))
        np.testing.assert_array_equal(cur, np.float32(f["current_a"]).astype(np.float64))
        assert rng.tolist() == f["range"]
    elif t == MsgType.STATUS | 0x80:
        s = codec.parse_status(payload)
        assert {k: getattr(s, k) for k in f} == f
    elif t == MsgType.HEARTBEAT | 0x80:
        h = codec.parse_heartbeat(payload)
        assert {k: getattr(h, k) for k in f} == f
    elif t == MsgType.ERROR:
        e = codec.parse_error(payload)
        assert {k: getattr(e, k) for k in f} == f
        assert codec.error_payload(e) == payload
    else:
        assert f == {} and payload == b"", t


@pytest.mark.parametrize("v", FRAMES, ids=_ids(FRAMES))
def test_frames(v):
    t, seq = v["type"], v["seq"]
    payload = bytes.fromhex(v["payload_hex"])
    frame = bytes.fromhex(v["frame_hex"])
    wire = bytes.fromhex(v["wire_hex"])
    base = t & ~codec.STREAM_BIT if t != MsgType.ERROR else t  # revision e stream frames
    if v["direction"] == "request":
        assert _request_payload(base, v["fields"]) == payload
    else:
        _check_reply_fields(base, payload, v["fields"])
    assert codec.encode(t, seq, payload) == frame
    assert encode_frame(frame) == wire
    got = codec.decode(decode_frame(wire[:-1]))
    assert (got.type, got.seq, got.payload) == (t, seq, payload)


@pytest.mark.parametrize("v", ERRORS, ids=_ids(ERRORS))
def test_error_replies_decode(v):
    reply = codec.decode(decode_frame(bytes.fromhex(v["reply_wire_hex"])[:-1]))
    assert reply.type == MsgType.ERROR
    err = codec.parse_error(reply.payload)
    assert err.code in set(codec.ErrorCode)
    if err.code in (codec.ErrorCode.FRAMING, codec.ErrorCode.BAD_CRC):
        assert reply.seq == codec.SEQ_UNTRUSTED


def test_decoder_rejects_what_the_firmware_rejects():
    good = codec.encode(MsgType.HELLO, 7)
    with pytest.raises(codec.FrameError, match="CRC"):
        codec.decode(good[:-1] + bytes([good[-1] ^ 1]))
    with pytest.raises(codec.FrameError, match="shorter"):
        codec.decode(good[:9])
    bad_len = bytearray(codec.encode(MsgType.HELLO, 7, b"ab"))
    bad_len[4] = 3
    bad_len[-4:] = codec.crc32(bytes(bad_len[:-4])).to_bytes(4, "little")
    with pytest.raises(codec.FrameError, match="length"):
        codec.decode(bytes(bad_len))
    v2 = bytearray(good)
    v2[0] = 2
    v2[-4:] = codec.crc32(bytes(v2[:-4])).to_bytes(4, "little")
    with pytest.raises(codec.FrameError, match="version"):
        codec.decode(bytes(v2))


def test_sequence_numbers_skip_the_reserved_value():
    assert codec.next_seq(0xFFFE) == 0
    assert codec.next_seq(5) == 6


def test_decoder_accepts_the_non_canonical_trailing_group():
    """PROTOCOL.md section 1: a 254-byte block that ends the input may carry an empty `01`."""
    data = bytes(range(1, 255))
    canonical = bytes.fromhex(next(v for v in COBS if v["name"] == "nonzero_254")["encoded_hex"])
    assert decode_frame(canonical) == data
    assert decode_frame(canonical + b"\x01") == data
