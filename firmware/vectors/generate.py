#!/usr/bin/env python3
"""Writes the wire-protocol test vectors (crc32.json, cobs.json, frames.json, errors.json).

Standard library only, written straight from PROTOCOL.md, so that it is an independent
reference for both the C core and the Python codec. Run: python3 firmware/vectors/generate.py
(`--check` exits 1 if the committed files differ from what it would write).
"""

from __future__ import annotations

import json
import struct
import sys
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
VERSION = 1
ROWS, COLS = 4, 4
N = ROWS * COLS

TYPES = {
    "HELLO": 0x01,
    "INFO": 0x02,
    "SET_VDS": 0x03,
    "PULSE": 0x04,
    "READ": 0x05,
    "PULSE_READ": 0x06,
    "SWEEP": 0x07,
    "STATUS": 0x08,
    "SAFE": 0x09,
    "HEARTBEAT": 0x0A,
    "WAIT": 0x0B,
    "PULSE_READ_UNIFORM": 0x0C,
}
ERROR_TYPE = 0xFF
STREAM_BIT = 0x40  # revision e: the next frame of a pipelined stream (PULSE, PULSE_READ*)
WINDOW = 8  # requests a host may have in flight, announced in HELLO
ERRORS = {
    "FRAMING": 0x01,
    "BAD_CRC": 0x02,
    "BAD_LENGTH": 0x03,
    "VERSION": 0x04,
    "UNKNOWN_TYPE": 0x05,
    "LIMIT": 0x06,
    "BUSY": 0x07,
    "INTERLOCK": 0x08,
    "COMPLIANCE": 0x09,
    "DUTY": 0x0A,
    "ABORTED": 0x0B,
    "BAD_ARG": 0x0C,
    "HARDWARE": 0x0D,
    "ORDER": 0x0E,
}
FIELDS = {
    "none": 0,
    "amplitude": 1,
    "width": 2,
    "vds": 3,
    "read_vgs": 4,
    "sweep_vgs": 5,
    "dwell": 6,
    "cell": 7,
    "duty": 8,
    "current": 9,
    "points": 10,
}
# Limits of boards/sim.toml in wire units.
SIM = dict(
    vgs_max_mv=15000,
    read_vgs_max_mv=10000,
    vds_min_mv=0,
    vds_max_mv=2000,
    width_min_us=1,
    width_max_us=1_000_000,
    compliance_a=1e-3,
    duty_ppm=1_000_000,
    watchdog_ms=500,
    gains=[1e4, 1e6, 1e8, 1e10],
    adc_bits=16,
)
MAX_PAYLOAD = 1024


def cobs_encode(data: bytes) -> bytes:
    out = bytearray()
    block = bytearray()
    for i, b in enumerate(data):
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
                if i == len(data) - 1:
                    # canonical COBS: no empty group after a full block that ends the input
                    return bytes(out)
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(enc):
        code = enc[i]
        if code == 0 or i + code > len(enc):
            raise ValueError("invalid COBS")
        out += enc[i + 1 : i + code]
        i += code
        if code < 255 and i < len(enc):
            out.append(0)
    return bytes(out)


def frame(type_: int, seq: int, payload: bytes, version: int = VERSION) -> bytes:
    head = struct.pack("<BBHH", version, type_, seq, len(payload)) + payload
    return head + struct.pack("<I", zlib.crc32(head))


def wire(decoded: bytes) -> bytes:
    return cobs_encode(decoded) + b"\x00"


def error_payload(code: str, req: int, field: str = "none", index: int = 0xFFFF, value: int = 0) -> bytes:
    return struct.pack("<BBBBHi", ERRORS[code], req, FIELDS[field], 0, index, value)


def pulse_frame(amps: list[int], widths: list[int]) -> bytes:
    return struct.pack(f"<{N}h", *amps) + struct.pack(f"<{N}I", *widths)


def readout(frames: int, currents: list[float], ranges: list[int]) -> bytes:
    return struct.pack(f"<I{N}f{N}B", frames, *currents, *ranges)


def entry(
    name: str, direction: str, tname: str, seq: int, fields: dict, payload: bytes, stream: bool = False
) -> dict:
    t = TYPES[tname] | (0x80 if direction == "reply" else 0) if tname != "ERROR" else ERROR_TYPE
    if stream:
        t |= STREAM_BIT
    dec = frame(t, seq, payload)
    return {
        "name": name,
        "direction": direction,
        "type": t,
        "seq": seq,
        "fields": fields,
        "payload_hex": payload.hex(),
        "frame_hex": dec.hex(),
        "wire_hex": wire(dec).hex(),
    }


