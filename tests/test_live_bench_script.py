"""scripts/bench_live.py keeps working and keeps its JSON shape (numbers are not checked)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_bench_live_prints_its_json() -> None:
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "bench_live.py"), "--frames", "6", "--no-qemu"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert set(data["runs"]) == {"dis-fast_fast", "farneback_fast", "dis-fast_realtime25",
                                 "farneback_realtime25", "dis-fast_realtime25_rendered"}
    for run in data["runs"].values():
        # real-time runs on a busy machine may drop frames; every frame is one or the other
        assert run["frames"] + run["drops"] == 6 and run["stop_reason"] == "frame-limit"
        assert {"fps", "latency_ms_median", "latency_ms_p99", "drops"} <= set(run)
        assert run["stage_ms_median"]["flow"] > 0
    assert set(data["met"]) == {"fps_dis_fast", "fps_farneback", "latency_p99_realtime",
                                "realtime_drops"}
