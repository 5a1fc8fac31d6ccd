"""The recorder writes an MP4 that OpenCV reads back, a per-line-flushed log and a summary."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.live.recorder import Recorder


def count_video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"{path} does not open"
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def _frame(i: int, shape: tuple[int, int] = (120, 160)) -> np.ndarray:
    img = np.zeros((*shape, 3), np.uint8)
    img[:, (i * 7) % shape[1]] = 255
    return img


def test_video_log_and_summary_round_trip(tmp_path: Path) -> None:
    with Recorder(tmp_path, fps=25) as rec:
        for i in range(17):
            rec.write(_frame(i), {"frame": i, "latency_ms": float(i), "bad": math.nan})
        rec.close({"frames": 17, "fps": math.inf, "arr": np.arange(3)})
    assert count_video_frames(tmp_path / "demo.mp4") == 17
    lines = (tmp_path / "frames.jsonl").read_text().splitlines()
    assert [json.loads(x)["frame"] for x in lines] == list(range(17))
    assert json.loads(lines[0])["bad"] is None
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == {"frames": 17, "fps": None, "arr": [0, 1, 2]}


def test_grey_frames_and_a_size_change_still_make_one_video(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, fps=10)
    rec.write(np.zeros((64, 80), np.uint8), {"frame": 0})
    rec.write(_frame(1, (128, 160)), {"frame": 1})
    rec.close()
    cap = cv2.VideoCapture(str(tmp_path / "demo.mp4"))
    ok, img = cap.read()
    assert ok and img.shape == (64, 80, 3)
    assert count_video_frames(tmp_path / "demo.mp4") == 2


def test_log_lines_are_on_disk_before_close(tmp_path: Path) -> None:
    # A child process writes three frames and dies without closing anything.
    code = textwrap.dedent(
        f"""
        import os, numpy as np
        from neuroflow_hil.live.recorder import Recorder
        rec = Recorder({str(tmp_path)!r}, fps=25)
        for i in range(3):
            rec.write(np.zeros((32, 32, 3), np.uint8), {{"frame": i}})
        os._exit(9)
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert proc.returncode == 9
    lines = (tmp_path / "frames.jsonl").read_text().splitlines()
    assert [json.loads(x)["frame"] for x in lines] == [0, 1, 2]


def test_unwritable_output_folder_is_a_config_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ConfigError, match="cannot create output folder"):
        Recorder(blocker / "out", fps=25)


def test_snapshot_saves_exactly_the_requested_frame(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, fps=25, snapshot=2)
    for i in range(4):
        rec.write(_frame(i), {"frame": i})
    rec.close()
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["frame_00002.png"]
    assert np.array_equal(cv2.imread(str(tmp_path / pngs[0])), _frame(2))


def test_a_stalled_recorder_counts_recording_drops_not_capture_drops(tmp_path: Path,
                                                                     monkeypatch) -> None:
    """In real time the loop never waits for the recording. A disk that stalls cannot be had
    on demand here: the real recorder is slowed by a wait before each write (injected)."""
    import time

    from neuroflow_hil.driver.registry import open_chip
    from neuroflow_hil.live import loop
    from neuroflow_hil.live.runner import colour_code, pipeline_step
    from neuroflow_hil.live.timed_chip import TimedChip
    from neuroflow_hil.vision.flow import make_engine
    from neuroflow_hil.vision.pipeline import Pipeline
    from neuroflow_hil.vision.sources import open_source

    class StalledRecorder(Recorder):
        def write(self, image_bgr, record):  # noqa: ANN001 - Recorder.write's own
            time.sleep(0.25)
            super().write(image_bgr, record)

    monkeypatch.setattr(loop, "Recorder", StalledRecorder)
    frames = list(open_source("synthetic:uav?frames=40&seed=2"))
    with open_chip("sim://?seed=1") as chip:
        timed = TimedChip(chip)
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=timed, tasks=("tracking",),
                        score=False)
        pipe.prepare(frames[0].shape)
        report = loop.run_live(frames, pipeline_step(pipe, timed), timed, tmp_path / "out",
                               loop.LiveOptions(realtime=True, fps=25.0, progress=False),
                               colour_code, say=lambda _m: None)
    s = report.summary
    assert s["drops"] == 0 and s["frames"] == 40  # the loop kept up with the source
    assert s["recording_drops"] >= 20  # ... while the recording could not
    assert s["video_frames"] == 40 - s["recording_drops"]
    log = [json.loads(x) for x in (tmp_path / "out" / "frames.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in log] == list(range(40))  # every frame logged, in order
    assert s["chip_state"] == "safe" and s["latency_ms_p99"] < 200


def test_record_every_and_scale_lighten_the_recording(tmp_path: Path) -> None:
    from neuroflow_hil.live.runner import RunConfig, run_configured

    cfg = RunConfig(source="synthetic:vehicle", out_dir=tmp_path / "out", progress=False,
                    engine="dis-ultrafast", task="tracking", frames=12, record_every=3,
                    record_scale=0.5)
    s = run_configured(cfg, say=lambda _m: None).summary
    assert s["frames"] == 12 and s["video_frames"] == 4 and s["recording_drops"] == 0
    assert len((tmp_path / "out" / "frames.jsonl").read_text().splitlines()) == 12
    cap = cv2.VideoCapture(str(tmp_path / "out" / "demo.mp4"))
    ok, img = cap.read()
    assert ok and img.shape == (400, 400, 3)
    assert count_video_frames(tmp_path / "out" / "demo.mp4") == 4