def crc_vectors() -> list[dict]:
    cases = [
        ("check_string", b"123456789"),
        ("empty", b""),
        ("one_zero", b"\x00"),
        ("ff_x4", b"\xff" * 4),
        ("ramp_256", bytes(range(256))),
        ("hello_header", struct.pack("<BBHH", 1, 1, 0, 0)),
    ]
    return [{"name": n, "data_hex": d.hex(), "crc": f"{zlib.crc32(d):08x}"} for n, d in cases]


def cobs_vectors() -> list[dict]:
    cases = [
        ("empty", b""),
        ("zero", b"\x00"),
        ("two_zeros", b"\x00\x00"),
        ("one", b"\x11"),
        ("mixed", b"\x11\x22\x00\x33"),
        ("trailing_zero", b"\x11\x00"),
        ("nonzero_253", bytes(range(1, 254))),
        ("nonzero_254", bytes(range(1, 255))),
        ("nonzero_255", bytes(range(1, 256))),
        ("nonzero_254_then_zero", bytes(range(1, 255)) + b"\x00"),
        ("ramp_0_255", bytes(range(256))),
        ("ramp_520", bytes(i % 256 for i in range(520))),
    ]
    out: list[dict] = []
    for n, d in cases:
        enc = cobs_encode(d)
        assert cobs_decode(enc) == d and 0 not in enc
        out.append({"name": n, "decoded_hex": d.hex(), "encoded_hex": enc.hex()})
    for n, enc in [
        ("code_past_end", b"\x05\x11\x22"),
        ("zero_code", b"\x02\x11\x00\x11"),
        ("ff_short", b"\xff" + bytes(range(1, 100))),
    ]:
        out.append({"name": n, "encoded_hex": enc.hex(), "valid": False})
    return out


