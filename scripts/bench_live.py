#!/usr/bin/env python3
"""Benchmark of the live loop (JSON on stdout).

    .venv/bin/python scripts/bench_live.py [--frames 150] [--task tracking] [--no-qemu]

On `sim://` with 800x800 `synthetic:vehicle` frames, the full loop (chip step, cues, ROI flow,
task, overlay, MP4 + JSONL recording):
- as fast as possible with DIS-fast and with Farneback: sustained fps and latency; the frames
  are rendered before the clock starts, as a camera delivers them, so the scene renderer
  (~1.3 ms per frame) does not share the rate;
- in real time at 25 fps (the prepared frames delivered at that pace, as by a camera, and
  once more with the scene rendered live in the capture thread): drops and latency p99;
- the same real-time loop on the firmware under QEMU, when a backend for its URL exists,
  with the link latency reported separately.
Every figure is a median or percentile over one run; all runs happen side by side here.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from neuroflow_hil.driver.errors import ChipError  # noqa: E402
from neuroflow_hil.live.runner import RunConfig, run_configured  # noqa: E402

SOURCE = "synthetic:vehicle"
TARGETS = {
    "fps_dis_fast_min": 60.0,
    "fps_farneback_min": 25.0,
    "latency_ms_p99_max": 40.0,
    "realtime_drops_max": 0,
}
KEEP = (
    "frames", "fps", "latency_ms_median", "latency_ms_p99", "display_latency_ms_median",
    "drops", "roi_fraction", "stage_ms_median", "link_ms_median", "link_ms_p99", "stop_reason",
    "chip_backend", "wall_s",
)


def _run(out: Path, **kw: Any) -> dict[str, Any]:
    cfg = RunConfig(source=SOURCE, out_dir=out, progress=False, score=False, **kw)
    report = run_configured(cfg, say=lambda _msg: None)
    s = report.summary
    res = {k: s.get(k) for k in KEEP}
    res["stage_ms_median"] = {
        k: round(v, 3) for k, v in (s.get("stage_ms_median") or {}).items() if v is not None
    }
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()}


def _qemu(out: Path, frames: int, task: str) -> dict[str, Any]:
    try:
        from neuroflow_hil.firmware.emulate import emulated_board
    except ImportError as exc:
        return {"available": False, "reason": f"no firmware launcher: {exc}"}
    try:
        with emulated_board(kind="qemu", seed=1) as url:
            res = _run(out, chip_url=url, engine="dis-fast", task=task, frames=frames,
                       realtime=True, fps=25.0, preload=True)
            res["available"] = True
            res["chip_url"] = url
            return res
    except (ChipError, OSError) as exc:
        return {"available": False, "reason": str(exc)}


def _reference_ms() -> float:
    """Full-frame Farneback on one 800x800 pair, the machine-speed yardstick (about 120-127 ms
    on an idle 2-core machine of the kind CI uses)."""
    import time

    import numpy as np

    from neuroflow_hil.vision.flow import make_engine
    from neuroflow_hil.vision.sources import open_source

    a, b = (f.image for f in list(open_source(f"{SOURCE}?frames=2")))
    engine = make_engine("farneback")
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        engine.calc(a, b)
        times.append((time.perf_counter() - t0) * 1e3)
    return round(float(np.median(times)), 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--task", default="tracking")
    ap.add_argument("--no-qemu", action="store_true")
    args = ap.parse_args()
    runs: dict[str, Any] = {}
    load_before = os.getloadavg()[0]
    reference_ms = _reference_ms()
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for engine in ("dis-fast", "farneback"):
            runs[f"{engine}_fast"] = _run(t / f"{engine}_fast", engine=engine, task=args.task,
                                          frames=args.frames, preload=True)
        for engine in ("dis-fast", "farneback"):
            runs[f"{engine}_realtime25"] = _run(t / f"{engine}_rt", engine=engine,
                                                task=args.task, frames=args.frames,
                                                realtime=True, fps=25.0, preload=True)
        # The same with the scene rendered live in the capture thread: a source that costs
        # the host ~1.3 ms per frame, unlike a camera.
        runs["dis-fast_realtime25_rendered"] = _run(t / "rendered", engine="dis-fast",
                                                    task=args.task, frames=args.frames,
                                                    realtime=True, fps=25.0)
        if not args.no_qemu:
            with contextlib.suppress(KeyboardInterrupt):
                runs["qemu_dis-fast_realtime25"] = _qemu(t / "qemu", min(args.frames, 100),
                                                         args.task)
    rt = [runs["dis-fast_realtime25"], runs["farneback_realtime25"]]
    checks = {
        "fps_dis_fast": (runs["dis-fast_fast"]["fps"] or 0) >= TARGETS["fps_dis_fast_min"],
        "fps_farneback": (runs["farneback_fast"]["fps"] or 0) >= TARGETS["fps_farneback_min"],
        "latency_p99_realtime": all(
            (r["latency_ms_p99"] or 1e9) <= TARGETS["latency_ms_p99_max"] for r in rt
        ),
        "realtime_drops": all(r["drops"] <= TARGETS["realtime_drops_max"] for r in rt),
    }
    print(json.dumps({
        "source": SOURCE,
        "frame_size": [800, 800],
        "chip": "sim://",
        "task": args.task,
        "frames": args.frames,
        "cpus": os.cpu_count(),
        # other work on the machine slows every figure here; the 1-minute load says how much
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "reference_farneback_full_frame_ms": reference_ms,
        "runs": runs,
        "targets": TARGETS,
        "met": checks,
    }, indent=2))


if __name__ == "__main__":
    main()
