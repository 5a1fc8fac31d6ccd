#!/usr/bin/env python3
"""Host-to-firmware link: pulse-and-read round trips per second and CPU per frame (JSON).

Runs `McuChip.pulse_and_read` (host-side limit checks, codec, framing, one round trip) and
`McuChip.pulse_and_read_many` against the emulated boards:

- `pty`: the host-port firmware over a pty, its analog bridge in a process of its own;
- `pty-inproc`: the same firmware over the pty, built as a library with the analog bridge in
  the firmware's process (no firmware-to-bridge socket; its firmware CPU includes the bridge);
- `qemu`: the firmware under QEMU on its UART over TCP (one emulator trip per received byte);
- `qemu-eth`: the same firmware on the emulated Ethernet controller over a Unix socket (one
  frame per packet), the bridge on semihosting pipes;
- `qemu-eth-tcp`: the Ethernet link on QEMU's TCP backend, where `pulse_and_read_many` keeps
  one frame in flight (QEMU's TCP sockets delay a reply sent behind an unacknowledged one).

Where the bridge runs in its own process, `time.process_time()` counts only the driver's CPU;
the firmware's and the bridge's CPU come from /proc (`*_cpu_us_per_frame`). Each target is
measured in `--runs` runs of `--frames` frames; the JSON gives the medians.

Three ways of sending the same frames are measured side by side, run for run interleaved:
`pipelined` (`pulse_and_read_many`: PULSE_READ_UNIFORM frames with up to the firmware's
window in flight, protocol revision e), and stop-and-wait `pulse_and_read` calls with
`uniform` (PULSE_READ_UNIFORM, one width for every cell, what a single call sends) and
`per_cell` (PULSE_READ with a width per cell, the message before protocol revision d). Each
reports frames/s, the driver's CPU per frame (`cpu_us_per_frame_*`), the firmware's and the
bridge's. `meets_*` are judged on the pipelined figures; the stop-and-wait ones stand beside
them.
`heartbeat_*` is HEARTBEAT requests, which the firmware answers without touching the analog
side: the cost of the link itself, without the (emulated) pulse and conversion.

    .venv/bin/python scripts/bench_link.py [--frames 2000] [--runs 5]
        [--only pty|pty-inproc|qemu|qemu-eth|qemu-eth-tcp]
    .venv/bin/python scripts/bench_link.py --chip serial:///dev/ttyACM0   # a real board

Targets: >= 5000 frames/s over the pty, >= 500 frames/s under QEMU, <= 50 us CPU per frame
(judged on `pipelined`).
"""

from __future__ import annotations

import argparse
import json
import os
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
    "pty-inproc": {"frames_per_s": 5000.0, "cpu_us_per_frame": 50.0},
    "qemu": {"frames_per_s": 500.0, "cpu_us_per_frame": 50.0},
    "qemu-eth": {"frames_per_s": 500.0, "cpu_us_per_frame": 50.0},
    "qemu-eth-tcp": {"frames_per_s": 500.0, "cpu_us_per_frame": 50.0},
}
LINKS = {
    "pty": "pty (host-port firmware)",
    "pty-inproc": "pty (host-port firmware, analog bridge in the firmware's process)",
    "qemu": "TCP (firmware under QEMU, UART)",
    "qemu-eth": "Unix socket (firmware under QEMU, emulated Ethernet)",
    "qemu-eth-tcp": "TCP (firmware under QEMU, emulated Ethernet; one frame in flight)",
}
_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _url(em_url: str) -> str:
    return em_url if "://" in em_url else f"serial://{em_url}"


def _proc_cpu_s(pid: int | None) -> float:
    """User + system CPU of a process (and its reaped children), seconds; NaN if unknown."""
    if pid is None:
        return float("nan")
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return sum(int(x) for x in fields[11:15]) * _TICK_S