def frame_vectors() -> list[dict]:
    amps = [-7500, 7500, 0, -15000, 15000, 0, -1, 1, 0, 0, 0, 0, -10000, 10000, 250, -250]
    widths = [100, 100, 0, 1, 1_000_000, 0, 1000, 1000, 0, 0, 0, 0, 100, 65536, 100, 100]
    currents = [
        1e-11,
        1e-9,
        2.5e-7,
        1e-5,
        1e-4,
        -3e-12,
        0.0,
        6.1e-5,
        1.2345e-8,
        3e-10,
        7e-6,
        9.99e-5,
        1e-6,
        5e-11,
        4.2e-9,
        8e-8,
    ]
    ranges = [3, 3 | 0x40, 2, 1, 0, 3 | 0x40, 3 | 0x40, 0, 2, 3, 1, 0 | 0x80, 1, 3, 3, 2]
    gains = SIM["gains"]
    fw, board = b"0.1.0", b"sim"
    # capabilities: VIRTUAL_TIME | PIPELINE; then max_payload, window, reserved, serial
    hello = struct.pack("<BBBBHBBI", 1, ROWS, COLS, 3, MAX_PAYLOAD, WINDOW, 0, 0x4E460001)
    hello += bytes([len(fw)]) + fw + bytes([len(board)]) + board
    info = struct.pack(
        "<HHhhIIfIIBBH",
        SIM["vgs_max_mv"],
        SIM["read_vgs_max_mv"],
        SIM["vds_min_mv"],
        SIM["vds_max_mv"],
        SIM["width_min_us"],
        SIM["width_max_us"],
        SIM["compliance_a"],
        SIM["duty_ppm"],
        SIM["watchdog_ms"],
        len(gains),
        SIM["adc_bits"],
        0,
    )
    info += struct.pack(f"<{len(gains)}f", *gains)
    sweep_pts = [-10000, -5000, 0, 5000, 10000, 5000, 0, -5000, -10000]
    sweep_req = struct.pack("<BBhIH", 0, 0, 1000, 5000, len(sweep_pts))
    sweep_req += struct.pack(f"<{len(sweep_pts)}h", *sweep_pts)
    sweep_cur = [1e-11, 2e-11, 1e-9, 3e-7, 2e-5, 4e-5, 5e-5, 6e-5, 6.5e-5]
    sweep_rng = [3 | 0x40, 3, 3, 2, 1, 1, 1, 1, 1]
    status = struct.pack("<BBBBIIIIIIhHI", 0, 0x02, 0x06, 0, 123456, 42, 1, 3, 7, 2, 1000, 0, 999_000)
    v = [
        entry("hello_request", "request", "HELLO", 0x0000, {}, b""),
        entry(
            "hello_reply",
            "reply",
            "HELLO",
            0x0000,
            {
                "protocol_version": 1,
                "rows": ROWS,
                "cols": COLS,
                "capabilities": 3,
                "max_payload": MAX_PAYLOAD,
                "window": WINDOW,
                "serial": 0x4E460001,
                "firmware_version": "0.1.0",
                "board": "sim",
            },
            hello,
        ),
        entry("info_request", "request", "INFO", 0x0001, {}, b""),
        entry(
            "info_reply",
            "reply",
            "INFO",
            0x0001,
            {
                k: SIM[k]
                for k in (
                    "vgs_max_mv",
                    "read_vgs_max_mv",
                    "vds_min_mv",
                    "vds_max_mv",
                    "width_min_us",
                    "width_max_us",
                    "compliance_a",
                    "duty_ppm",
                    "watchdog_ms",
                    "adc_bits",
                )
            }
            | {"n_gains": len(gains), "gain_ohm": gains},
            info,
        ),
        entry("set_vds_request", "request", "SET_VDS", 0x0002, {"vds_mv": 1000}, struct.pack("<h", 1000)),
        entry("set_vds_reply", "reply", "SET_VDS", 0x0002, {}, b""),
        entry(
            "pulse_request",
            "request",
            "PULSE",
            0x0003,
            {"amp_mv": amps, "width_us": widths},
            pulse_frame(amps, widths),
        ),
        entry(
            "pulse_reply",
            "reply",
            "PULSE",
            0x0003,
            {"frames_applied": 1, "longest_us": 1_000_000},
            struct.pack("<II", 1, 1_000_000),
        ),
        entry(
            "read_request",
            "request",
            "READ",
            0x0004,
            {"vds_mv": 1000, "vgs_mv": 0},
            struct.pack("<hh", 1000, 0),
        ),
        entry(
            "read_reply",
            "reply",
            "READ",
            0x0004,
            {"frames_applied": 1, "current_a": currents, "range": ranges},
            readout(1, currents, ranges),
        ),
        entry(
            "pulse_read_request",
            "request",
            "PULSE_READ",
            0xFFFE,
            {"vds_mv": 1000, "vgs_mv": -500, "amp_mv": amps, "width_us": widths},
            struct.pack("<hh", 1000, -500) + pulse_frame(amps, widths),
        ),
        entry(
            "pulse_read_reply",
            "reply",
            "PULSE_READ",
            0xFFFE,
            {"frames_applied": 70000, "current_a": currents, "range": ranges},
            readout(70000, currents, ranges),
        ),
        entry(
            "sweep_request",
            "request",
            "SWEEP",
            0x0100,
            {"row": 0, "col": 0, "vds_mv": 1000, "dwell_us": 5000, "n": len(sweep_pts), "vgs_mv": sweep_pts},
            sweep_req,
        ),
        entry(
            "sweep_reply",
            "reply",
            "SWEEP",
            0x0100,
            {"current_a": sweep_cur, "range": sweep_rng},
            struct.pack(f"<{len(sweep_cur)}f{len(sweep_rng)}B", *sweep_cur, *sweep_rng),
        ),
        entry("status_request", "request", "STATUS", 0x0101, {}, b""),
        entry(
            "status_reply",
            "reply",
            "STATUS",
            0x0101,
            {
                "state": 0,
                "flags": 2,
                "last_error": 6,
                "uptime_ms": 123456,
                "frames_applied": 42,
                "watchdog_trips": 1,
                "rx_framing_errors": 3,
                "rx_crc_errors": 7,
                "retries_served": 2,
                "vds_mv": 1000,
                "duty_budget_us": 999_000,
            },
            status,
        ),
        entry("safe_request", "request", "SAFE", 0x0102, {}, b""),
        entry("safe_reply", "reply", "SAFE", 0x0102, {}, b""),
        entry("heartbeat_request", "request", "HEARTBEAT", 0x0103, {}, b""),
        entry(
            "heartbeat_reply",
            "reply",
            "HEARTBEAT",
            0x0103,
            {"uptime_ms": 5000, "state": 0, "flags": 0},
            struct.pack("<IBBH", 5000, 0, 0, 0),
        ),
        entry(
            "wait_request",
            "request",
            "WAIT",
            0x0104,
            {"duration_us": 10_000_000_000},
            struct.pack("<Q", 10_000_000_000),
        ),
        entry("wait_reply", "reply", "WAIT", 0x0104, {}, b""),
        entry(
            "pulse_read_uniform_request",
            "request",
            "PULSE_READ_UNIFORM",
            0x0106,
            {"vds_mv": 1000, "vgs_mv": 0, "width_us": 10, "amp_mv": amps},
            struct.pack("<hhI", 1000, 0, 10) + struct.pack(f"<{N}h", *amps),
        ),
        entry(
            "pulse_read_uniform_reply",
            "reply",
            "PULSE_READ_UNIFORM",
            0x0106,
            {"frames_applied": 2, "current_a": currents, "range": ranges},
            readout(2, currents, ranges),
        ),
        entry(
            "pulse_read_uniform_stream_request",
            "request",
            "PULSE_READ_UNIFORM",
            0x0107,
            {"vds_mv": 1000, "vgs_mv": 0, "width_us": 10, "amp_mv": amps},
            struct.pack("<hhI", 1000, 0, 10) + struct.pack(f"<{N}h", *amps),
            stream=True,
        ),
        entry(
            "pulse_read_uniform_stream_reply",
            "reply",
            "PULSE_READ_UNIFORM",
            0x0107,
            {"frames_applied": 3, "current_a": currents, "range": ranges},
            readout(3, currents, ranges),
            stream=True,
        ),
        entry(
            "error_order_reply",
            "reply",
            "ERROR",
            0x0108,
            {
                "code": ERRORS["ORDER"],
                "request_type": TYPES["PULSE_READ_UNIFORM"] | STREAM_BIT,
                "field": FIELDS["none"],
                "index": 0xFFFF,
                "value": 0x0106,
            },
            error_payload("ORDER", TYPES["PULSE_READ_UNIFORM"] | STREAM_BIT, "none", 0xFFFF, 0x0106),
        ),
        entry(
            "error_limit_reply",
            "reply",
            "ERROR",
            0x0105,
            {
                "code": ERRORS["LIMIT"],
                "request_type": TYPES["PULSE"],
                "field": FIELDS["amplitude"],
                "index": 3,
                "value": -15001,
            },
            error_payload("LIMIT", TYPES["PULSE"], "amplitude", 3, -15001),
        ),
    ]
    return v


