"""The streaming loop on a real simulated chip: outputs per frame, stop reasons, faults."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from live_remote_chip import RemoteChip, start_server
from test_live_recorder import count_video_frames

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.driver.errors import ChipConnectionError
from neuroflow_hil.live.loop import LiveOptions, run_live
from neuroflow_hil.live.step import StepView

SUMMARY_KEYS = {"frames", "fps", "latency_ms_median", "latency_ms_p99", "drops", "roi_fraction"}


def moving_square(n: int, size: int = 96):
    for i in range(n):
        img = np.full((size, size), 60, np.uint8)
        x = 4 + 5 * i
        img[30:60, x : x + 20] = 220
        yield img


class CellStep:
    """Stand-in for the pipeline: 4x4 block means, a -7.5 V pulse on changed cells, chip step,
    changed cells as ROIs. Enough to drive the loop through a real chip."""

    def __init__(self, chip, sleep_s: float = 0.0) -> None:
        self.chip = chip
        self.prev: np.ndarray | None = None
        self.sleep_s = sleep_s

    def __call__(self, frame: np.ndarray) -> StepView:
        t0 = time.perf_counter()
        h, w = frame.shape
        cells = frame.reshape(4, h // 4, 4, w // 4).mean(axis=(1, 3))
        t1 = time.perf_counter()
        changed = np.zeros((4, 4), bool) if self.prev is None else np.abs(cells - self.prev) > 2
        self.prev = cells
        cur = self.chip.pulse_and_read(np.where(changed, -7.5, 0.0), 1e-4)
        t2 = time.perf_counter()
        ch, cw = h // 4, w // 4
        rois = [(j * cw, i * ch, cw, ch) for i, j in zip(*np.nonzero(changed), strict=True)]
        if self.sleep_s:
            time.sleep(self.sleep_s)
        return StepView(
            rois=rois,
            roi_fraction=float(changed.mean()),
            timings_ms={"grid": (t1 - t0) * 1e3, "pulses": (t2 - t1) * 1e3, "read": 0.0},
            array_state=np.clip(np.log10(cur) * 40 + 440, 0, 255),
        )


def _log(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_run_to_the_end_records_every_frame(tmp_path: Path) -> None:
    with SimChip(seed=1) as chip:
        report = run_live(moving_square(12), CellStep(chip), chip, tmp_path, say=lambda s: None)
    assert report.reason == "end-of-source" and not report.failed
    assert count_video_frames(tmp_path / "demo.mp4") == 12
    log = _log(tmp_path)
    assert [r["frame"] for r in log] == list(range(12))
    assert set(log[3]["stages_ms"]) >= {"capture", "grid", "pulses", "read", "draw"}
    assert all(r["latency_ms"] > 0 for r in log)
    for r in log:  # the timestamps and the latency tell one story
        assert r["t_capture_s"] <= r["t_begin_s"] <= r["t_result_s"]
        assert abs((r["t_result_s"] - r["t_capture_s"]) * 1e3 - r["latency_ms"]) < 1e-3
    assert log[0]["rois"] == [] and log[3]["rois"]
    s = _summary(tmp_path)
    assert set(s) >= SUMMARY_KEYS
    assert s["frames"] == 12 and s["drops"] == 0 and s["chip_state"] == "safe"
    assert s["latency_ms_p99"] >= s["latency_ms_median"] > 0
    assert s["link_ms_median"] is None  # the simulator has no link
    assert "source finished: 12 frames" in report.message


def test_frame_limit_stops_early(tmp_path: Path) -> None:
    with SimChip() as chip:
        report = run_live(moving_square(50), CellStep(chip), chip, tmp_path,
                          LiveOptions(max_frames=7), say=lambda s: None)
    assert report.reason == "frame-limit"
    assert count_video_frames(tmp_path / "demo.mp4") == 7 == len(_log(tmp_path))


def test_failing_source_mid_run_leaves_valid_files(tmp_path: Path) -> None:
    def dying_camera():
        yield from moving_square(5)
        raise OSError("VIDIOC_DQBUF: No such device")

    with SimChip() as chip:
        report = run_live(dying_camera(), CellStep(chip), chip, tmp_path, say=lambda s: None)
    assert report.failed and report.reason == "source-failed"
    assert "No such device" in report.message
    assert count_video_frames(tmp_path / "demo.mp4") == 5 == len(_log(tmp_path))
    assert _summary(tmp_path)["stop_reason"] == "source-failed"


def test_live_source_that_stops_delivering_is_reported_as_lost(tmp_path: Path) -> None:
    with SimChip() as chip:
        report = run_live(moving_square(4), CellStep(chip), chip, tmp_path,
                          LiveOptions(live_source=True), say=lambda s: None)
    assert report.reason == "source-failed" and "camera stopped" in report.message
    s = _summary(tmp_path)
    # a live source never waits for the loop, so some of its frames may have been dropped
    assert s["frames"] + s["drops"] == 4
    assert count_video_frames(tmp_path / "demo.mp4") == s["frames"] == len(_log(tmp_path))


def test_chip_process_dying_mid_run_stops_cleanly(tmp_path: Path) -> None:
    proc, port, calls = start_server(tmp_path, die_after=6)
    try:
        chip = RemoteChip(port)
        report = run_live(moving_square(30), CellStep(chip), chip, tmp_path / "out",
                          say=lambda s: None)
        with pytest.raises(ChipConnectionError):
            chip.close()
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 17  # it exited by itself, as an unplugged board
    assert report.reason == "chip-failed" and "chip connection lost" in report.message
    out = tmp_path / "out"
    assert count_video_frames(out / "demo.mp4") == 6 == len(_log(out))
    s = _summary(out)
    assert s["frames"] == 6 and s["chip_state"].startswith("unreachable")
    assert s["link_ms_median"] > 0  # a remote chip reports its link time


def test_source_failure_with_a_remote_chip_sends_it_to_safe(tmp_path: Path) -> None:
    def short():
        yield from moving_square(3)
        raise OSError("gone")

    proc, port, calls = start_server(tmp_path)
    try:
        chip = RemoteChip(port)
        report = run_live(short(), CellStep(chip), chip, tmp_path / "out", say=lambda s: None)
        chip.close()
    finally:
        proc.kill()
        proc.wait()
    assert report.reason == "source-failed"
    served = calls.read_text().split()
    assert served[:3] == ["pulse_and_read"] * 3
    assert served[3] == "safe"  # the loop's safe-state command reached the chip


def test_realtime_source_faster_than_processing_drops_oldest(tmp_path: Path) -> None:
    with SimChip() as chip:
        report = run_live(moving_square(20), CellStep(chip, sleep_s=0.03), chip, tmp_path,
                          LiveOptions(realtime=True, fps=1000.0, queue_size=1),
                          say=lambda s: None)
    s = _summary(tmp_path)
    assert s["drops"] > 0
    assert s["frames"] + s["drops"] == 20
    assert count_video_frames(tmp_path / "demo.mp4") == s["frames"] == len(_log(tmp_path))
    assert report.reason == "end-of-source"


@pytest.mark.parametrize(
    ("display", "why"),
    [(None, "no display"), (":99", "no GUI (opencv-python-headless)")],
)
def test_show_without_a_window_falls_back_with_a_message(
    tmp_path: Path, display: str | None, why: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The installed OpenCV is the headless wheel: with a DISPLAY set it still cannot open one.
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    said: list[str] = []
    with SimChip() as chip:
        run_live(moving_square(2), CellStep(chip), chip, tmp_path,
                 LiveOptions(show=True, fps=25.0), say=said.append)
    assert len(said) == 1 and "running headless" in said[0] and why in said[0]
    assert count_video_frames(tmp_path / "demo.mp4") == 2


def test_second_ctrl_c_breaks_out_of_a_stuck_step(tmp_path: Path) -> None:
    import os
    import signal
    import threading

    stuck = threading.Event()

    class StuckOnFourth(CellStep):
        def __call__(self, frame: np.ndarray) -> StepView:
            if self.calls == 3:
                stuck.set()
                # A chip call that does not return (in time). In short sleeps, as a link's
                # read with a timeout waits: a signal that lands just before one long sleep
                # would only reach Python once it ended (a sleep is not interrupted by a
                # signal that came before it), and both Ctrl-Cs would then arrive as one.
                end = time.monotonic() + 60
                while time.monotonic() < end:
                    time.sleep(0.05)
            self.calls += 1
            return super().__call__(frame)

    def first_ctrl_c_handled() -> bool:
        # The loop's handler is a bound method of its stop flag; on a busy machine two quick
        # signals could otherwise reach Python as one.
        flag = getattr(signal.getsignal(signal.SIGINT), "__self__", None)
        return getattr(flag, "reason", None) is not None

    def interrupt_twice() -> None:
        stuck.wait(120)
        os.kill(os.getpid(), signal.SIGINT)  # first: "stop after this frame"
        deadline = time.monotonic() + 60
        while not first_ctrl_c_handled() and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)  # second: "now"

    with SimChip() as chip:
        step = StuckOnFourth(chip)
        step.calls = 0
        t = threading.Thread(target=interrupt_twice, daemon=True)
        t.start()
        report = run_live(moving_square(10), step, chip, tmp_path, say=lambda s: None)
        t.join()
    assert report.reason == "interrupted" and "twice" in report.summary["stop_detail"]
    assert count_video_frames(tmp_path / "demo.mp4") == 3 == len(_log(tmp_path))
    assert _summary(tmp_path)["chip_state"] == "safe"


def test_live_source_reaching_the_frame_limit_is_not_a_lost_camera(tmp_path: Path) -> None:
    with SimChip() as chip:
        report = run_live(moving_square(5), CellStep(chip), chip, tmp_path,
                          LiveOptions(live_source=True, max_frames=5), say=lambda s: None)
    assert report.reason == "frame-limit" and not report.failed


def test_recording_failure_stops_the_run_and_says_so(tmp_path: Path) -> None:
    def frames():
        yield from moving_square(3)
        yield np.zeros((96, 96), np.float64)  # a frame the video writer cannot take

    with SimChip() as chip:
        report = run_live(frames(), CellStep(chip), chip, tmp_path, say=lambda s: None)
    assert report.reason == "error" and report.failed
    assert "recording failed" in report.message
    s = _summary(tmp_path)
    assert s["frames"] == 3 and s["chip_state"] == "safe" and "output_error" in s
    assert count_video_frames(tmp_path / "demo.mp4") == 3 == len(_log(tmp_path))


def test_inline_output_used_with_a_window_records_in_order(tmp_path: Path) -> None:
    # With a window the output runs on the loop's thread; the recording must be the same.
    from neuroflow_hil.live.capture import CapturedFrame
    from neuroflow_hil.live.output import Output, Processed
    from neuroflow_hil.live.recorder import Recorder

    rec = Recorder(tmp_path, fps=25)
    out = Output(rec, display=None, coloriser=None, threaded=False)
    for i, img in enumerate(moving_square(5)):
        t = time.perf_counter_ns()
        view = StepView(rois=[(0, 0, 8, 8)], roi_fraction=0.01, timings_ms={"flow": 1.0})
        out.submit(Processed(CapturedFrame(i, img, t, 0.1), view, i, t, t + 1000, 0, None, "x"))
    out.finish()
    rec.close(out.acc.summary(0))
    assert [r["frame"] for r in _log(tmp_path)] == list(range(5))
    assert count_video_frames(tmp_path / "demo.mp4") == 5
    assert _summary(tmp_path)["stage_ms_median"]["flow"] == 1.0
