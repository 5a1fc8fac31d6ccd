#!/usr/bin/env python3
"""Firmware-side cost of a pulse-and-read frame, printed as JSON.

1. `core`: the C core alone (fake hardware layer, no link): ns per frame for a new
   pulse-and-read (including building its request), a retry answered from the cache, a read,
   and a corrupted frame (median of batches; `make -C firmware bench`).
2. `host_port`: the host-port firmware on a pty with the simulated chip behind the analog
   bridge, driven with raw protocol frames (no driver codec): round trips per second and the
   firmware process's CPU time per frame (from /proc), medians over runs, side by side with the
   CPU the client + bridge process spent per frame.

    python scripts/bench_firmware_core.py [--frames 2000] [--runs 3]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

import serial

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "firmware"
sys.path.insert(0, str(REPO))

from neuroflow_hil.firmware.emulate import emulation  # noqa: E402

_spec = importlib.util.spec_from_file_location("nf_vectors", FIRMWARE / "vectors" / "generate.py")
assert _spec and _spec.loader
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)
N = 16
TICK = os.sysconf("SC_CLK_TCK")


def core_bench() -> dict:
    res = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "bench"], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"error: make -C firmware bench failed: {res.stderr.strip()[-500:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime


def round_trips(port: serial.SerialBase, frames: int, seq0: int) -> None:
    amps = [(-7500 if k % 2 else 7500) for k in range(N)]
    buf = b""
    for i in range(frames):
        sign = 1 if i % 2 else -1
        payload = struct.pack("<hh", 1000, 0) + ref.pulse_frame([sign * a for a in amps], [100] * N)
        port.write(b"\x00" + ref.wire(ref.frame(0x06, (seq0 + i) % 0xFFFF, payload)))
        while b"\x00" not in buf:
            buf += port.read(max(1, port.in_waiting))
        _, buf = buf.split(b"\x00", 1)


def host_port_bench(frames: int, runs: int) -> dict:
    rates, fw_cpu_us, client_cpu_us = [], [], []
    with emulation(kind="host", seed=1) as em, serial.serial_for_url(em.url, timeout=1.0) as port:
        round_trips(port, 100, 0)  # warm up
        for r in range(runs):
            fw0, me0, t0 = proc_cpu_s(em.pid), time.process_time(), time.perf_counter()
            round_trips(port, frames, 1000 + r * frames)
            dt = time.perf_counter() - t0
            rates.append(frames / dt)
            fw_cpu_us.append((proc_cpu_s(em.pid) - fw0) / frames * 1e6)
            client_cpu_us.append((time.process_time() - me0) / frames * 1e6)
    return {
        "frames_per_run": frames,
        "runs": runs,
        "pulse_read_round_trips_per_s": round(statistics.median(rates), 1),
        "firmware_cpu_us_per_frame": round(statistics.median(fw_cpu_us), 1),
        "client_and_bridge_cpu_us_per_frame": round(statistics.median(client_cpu_us), 1),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    if args.frames < 1 or args.runs < 1:
        print("error: --frames and --runs must be at least 1", file=sys.stderr)
        return 2
    out = {"core": core_bench(), "host_port": host_port_bench(args.frames, args.runs)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
