#!/usr/bin/env python3
"""Where an emulated board's time goes (JSON): round trips per second of raw protocol frames
against the firmware under QEMU and the host-port firmware, each with the analog bridge in its
own process, plus the bridge's own cost per frame.

- `heartbeat`: the link and the firmware's dispatcher only (no analog traffic);
- `read`: one conversion, i.e. one batched bridge round trip (BUSY + both AD7606);
- `pulse_read`: the PULSE_READ vector frame (10 pulsed cells, 6 widths) with V_gs = 0 reads;
- `bridge_us_per_frame`: CPU of the in-process bridge per pulse_read frame (host port);
- `bridge_per_frame`: the bridge per `McuChip.pulse_and_read` frame of the vision loop (every
  cell pulsed, alternating amplitudes, one width: PULSE_READ_UNIFORM) on the host port: the
  bridge thread's own CPU (median of the runs) and its traffic per frame — bridge frames from
  the firmware, answer frames back, bytes each way, receive and send calls.

    .venv/bin/python scripts/bench_emulated_board.py [--frames 300] [--runs 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import statistics
import struct
import time
import zlib
from pathlib import Path

import numpy as np
from cobs import cobs

from neuroflow_hil import open_chip
from neuroflow_hil.firmware.emulate import emulation

VECTORS = {
    v["name"]: v
    for v in json.loads(
        (Path(__file__).resolve().parent.parent / "firmware/vectors/frames.json").read_text()
    )["vectors"]
}


def _frame(msg_type: int, seq: int, payload: bytes) -> bytes:
    body = struct.pack("<BBHH", 1, msg_type, seq, len(payload)) + payload
    return b"\x00" + cobs.encode(body + struct.pack("<I", zlib.crc32(body))) + b"\x00"


def _cases() -> list[tuple[str, int, bytes]]:
    pulse_read = bytearray.fromhex(VECTORS["pulse_read_request"]["payload_hex"])
    pulse_read[2:4] = b"\x00\x00"  # read at V_gs = 0
    return [
        ("heartbeat", 10, b""),
        ("read", 5, bytes.fromhex(VECTORS["read_request"]["payload_hex"])),
        ("pulse_read", 6, bytes(pulse_read)),
    ]


class _Link:
    def __init__(self, url: str) -> None:
        if url.startswith("socket://"):
            host, port = url.removeprefix("socket://").split(":")
            self.sock = socket.create_connection((host, int(port)))
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.write, self.read = self.sock.sendall, lambda: self.sock.recv(65536)
        else:
            fd = os.open(url, os.O_RDWR | os.O_NOCTTY)
            self.write, self.read = (lambda b: os.write(fd, b)), (lambda: os.read(fd, 65536))

    def round_trip(self, data: bytes) -> bytes:
        self.write(data)
        buf = b""
        while len(buf) < 3 or not buf.endswith(b"\x00"):
            buf += self.read()
        return buf


def _rates(link: _Link, frames: int, runs: int, seq0: int) -> dict:
    out = {}
    seq = seq0
    for name, msg_type, payload in _cases():
        per_run = []
        for _ in range(runs):
            t0 = time.perf_counter()
            for _ in range(frames):
                seq = (seq + 1) & 0xFFFF
                link.round_trip(_frame(msg_type, seq, payload))
            per_run.append(frames / (time.perf_counter() - t0))
        out[f"{name}_per_s_median"] = round(statistics.median(per_run), 1)
        out[f"{name}_per_s_runs"] = [round(r, 1) for r in per_run]
    return out


def _bridge_cost(frames: int) -> float:
    """CPU seconds the in-process bridge thread spends per pulse_read frame (host port)."""
    name, msg_type, payload = _cases()[2]
    with emulation("host", seed=1) as em:
        link = _Link(em.url)
        link.round_trip(b"\x00" + bytes.fromhex(VECTORS["hello_request"]["wire_hex"]))
        t_thread = time.thread_time  # the bridge runs in another thread: measure the process
        c0, w0 = time.process_time(), t_thread()
        for i in range(frames):
            link.round_trip(_frame(msg_type, (i + 100) & 0xFFFF, payload))
        own = t_thread() - w0  # this thread's share, taken out below
        return ((time.process_time() - c0) - own) / frames


def _bridge_per_frame(frames: int, runs: int) -> dict:
    """The in-process bridge's thread CPU and traffic per pulse-and-read frame (host port)."""
    rng = np.random.default_rng(0)
    with emulation("host", seed=1) as em, open_chip(f"serial://{em.url}?heartbeat=0") as chip:
        bridge = em.bridge
        clock = time.pthread_getcpuclockid(bridge._thread.ident)  # the bridge thread alone
        amps = [rng.uniform(0.5, 2.0, chip.shape) * s for s in (1, -1) * 4]
        for a in amps:
            chip.pulse_and_read(a, 1e-5)  # warm-up
        cpu_us, traffic = [], []
        for _ in range(runs):
            c0, t0 = time.clock_gettime(clock), dataclasses.replace(bridge.traffic)
            for k in range(frames):
                chip.pulse_and_read(amps[k & 7], 1e-5)
            cpu_us.append((time.clock_gettime(clock) - c0) / frames * 1e6)
            t1 = bridge.traffic
            traffic.append({f.name: (getattr(t1, f.name) - getattr(t0, f.name)) / frames
                            for f in dataclasses.fields(t1)})
    out = {"cpu_us_median": round(statistics.median(cpu_us), 1),
           "cpu_us_runs": [round(c, 1) for c in cpu_us]}
    out |= {k: round(statistics.median(t[k] for t in traffic), 2) for k in traffic[0]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    result: dict = {"frames_per_run": args.frames, "runs": args.runs,
                    "load_average_1min": round(os.getloadavg()[0], 2)}
    for kind in ("qemu", "host"):
        with emulation(kind, seed=1, bridge_process=True) as em:
            link = _Link(em.url)
            link.round_trip(b"\x00" + bytes.fromhex(VECTORS["hello_request"]["wire_hex"]))
            result[kind] = _rates(link, args.frames, args.runs, seq0=1000)
    result["bridge_us_per_frame"] = round(_bridge_cost(args.frames) * 1e6, 1)
    result["bridge_per_frame"] = _bridge_per_frame(max(args.frames, 1000), args.runs)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
