"""The live loop on the real board firmware: under QEMU, and as a host process killed mid-run."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

from test_live_recorder import count_video_frames

from neuroflow_hil.firmware.emulate import emulation
from neuroflow_hil.live.runner import RunConfig, run_configured


def _log_lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


def _check(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    n = summary["frames"]
    assert count_video_frames(out / "demo.mp4") == n == _log_lines(out / "frames.jsonl")
    return summary


def test_loop_on_firmware_under_qemu_reports_link_latency(tmp_path: Path) -> None:
    out = tmp_path / "qemu"
    with emulation(kind="qemu", seed=1) as em:
        report = run_configured(
            RunConfig(source="synthetic:uav", chip_url=em.url, engine="dis-ultrafast",
                          task="tracking", frames=10, out_dir=out, progress=False),
            say=lambda s: None,
        )
        analog = em.bridge.board_model
        assert analog.pulse_count > 0 and analog.max_abs_gate_v <= 15.0
        # the safe state, seen on the emulated DAC itself: every gate channel at 0 V
        assert all(analog.gate_dac.volts(ch) == 0.0 for ch in range(analog.n))
    assert report.reason == "frame-limit", report.message
    s = _check(out)
    assert s["frames"] == 10 and s["chip_url"].startswith("socket://")
    assert s["chip_state"] == "safe"
    assert s["link_ms_median"] > 0 and s["stage_ms_median"]["chip"] == s["link_ms_median"]
    log = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert all("link_ms" in r for r in log[1:])  # every chip step after the priming frame


def test_firmware_killed_mid_run_stops_the_loop_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "host"
    with emulation(kind="host", seed=1) as em:

        def unplug() -> None:
            deadline = time.monotonic() + 120
            while _log_lines(out / "frames.jsonl") < 4 and time.monotonic() < deadline:
                time.sleep(0.01)
            os.kill(em.pid, signal.SIGKILL)

        killer = threading.Thread(target=unplug, daemon=True)
        killer.start()
        report = run_configured(
            RunConfig(source="synthetic:uav?frames=400", chip_url=f"serial://{em.url}",
                          engine="dis-ultrafast", task="tracking", frames=400, out_dir=out,
                          realtime=True, fps=50, progress=False),
            say=lambda s: None,
        )
        killer.join()
    assert report.reason == "chip-failed", report.message
    assert "chip connection lost" in report.message
    s = _check(out)
    assert 4 <= s["frames"] < 400
    assert s["chip_state"].startswith("unreachable")


def test_ctrl_c_to_a_demo_on_qemu_leaves_every_gate_at_zero(tmp_path: Path) -> None:
    import subprocess
    import sys

    out = tmp_path / "run"
    cli = str(Path(sys.executable).parent / "neuroflow-hil")
    with emulation(kind="qemu", seed=1) as em:
        proc = subprocess.Popen(
            [cli, "demo", "--source", "synthetic:uav?frames=2000", "--chip", em.url,
             "--flow", "dis-ultrafast", "--task", "tracking", "--out", str(out),
             "--realtime", "--fps", "25", "--frames", "2000"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        deadline = time.monotonic() + 120
        while _log_lines(out / "frames.jsonl") < 5 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.05)
        pulses_before = em.bridge.board_model.pulse_count
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        analog = em.bridge.board_model
        gates = [analog.gate_dac.volts(ch) for ch in range(analog.n)]
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT" in err and "chip safe" in err and "Traceback" not in err
    assert pulses_before > 0 and gates == [0.0] * analog.n
    s = _check(out)
    assert s["stop_reason"] == "interrupted" and s["chip_state"] == "safe"
    assert s["link_ms_median"] > 0
