#!/usr/bin/env python3
"""Host-to-firmware link: pulse-and-read round trips per second and host CPU per frame (JSON).

Runs `McuChip.pulse_and_read` (host-side limit checks, codec, framing, one round trip) against
the host-port firmware over a pty and against the firmware under QEMU over TCP. The analog
bridge runs in its own process, so `time.process_time()` counts only the driver's CPU. Each
target is measured in `--runs` runs of `--frames` frames; the JSON gives the medians.
`heartbeat_*` is the same for HEARTBEAT requests, which the firmware answers without touching
the analog side: the cost of the link itself, without the (emulated) pulse and conversion.

    .venv/bin/python scripts/bench_link.py [--frames 2000] [--runs 5] [--only pty|qemu]
    .venv/bin/python scripts/bench_link.py --chip serial:///dev/ttyACM0   # a real board

Targets: >= 5000 frames/s over the pty, >= 500 frames/s under QEMU, <= 50 us CPU per frame.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np
from tqdm import tqdm

from neuroflow_hil import open_chip
from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.protocol.codec import MsgType

TARGETS = {
    "pty": {"frames_per_s": 5000.0, "cpu_us_per_frame": 50.0},
    "qemu": {"frames_per_s": 500.0, "cpu_us_per_frame": 50.0},
}


def _url(em_url: str) -> str:
    return em_url if "://" in em_url else f"serial://{em_url}"


def measure(kind: str, frames: int, runs: int) -> dict:
    emu = "host" if kind == "pty" else "qemu"
    with emulation(kind=emu, seed=1, bridge_process=True) as em:
        res = measure_url(_url(em.url), frames, runs)
    res["link"] = "pty (host-port firmware)" if kind == "pty" else "TCP (firmware under QEMU)"
    t = TARGETS[kind]
    res["meets_frames_per_s"] = res["frames_per_s_median"] >= t["frames_per_s"]
    res["meets_cpu_per_frame"] = res["cpu_us_per_frame_median"] <= t["cpu_us_per_frame"]
    return res


def measure_url(url: str, frames: int, runs: int) -> dict:
    rng = np.random.default_rng(0)
    sep = "&" if "?" in url else "?"
    with open_chip(url + sep + "heartbeat=0") as chip:
        # small alternating pulses, every cell active, as in the vision loop
        amps = [rng.uniform(0.5, 2.0, chip.shape) * s for s in (1, -1) * 4]
        for a in amps:
            chip.pulse_and_read(a, 1e-5)  # warm-up
        rates, cpus = [], []
        for _ in tqdm(range(runs), desc=f"pulse_and_read {url}", unit="run", leave=False):
            t0, c0 = time.perf_counter(), time.process_time()
            for k in range(frames):
                chip.pulse_and_read(amps[k & 7], 1e-5)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            rates.append(frames / wall)
            cpus.append(cpu / frames * 1e6)
        hb_rates, hb_cpus = [], []
        request = chip.client.request
        for _ in tqdm(range(runs), desc=f"heartbeat {url}", unit="run", leave=False):
            t0, c0 = time.perf_counter(), time.process_time()
            for _k in range(frames):
                request(MsgType.HEARTBEAT, reply_len=8)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            hb_rates.append(frames / wall)
            hb_cpus.append(cpu / frames * 1e6)
        stats = chip.client.stats
        status = chip.status()
    return {
        "url": url,
        "frames_per_run": frames,
        "runs": runs,
        "frames_per_s_median": round(statistics.median(rates), 1),
        "frames_per_s_runs": [round(r, 1) for r in rates],
        "cpu_us_per_frame_median": round(statistics.median(cpus), 2),
        "cpu_us_per_frame_runs": [round(c, 2) for c in cpus],
        "heartbeat_per_s_median": round(statistics.median(hb_rates), 1),
        "heartbeat_cpu_us_median": round(statistics.median(hb_cpus), 2),
        "retries": stats.sends - stats.requests,
        "firmware_frames_applied": status.frames_applied,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--only", choices=("pty", "qemu"))
    ap.add_argument("--chip", help="measure this chip URL instead (e.g. a real board)")
    args = ap.parse_args()
    out: dict = {"targets": TARGETS}
    if args.chip:
        out["chip"] = measure_url(args.chip, args.frames, args.runs)
    else:
        for kind in [args.only] if args.only else ["pty", "qemu"]:
            out[kind] = measure(kind, args.frames, args.runs)
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