def measure(kind: str, frames: int, runs: int) -> dict:
    emu = "host" if kind.startswith("pty") else "qemu"
    link = {"qemu-eth": "eth", "qemu-eth-tcp": "eth-tcp"}.get(kind, "uart")
    inproc = kind == "pty-inproc"
    with emulation(kind=emu, seed=1, bridge_process=not inproc, link=link,
                   bridge_inproc=inproc) as em:
        res = measure_url(_url(em.url), frames, runs, em.pid, em.bridge_pid)
    res["link"] = LINKS[kind]
    t = TARGETS[kind]
    best = res["pipelined"]
    res["meets_frames_per_s"] = best["frames_per_s_median"] >= t["frames_per_s"]
    res["meets_cpu_per_frame"] = best["cpu_us_per_frame_median"] <= t["cpu_us_per_frame"]
    return res


def _median(xs: list[float], nd: int = 2) -> float:
    return round(statistics.median(xs), nd)


def measure_url(
    url: str, frames: int, runs: int, fw_pid: int | None = None, bridge_pid: int | None = None
) -> dict:
    rng = np.random.default_rng(0)
    sep = "&" if "?" in url else "?"
    variants = ("pipelined", "uniform", "per_cell")
    with open_chip(url + sep + "heartbeat=0") as chip:
        # small alternating pulses, every cell active, as in the vision loop
        amps = [rng.uniform(0.5, 2.0, chip.shape) * s for s in (1, -1) * 4]
        for a in amps:
            chip.pulse_and_read(a, 1e-5)  # warm-up
        stream = np.stack([amps[k & 7] for k in range(frames)])
        chip.pulse_and_read_many(stream[:64], 1e-5)
        per: dict[str, dict[str, list[float]]] = {
            v: {"rate": [], "cpu": [], "fw": [], "bridge": []} for v in variants
        }
        for _ in tqdm(range(runs), desc=f"pulse_and_read {url}", unit="run", leave=False):
            for v in variants:
                chip.uniform_pulse_read = v != "per_cell"
                f0, b0 = _proc_cpu_s(fw_pid), _proc_cpu_s(bridge_pid)
                t0, c0 = time.perf_counter(), time.process_time()
                if v == "pipelined":
                    chip.pulse_and_read_many(stream, 1e-5)
                else:
                    for k in range(frames):
                        chip.pulse_and_read(amps[k & 7], 1e-5)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                m = per[v]
                m["rate"].append(frames / wall)
                m["cpu"].append(cpu / frames * 1e6)
                m["fw"].append((_proc_cpu_s(fw_pid) - f0) / frames * 1e6)
                m["bridge"].append((_proc_cpu_s(bridge_pid) - b0) / frames * 1e6)
        chip.uniform_pulse_read = True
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
        window = getattr(chip, "window", 1)
    out: dict = {"url": url, "frames_per_run": frames, "runs": runs}
    for v in variants:
        m = per[v]
        out[v] = {
            "frames_per_s_median": _median(m["rate"], 1),
            "frames_per_s_runs": [round(r, 1) for r in m["rate"]],
            "cpu_us_per_frame_median": _median(m["cpu"]),
            "cpu_us_per_frame_runs": [round(c, 2) for c in m["cpu"]],
            # /proc counts in clock ticks (10 ms): medians of runs of a few seconds
            "firmware_cpu_us_per_frame_median": _median(m["fw"], 1),
            "bridge_cpu_us_per_frame_median": _median(m["bridge"], 1),
        }
    out["uniform_vs_per_cell_speedup"] = round(
        out["uniform"]["frames_per_s_median"] / out["per_cell"]["frames_per_s_median"], 3
    )
    out["pipelined_vs_stop_and_wait_speedup"] = round(
        out["pipelined"]["frames_per_s_median"] / out["uniform"]["frames_per_s_median"], 3
    )
    out["window"] = window
    out |= {
        "heartbeat_per_s_median": _median(hb_rates, 1),
        "heartbeat_cpu_us_median": _median(hb_cpus),
        "retries": stats.sends - stats.requests,
        "firmware_frames_applied": status.frames_applied,
    }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--only", choices=tuple(TARGETS))
    ap.add_argument("--chip", help="measure this chip URL instead (e.g. a real board)")
    args = ap.parse_args()
    out: dict = {"targets": TARGETS}
    if args.chip:
        out["chip"] = measure_url(args.chip, args.frames, args.runs)
    else:
        for kind in [args.only] if args.only else list(TARGETS):
            out[kind] = measure(kind, args.frames, args.runs)
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