def error_vectors() -> list[dict]:
    out: list[dict] = []

    def add(
        name: str,
        wire_bytes: bytes,
        seq: int,
        code: str,
        req: int = 0,
        field: str = "none",
        index: int = 0xFFFF,
        value: int = 0,
    ) -> None:
        reply = wire(frame(ERROR_TYPE, seq, error_payload(code, req, field, index, value)))
        out.append({"name": name, "wire_hex": wire_bytes.hex(), "reply_wire_hex": reply.hex()})

    zero_amps, zero_w = [0] * N, [0] * N
    good = frame(TYPES["PULSE"], 9, pulse_frame(zero_amps, zero_w))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x01
    add("bad_crc", wire(bytes(bad_crc)), 0xFFFF, "BAD_CRC")
    add("invalid_cobs", b"\x05\x11\x22\x00", 0xFFFF, "FRAMING")
    add("too_short", wire(b"\x01\x01\x00"), 0xFFFF, "BAD_LENGTH")
    add(
        "bad_version", wire(frame(TYPES["HELLO"], 10, b"", version=2)), 10, "VERSION", TYPES["HELLO"], value=2
    )
    head = struct.pack("<BBHH", 1, TYPES["SET_VDS"], 11, 3) + struct.pack("<h", 1000)
    add(
        "len_field_mismatch",
        wire(head + struct.pack("<I", zlib.crc32(head))),
        11,
        "BAD_LENGTH",
        TYPES["SET_VDS"],
        value=2,
    )
    add("unknown_type", wire(frame(0x42, 12, b"")), 12, "UNKNOWN_TYPE", 0x42, value=0x42)
    add(
        "pulse_short_payload",
        wire(frame(TYPES["PULSE"], 14, b"\x00" * 95)),
        14,
        "BAD_LENGTH",
        TYPES["PULSE"],
        value=95,
    )
    amps = [0] * N
    amps[5] = 15001
    w = [100] * N
    add(
        "pulse_amplitude_over",
        wire(frame(TYPES["PULSE"], 15, pulse_frame(amps, w))),
        15,
        "LIMIT",
        TYPES["PULSE"],
        "amplitude",
        5,
        15001,
    )
    amps = [-7500] * N
    w = [100] * N
    w[7] = 1_000_001
    add(
        "pulse_width_over",
        wire(frame(TYPES["PULSE"], 16, pulse_frame(amps, w))),
        16,
        "LIMIT",
        TYPES["PULSE"],
        "width",
        7,
        1_000_001,
    )
    w = [100] * N
    w[0] = 0
    add(
        "pulse_width_zero_on_active_cell",
        wire(frame(TYPES["PULSE"], 17, pulse_frame(amps, w))),
        17,
        "LIMIT",
        TYPES["PULSE"],
        "width",
        0,
        0,
    )
    add(
        "read_vds_over",
        wire(frame(TYPES["READ"], 18, struct.pack("<hh", 2001, 0))),
        18,
        "LIMIT",
        TYPES["READ"],
        "vds",
        value=2001,
    )
    add(
        "read_vgs_over",
        wire(frame(TYPES["READ"], 19, struct.pack("<hh", 1000, -10001))),
        19,
        "LIMIT",
        TYPES["READ"],
        "read_vgs",
        value=-10001,
    )
    add(
        "set_vds_negative",
        wire(frame(TYPES["SET_VDS"], 20, struct.pack("<h", -1))),
        20,
        "LIMIT",
        TYPES["SET_VDS"],
        "vds",
        value=-1,
    )
    sw = struct.pack("<BBhIH", 4, 0, 1000, 5000, 1) + struct.pack("<h", 0)
    add(
        "sweep_cell_outside",
        wire(frame(TYPES["SWEEP"], 21, sw)),
        21,
        "BAD_ARG",
        TYPES["SWEEP"],
        "cell",
        value=4 * 256 + 0,
    )
    sw = struct.pack("<BBhIH", 0, 0, 1000, 5000, 0)
    add(
        "sweep_no_points",
        wire(frame(TYPES["SWEEP"], 22, sw)),
        22,
        "BAD_ARG",
        TYPES["SWEEP"],
        "points",
        value=0,
    )
    sw = struct.pack("<BBhIH", 0, 0, 1000, 5000, 2) + struct.pack("<h", 0)
    add(
        "sweep_count_mismatch",
        wire(frame(TYPES["SWEEP"], 23, sw)),
        23,
        "BAD_LENGTH",
        TYPES["SWEEP"],
        value=12,
    )
    sw = struct.pack("<BBhIH", 1, 2, 1000, 5000, 3) + struct.pack("<3h", 0, 15000, 15001)
    add(
        "sweep_point_over",
        wire(frame(TYPES["SWEEP"], 24, sw)),
        24,
        "LIMIT",
        TYPES["SWEEP"],
        "sweep_vgs",
        2,
        15001,
    )
    sw = struct.pack("<BBhIH", 1, 2, 1000, 0, 1) + struct.pack("<h", 0)
    add(
        "sweep_dwell_zero", wire(frame(TYPES["SWEEP"], 25, sw)), 25, "LIMIT", TYPES["SWEEP"], "dwell", value=0
    )
    # revision e: a stream frame needs its predecessor (seq - 1) to be the last request the
    # board accepted; a freshly started board has accepted none (value -1)
    stream_t = TYPES["PULSE_READ_UNIFORM"] | STREAM_BIT
    uni = struct.pack("<hhI", 1000, 0, 10) + struct.pack(f"<{N}h", *([-1000] * N))
    add("stream_without_predecessor", wire(frame(stream_t, 26, uni)), 26, "ORDER", stream_t, value=-1)
    # the stream bit exists only on the pulse requests
    read_t = TYPES["READ"] | STREAM_BIT
    add(
        "stream_bit_on_read",
        wire(frame(read_t, 27, struct.pack("<hh", 1000, 0))),
        27,
        "UNKNOWN_TYPE",
        read_t,
        value=read_t,
    )
    return out


