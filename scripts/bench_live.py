#!/usr/bin/env python3
"""Benchmark of the live loop in real time (JSON on stdout).

    .venv/bin/python scripts/bench_live.py [--frames 300] [--no-view] [--no-qemu]

On `sim://` with 800x800 `synthetic:vehicle` frames rendered live in the capture thread (as a
camera delivers them), every task, scoring on (off the loop's path in real time, as `demo`
does by default) and the recording at full size:
- `--realtime --fps 30` with Farneback and with DIS-fast: capture drops, recording drops,
  capture->result latency median and p99;
- DIS-fast free-running (as fast as it goes) with the recording: fps;
- the same three again with the browser live view open in one client (a thread here reading
  the MJPEG stream as a page does, plus the page's stats poll);
- the traffic clip at its own 25 fps, up to --frames of it (when the data folder beside the
  checkout, or NEUROFLOW_DATA, has it; else the committed 101-frame cut): drops;
- the same real-time loop on the firmware under QEMU, when a backend for its URL exists.
Every figure is a median or percentile over one run; all runs happen side by side here.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_real import default_data_root  # noqa: E402

from neuroflow_hil.driver.errors import ChipError  # noqa: E402
from neuroflow_hil.live.runner import RunConfig, run_configured  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SOURCE = "synthetic:vehicle"
TARGETS = {
    "farneback_rt30_capture_drops_max": 0,
    "farneback_rt30_latency_ms_p99_max": 40.0,
    "dis_fast_rt30_capture_drops_max": 0,
    "dis_fast_rt30_latency_ms_p99_max": 20.0,
    "dis_fast_free_fps_min": 60.0,
    "video_own_rate_drops_max": 0,
}
KEEP = (
    "frames", "fps", "latency_ms_median", "latency_ms_p99", "drops", "recording_drops",
    "video_frames", "scored", "offered", "stage_ms_median", "link_ms_median", "stop_reason",
    "chip_backend", "captured", "wall_s",
)


class PageClient:
    """One browser client of the live view, without a browser: the MJPEG stream read as fast
    as it comes and the stats polled four times a second, as the page does."""

    def __init__(self) -> None:
        self.url: str | None = None
        self.frames = 0
        self.polls = 0
        self._stop = threading.Event()
        self._found = threading.Event()

    def say(self, msg: str) -> None:
        if msg.startswith("live view: "):
            self.url = msg.split(": ", 1)[1]
            self._found.set()
            threading.Thread(target=self._stream, daemon=True).start()
            threading.Thread(target=self._poll, daemon=True).start()

    def _stream(self) -> None:
        base = self.url.split("?")[0]
        with contextlib.suppress(OSError), urllib.request.urlopen(base + "stream.mjpg",
                                                                   timeout=30) as r:
            while not self._stop.is_set():
                chunk = r.read(65536)
                if not chunk:
                    return
                self.frames += chunk.count(b"--neuroflow-frame")

    def _poll(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(OSError), urllib.request.urlopen(
                    self.url.split("?")[0] + "stats", timeout=5) as r:
                r.read()
                self.polls += 1
            time.sleep(0.25)

    def stop(self) -> None:
        self._stop.set()


def _run(out: Path, view: bool = False, **kw: Any) -> dict[str, Any]:
    cfg = RunConfig(out_dir=out, progress=False, score=True, task="all",
                    serve="127.0.0.1:0" if view else None, **kw)
    client = PageClient() if view else None
    report = run_configured(cfg, say=client.say if client else (lambda _msg: None))
    if client is not None:
        client.stop()
    s = report.summary
    res = {k: s.get(k) for k in KEEP}
    res["stage_ms_median"] = {
        k: round(v, 3) for k, v in (s.get("stage_ms_median") or {}).items()
        if v is not None and not k.startswith("task_")
    }
    if client is not None:
        res["view_client"] = {"frames_received": client.frames, "stats_polls": client.polls}
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()}


def _traffic() -> str:
    """The whole traffic clip of the data folder (as bench_real.py finds it), else the cut
    committed with the tests."""
    root = default_data_root(None)
    clip = None if root is None else root / "videos" / "traffic_highway.avi"
    return str(clip if clip is not None and clip.is_file() else
               ROOT / "tests" / "data" / "videos" / "traffic_highway_cut.avi")


def _qemu(out: Path, frames: int) -> dict[str, Any]:
    try:
        from neuroflow_hil.firmware.emulate import emulated_board
    except ImportError as exc:
        return {"available": False, "reason": f"no firmware launcher: {exc}"}
    try:
        with emulated_board(kind="qemu", seed=1) as url:
            res = _run(out, source=SOURCE, chip_url=url, engine="dis-fast", frames=frames,
                       realtime=True, fps=25.0)
            res["available"] = True
            res["chip_url"] = url
            return res
    except (ChipError, OSError) as exc:
        return {"available": False, "reason": str(exc)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--no-view", action="store_true", help="leave out the runs with the view")
    ap.add_argument("--no-qemu", action="store_true")
    args = ap.parse_args()
    runs: dict[str, Any] = {}
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for view in (False, True) if not args.no_view else (False,):
            tag = "_view" if view else ""
            for engine in ("farneback", "dis-fast"):
                runs[f"{engine}_rt30{tag}"] = _run(t / f"{engine}_rt{tag}", view, source=SOURCE,
                                                   engine=engine, frames=args.frames,
                                                   realtime=True, fps=30.0)
            runs[f"dis-fast_free{tag}"] = _run(t / f"free{tag}", view, source=SOURCE,
                                              engine="dis-fast", frames=args.frames)
        clip = _traffic()
        runs["video_own_rate"] = _run(t / "video", source=clip, engine="dis-fast",
                                      frames=args.frames, realtime=True)
        runs["video_own_rate"]["source"] = re.sub(r".*/", "", clip)
        if not args.no_qemu:
            with contextlib.suppress(KeyboardInterrupt):
                runs["qemu_dis-fast_realtime25"] = _qemu(t / "qemu", min(args.frames, 100))
    met: dict[str, bool] = {}
    for tag in ("", "_view") if not args.no_view else ("",):
        fb, dis, free = runs[f"farneback_rt30{tag}"], runs[f"dis-fast_rt30{tag}"], \
            runs[f"dis-fast_free{tag}"]
        met[f"farneback_rt30{tag}_drops"] = fb["drops"] <= TARGETS["farneback_rt30_capture_drops_max"]
        met[f"farneback_rt30{tag}_p99"] = (fb["latency_ms_p99"] or 1e9) <= TARGETS[
            "farneback_rt30_latency_ms_p99_max"]
        met[f"dis_fast_rt30{tag}_drops"] = dis["drops"] <= TARGETS["dis_fast_rt30_capture_drops_max"]
        met[f"dis_fast_rt30{tag}_p99"] = (dis["latency_ms_p99"] or 1e9) <= TARGETS[
            "dis_fast_rt30_latency_ms_p99_max"]
        met[f"dis_fast_free{tag}_fps"] = (free["fps"] or 0) >= TARGETS["dis_fast_free_fps_min"]
    met["video_own_rate_drops"] = runs["video_own_rate"]["drops"] <= TARGETS[
        "video_own_rate_drops_max"]
    print(json.dumps({
        "source": SOURCE,
        "frame_size": [800, 800],
        "chip": "sim://",
        "tasks": "all",
        "scoring": "on (off the loop's path in real time)",
        "recording": "full size",
        "frames": args.frames,
        "cpus": os.cpu_count(),
        # other work on the machine slows every figure here; the 1-minute load says how much
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "runs": runs,
        "targets": TARGETS,
        "met": met,
    }, indent=2))


if __name__ == "__main__":
    main()
