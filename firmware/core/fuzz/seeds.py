#!/usr/bin/env python3
"""Writes the fuzzer's seed corpus from the protocol vectors: every request and error vector
as a raw stream (mode byte 0x00), and every request as a structured record (mode byte 0x01),
plus a few sessions (hello, pulse-and-read, its retry, a sweep, safe).

    python3 seeds.py VECTORS_DIR OUT_DIR
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path


def main(vectors: Path, out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    frames = json.loads((vectors / "frames.json").read_text())["vectors"]
    errors = json.loads((vectors / "errors.json").read_text())["vectors"]
    requests = [v for v in frames if v["direction"] == "request"]
    seeds: dict[str, bytes] = {}
    for v in requests:
        seeds[f"raw_{v['name']}"] = b"\x00" + bytes.fromhex(v["wire_hex"])
        payload = bytes.fromhex(v["payload_hex"])
        seeds[f"rec_{v['name']}"] = b"\x01" + struct.pack("<BHH", v["type"], v["seq"], len(payload)) + payload
    for v in errors:
        seeds[f"raw_err_{v['name']}"] = b"\x00" + bytes.fromhex(v["wire_hex"])
    by_name = {v["name"]: v for v in requests}
    session = ["hello_request", "pulse_read_request", "pulse_read_request", "sweep_request", "safe_request"]
    seeds["raw_session"] = b"\x00" + b"".join(bytes.fromhex(by_name[n]["wire_hex"]) for n in session)
    rec = b"\x01"
    for n in session + ["pulse_request", "read_request", "status_request", "wait_request"]:
        v = by_name[n]
        payload = bytes.fromhex(v["payload_hex"])
        rec += struct.pack("<BHH", v["type"], v["seq"], len(payload)) + payload
    seeds["rec_session"] = rec
    for name, data in seeds.items():
        (out / name).write_bytes(data)
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: seeds.py VECTORS_DIR OUT_DIR", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
