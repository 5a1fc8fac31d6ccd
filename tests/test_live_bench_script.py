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
    cases = {"farneback_rt30", "dis-fast_rt30", "dis-fast_free"}
    assert set(data["runs"]) == cases | {f"{c}_view" for c in cases} | {"video_own_rate"}
    for name, run in data["runs"].items():
        if name == "video_own_rate":
            continue
        # real-time runs on a busy machine may drop frames; every frame is one or the other
        assert run["frames"] + run["drops"] == 6 and run["stop_reason"] == "frame-limit"
        assert {"fps", "latency_ms_median", "latency_ms_p99", "drops", "recording_drops",
                "scored", "offered"} <= set(run)
        assert run["stage_ms_median"]["flow"] > 0
        if name.endswith("_view"):
            assert run["view_client"]["stats_polls"] >= 0
    assert data["runs"]["video_own_rate"]["frames"] > 0
    assert set(data["met"]) == {
        "farneback_rt30_drops", "farneback_rt30_p99", "dis_fast_rt30_drops", "dis_fast_rt30_p99",
        "dis_fast_free_fps", "farneback_rt30_view_drops", "farneback_rt30_view_p99",
        "dis_fast_rt30_view_drops", "dis_fast_rt30_view_p99", "dis_fast_free_view_fps",
        "video_own_rate_drops"}
