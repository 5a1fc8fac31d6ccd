"""End to end through the real pipeline: synthetic scene, real traffic video, a dying chip."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import pytest
from click.testing import CliRunner
from live_remote_chip import RemoteChip, start_server
from test_live_recorder import count_video_frames

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.cli import cli
from neuroflow_hil.live.loop import LiveOptions, run_live
from neuroflow_hil.live.runner import PipelineStats, colour_code, pipeline_step
from neuroflow_hil.live.timed_chip import TimedChip
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.pipeline import Pipeline
from neuroflow_hil.vision.sources import open_source

SUMMARY_KEYS = {"frames", "fps", "latency_ms_median", "latency_ms_p99", "drops", "roi_fraction"}
STAGES = {"capture", "grid", "pulses", "read", "cues", "flow", "task", "draw"}


def _check_outputs(out: Path, frames: int) -> tuple[list[dict], dict]:
    """Every processed frame has its line in the log, in order; the video has every frame
    but those the recording had no room for (real time: counted as recording drops)."""
    log = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in log] == list(range(frames))
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= SUMMARY_KEYS and summary["frames"] == frames
    assert count_video_frames(out / "demo.mp4") == frames - summary["recording_drops"] \
        == summary["video_frames"]
    return log, summary


def test_synthetic_vehicle_through_the_demo(tmp_path: Path) -> None:
    out = tmp_path / "vehicle"
    res = CliRunner().invoke(cli, ["demo", "--source", "synthetic:vehicle", "--chip", "sim://",
                                   "--flow", "dis-fast", "--task", "tracking", "--out", str(out),
                                   "--frames", "12"])
    assert res.exit_code == 0, res.output
    log, summary = _check_outputs(out, 12)
    assert set(summary["stage_ms_median"]) >= STAGES
    assert all(summary["stage_ms_median"][k] is not None for k in STAGES)
    assert set(log[5]["stages_ms"]) >= STAGES
    # the pedestrian is in view after the first two frames: ROIs and tracked boxes
    assert all(r["rois"] for r in log[3:])
    assert sum(bool(r["boxes"]) for r in log[3:]) >= 6
    assert 0 < summary["roi_fraction"] < 0.5 and summary["recall"] >= 0.99
    assert summary["tasks"] == ["tracking"] and summary["chip_state"] == "safe"
    assert "frame limit reached: 12 frames" in res.output
    cap = cv2.VideoCapture(str(out / "demo.mp4"))
    ok, img = cap.read()
    assert ok and img.shape == (800, 800, 3)


def test_real_traffic_video_in_real_time(fixture_data: Path, tmp_path: Path) -> None:
    video = fixture_data / "videos" / "traffic_highway_cut.avi"
    out = tmp_path / "traffic"
    res = CliRunner().invoke(cli, ["demo", "--source", str(video), "--flow", "farneback",
                                   "--task", "segmentation", "--out", str(out), "--frames", "36",
                                   "--realtime", "--fps", "50"])
    assert res.exit_code == 0, res.output
    log, summary = _check_outputs(out, 36 - _drops(out))
    assert summary["captured"] == 36 and summary["realtime"] is True
    assert sum(bool(r["rois"]) for r in log) >= len(log) // 2, "moving cars must raise ROIs"
    cap = cv2.VideoCapture(str(out / "demo.mp4"))
    assert cap.read()[1].shape == (240, 320, 3)


def test_real_panning_camera_through_the_demo_with_its_truth(fixture_data: Path,
                                                              tmp_path: Path) -> None:
    """The committed DAVIS cut (the camera pans after the dog) streamed with `--gt`: each
    frame is scored against its mask, as `bench --gt` scores it."""
    davis = fixture_data / "davis_dog"
    out = tmp_path / "davis"
    res = CliRunner().invoke(cli, ["demo", "--source", str(davis / "JPEGImages"), "--gt",
                                   str(davis / "Annotations"), "--flow", "dis-fast", "--out",
                                   str(out), "--frames", "10"])
    assert res.exit_code == 0, res.output
    log, summary = _check_outputs(out, 10)
    assert summary["recall"] >= 0.99 and summary["roi_fraction"] <= 0.45
    wrong = CliRunner().invoke(cli, ["demo", "--source", "synthetic:uav", "--gt",
                                     str(davis / "Annotations"), "--out", str(tmp_path / "x")])
    assert wrong.exit_code == 2 and "drop --gt" in wrong.output


def _drops(out: Path) -> int:
    return json.loads((out / "summary.json").read_text())["drops"]


def test_chip_process_killed_under_the_real_pipeline(tmp_path: Path) -> None:
    # die_after counts frame steps after the pipeline's own calibration (10 chip steps).
    proc, port, calls = start_server(tmp_path, die_after=10 + 8)
    out = tmp_path / "out"
    try:
        remote = RemoteChip(port)
        timed = TimedChip(remote)
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=timed, tasks=("tracking",),
                        score=False)
        src = open_source("synthetic:uav?frames=40")
        frames = iter(src)
        first = next(frames)
        pipe.prepare(first.shape)
        report = run_live([first, *frames], pipeline_step(pipe, timed, PipelineStats()), timed,
                          out, LiveOptions(fps=25), colour_code, say=lambda s: None)
    finally:
        proc.kill()
        proc.wait()
    assert report.reason == "chip-failed", report.message
    log, summary = _check_outputs(out, summary_frames(out))
    assert 1 <= len(log) < 40
    assert summary["chip_state"].startswith("unreachable")
    assert summary["link_ms_median"] is not None and "chip" in summary["stage_ms_median"]


def summary_frames(out: Path) -> int:
    return json.loads((out / "summary.json").read_text())["frames"]


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("camera:9", "cannot open camera 9"),
        ("camera:9?width=640&height=480&fps=30", "cannot open camera 9"),
        ("camera:0?zoom=2", "unknown option 'zoom'"),
        ("camera:0?fps=-5", "must be positive"),
    ],
)
def test_camera_mistakes_are_one_line_errors(spec: str, words: str, tmp_path: Path) -> None:
    # No camera is attached to CI machines; what is checked is the user-facing error.
    res = CliRunner().invoke(cli, ["demo", "--source", spec, "--out", str(tmp_path)])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0]


def test_image_folder_with_a_broken_file_mid_run(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    for f in open_source("synthetic:uav?frames=14&seed=2"):
        cv2.imwrite(str(folder / f"f{f.index:03d}.png"), f.image)
    (folder / "f009.png").write_bytes(b"\x89PNG truncated by a full disk")
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["demo", "--source", str(folder), "--flow", "dis-ultrafast",
                                   "--task", "tracking", "--out", str(out), "--frames", "14"])
    assert res.exit_code == 1, res.output
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("error: frame source failed: cannot read image") and "f009" in last
    log, summary = _check_outputs(out, 9)
    assert summary["stop_reason"] == "source-failed" and summary["chip_state"] == "safe"


def test_video_capture_that_stops_mid_stream_is_a_lost_camera(fixture_data: Path,
                                                               tmp_path: Path) -> None:
    # A camera that disappears looks, through OpenCV's VideoCapture, like a stream whose reads
    # start failing. The same happens to a capture of a cut-off recording, which stands in for
    # the camera here (CI machines have none).
    data = (fixture_data / "videos" / "traffic_highway_cut.avi").read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    src = open_source(str(cut))
    with SimChip(seed=1) as chip:
        timed = TimedChip(chip)
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=timed, tasks=("tracking",),
                        score=False)
        frames = iter(src)
        first = next(frames)
        pipe.prepare(first.shape)
        # the capture thread reads the stream while the loop runs, as from a camera
        report = run_live(itertools.chain([first], frames), pipeline_step(pipe, timed), timed,
                          out, LiveOptions(live_source=True, fps=25), colour_code,
                          say=lambda s: None)
    src.close()
    assert report.reason == "source-failed" and report.failed
    assert "camera stopped delivering frames" in report.message
    s = json.loads((out / "summary.json").read_text())
    _check_outputs(out, s["frames"])
    assert s["frames"] + s["drops"] == s["captured"] >= 10 and s["chip_state"] == "safe"


def test_camera_options_map_to_capture_properties() -> None:
    from neuroflow_hil.vision.sources import _camera_settings

    assert _camera_settings("camera:0", "") == {cv2.CAP_PROP_BUFFERSIZE: 1.0}
    got = _camera_settings("camera:0?width=640&height=480&fps=60&buffer=3",
                           "width=640&height=480&fps=60&buffer=3")
    assert got == {cv2.CAP_PROP_FRAME_WIDTH: 640.0, cv2.CAP_PROP_FRAME_HEIGHT: 480.0,
                   cv2.CAP_PROP_FPS: 60.0, cv2.CAP_PROP_BUFFERSIZE: 3.0}