C_HEADER = HERE.parent / "core" / "tests" / "nf_vectors.h"


def _c_str(hex_text: str | None) -> str:
    return "0" if hex_text is None else f'"{hex_text}"'


def render_c_header() -> str:
    """The committed JSON vectors as C tables (hex strings; the tests decode them)."""
    load = {
        n: json.loads((HERE / n).read_text())["vectors"]
        for n in ("crc32.json", "cobs.json", "frames.json", "errors.json")
    }
    out = [
        "/* Generated from the JSON files in firmware/vectors by firmware/vectors/generate.py."
        " Do not edit. */",
        "#ifndef NF_VECTORS_H",
        "#define NF_VECTORS_H",
        "",
        "#include <stdbool.h>",
        "#include <stdint.h>",
        "",
        "struct nf_vec_crc { const char *name; const char *data_hex; uint32_t crc; };",
        "struct nf_vec_cobs { const char *name; const char *decoded_hex; const char *encoded_hex;"
        " bool valid; };",
        "struct nf_vec_frame { const char *name; bool reply; uint8_t type; uint16_t seq;"
        " const char *payload_hex; const char *frame_hex; const char *wire_hex; };",
        "struct nf_vec_error { const char *name; const char *wire_hex; const char *reply_wire_hex; };",
        "",
    ]
    out.append("static const struct nf_vec_crc nf_vec_crc[] = {")
    out += [f'    {{"{v["name"]}", {_c_str(v["data_hex"])}, 0x{v["crc"]}u}},' for v in load["crc32.json"]]
    out += ["};", "", "static const struct nf_vec_cobs nf_vec_cobs[] = {"]
    out += [
        f'    {{"{v["name"]}", {_c_str(v.get("decoded_hex"))}, {_c_str(v["encoded_hex"])}, '
        f"{'false' if v.get('valid') is False else 'true'}}},"
        for v in load["cobs.json"]
    ]
    out += ["};", "", "static const struct nf_vec_frame nf_vec_frames[] = {"]
    out += [
        f'    {{"{v["name"]}", {"true" if v["direction"] == "reply" else "false"}, {v["type"]}u, '
        f"{v['seq']}u, {_c_str(v['payload_hex'])}, {_c_str(v['frame_hex'])}, "
        f"{_c_str(v['wire_hex'])}}},"
        for v in load["frames.json"]
    ]
    out += ["};", "", "static const struct nf_vec_error nf_vec_errors[] = {"]
    out += [
        f'    {{"{v["name"]}", {_c_str(v["wire_hex"])}, {_c_str(v["reply_wire_hex"])}}},'
        for v in load["errors.json"]
    ]
    out += [
        "};",
        "",
        "#define NF_VEC_COUNT(a) (sizeof(a) / sizeof((a)[0]))",
        "",
        "#endif /* NF_VECTORS_H */",
        "",
    ]
    return "\n".join(out)


