"""Ctrl-C and SIGTERM to a real `neuroflow-hil demo` process: clean stop, safe chip, valid files."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_live_recorder import count_video_frames

CLI = [str(Path(sys.executable).parent / "neuroflow-hil")]


def _start_demo(out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*CLI, "demo", "--source", "synthetic:vehicle?frames=3000", "--chip", "sim://",
         "--flow", "dis-ultrafast", "--task", "tracking", "--out", str(out), "--realtime",
         "--fps", "25", "--frames", "3000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _wait_for_log_lines(proc: subprocess.Popen, log: Path, n: int) -> None:
    deadline = time.monotonic() + 120  # start-up on a loaded CI machine, not a speed check
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"demo exited early ({proc.returncode}): {err[-2000:]}")
        if log.exists() and len(log.read_text().splitlines()) >= n:
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail("demo produced no frames")


@pytest.mark.parametrize(
    ("sig", "code", "words"),
    [
        (signal.SIGINT, 130, "interrupted by SIGINT"),
        (signal.SIGTERM, 143, "terminated by SIGTERM"),
        (signal.SIGHUP, 129, "terminated by SIGHUP"),
    ],
)
def test_signal_stops_the_demo_cleanly(tmp_path: Path, sig: int, code: int, words: str) -> None:
    out = tmp_path / "run"
    proc = _start_demo(out)
    _wait_for_log_lines(proc, out / "frames.jsonl", 3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert words in err and "Traceback" not in err
    log = (out / "frames.jsonl").read_text().splitlines()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(log) >= 3
    assert count_video_frames(out / "demo.mp4") == len(log)
    assert summary["chip_state"] == "safe"
    assert summary["stop_reason"] == ("interrupted" if sig == signal.SIGINT else "terminated")