def write_all(check: bool) -> int:
    files = {
        "crc32.json": ("CRC-32/ISO-HDLC (zlib) values, PROTOCOL.md section 2.", crc_vectors()),
        "cobs.json": ("COBS encodings without the 0x00 delimiter, PROTOCOL.md section 1.", cobs_vectors()),
        "frames.json": (
            "One request and one reply of every message type on a 4x4 board, PROTOCOL.md section 4.",
            frame_vectors(),
        ),
        "errors.json": (
            "Requests a 4x4 board with the sim limits must refuse, with the exact "
            "ERROR reply it sends when idle, PROTOCOL.md sections 2 and 5.",
            error_vectors(),
        ),
    }
    stale = 0
    for name, (desc, vectors) in files.items():
        text = json.dumps({"description": desc, "vectors": vectors}, indent=1) + "\n"
        path = HERE / name
        if check:
            if not path.exists() or path.read_text() != text:
                print(f"{name} is out of date", file=sys.stderr)
                stale += 1
        else:
            path.write_text(text)
    header = render_c_header()
    if check:
        if not C_HEADER.exists() or C_HEADER.read_text() != header:
            print(f"{C_HEADER.name} is out of date", file=sys.stderr)
            stale += 1
    else:
        C_HEADER.write_text(header)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(write_all("--check" in sys.argv))
