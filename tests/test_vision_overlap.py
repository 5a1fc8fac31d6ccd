"""The overlapped (two-stage) neuromorphic loop gives exactly the results of the sequential
`Pipeline.step` loop, keeps the chip on one thread, and leaves no thread behind."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.flow import DisEngine, make_engine
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.overlap import WORKER_NAME, OverlappedPipeline
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.sources import open_source

CHIP = "sim://?seed=5"


def _frames(source: str, n: int) -> list[Frame]:
    with open_source(source, max_frames=n) as src:
        return list(src)


def _sequential(frames: list[Frame], engine: str) -> list[FrameResult]:
    with open_chip(CHIP) as chip:
        pipe = Pipeline(make_engine(engine), chip=chip)
        return [pipe.step(f) for f in frames]


def _overlapped(frames: list[Frame], engine: str) -> list[FrameResult]:
    with open_chip(CHIP) as chip:
        return list(OverlappedPipeline(Pipeline(make_engine(engine), chip=chip)).run(frames))


def _workers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith(WORKER_NAME)]


def _assert_same(seq: list[FrameResult], ovl: list[FrameResult]) -> None:
    assert [r.index for r in seq] == [r.index for r in ovl]
    for a, b in zip(seq, ovl, strict=True):
        assert a.rois == b.rois and a.task_rois == b.task_rois
        assert a.roi_fraction == b.roi_fraction
        assert a.boxes == b.boxes
        assert a.scores == b.scores
        for x, y in ((a.flow, b.flow), (a.mask, b.mask), (a.prediction, b.prediction),
                     (a.pulses, b.pulses)):
            assert (x is None) == (y is None)
            if x is not None:
                assert np.array_equal(x, y)
        assert (a.chip is None) == (b.chip is None)
        if a.chip is not None:
            assert np.array_equal(a.chip.currents, b.chip.currents)
            assert np.array_equal(a.chip.active, b.chip.active)


@pytest.mark.parametrize("source,engine,n", [
    ("synthetic:vehicle?objects=2", "dis-ultrafast", 7),
    ("synthetic:uav", "farneback", 7),
    ("synthetic:pingpong", "dis-fast", 5),
    ("synthetic:grasp", "dis-medium", 5),
])
def test_overlapped_equals_sequential_on_synthetic_scenes(source, engine, n):
    frames = _frames(source, n)
    seq, ovl = _sequential(frames, engine), _overlapped(frames, engine)
    _assert_same(seq, ovl)
    assert sum(bool(r.rois) for r in ovl) >= n - 2  # the object moves in every frame
    assert not _workers()


def test_overlapped_equals_sequential_on_the_traffic_video(fixture_data):
    frames = _frames(str(fixture_data / "videos" / "traffic_highway_cut.avi"), 8)
    seq, ovl = _sequential(frames, "farneback"), _overlapped(frames, "farneback")
    _assert_same(seq, ovl)
    assert any(r.rois for r in ovl[2:]), "moving cars must raise ROIs"


def test_overlapped_timings_name_the_worker_stages_and_the_wait():
    frames = _frames("synthetic:vehicle", 5)
    ovl = _overlapped(frames, "dis-ultrafast")
    assert not ovl[0].primed and ovl[0].timings_ms == {}
    for r in ovl[1:]:
        t = r.timings_ms
        assert {"grid_encode", "chip", "cues", "cue_cpu", "cue_wait", "wall",
                "inference"} <= set(t)
        assert t["cue_cpu"] > 0
        # The main thread's wall time holds its own flow and tasks and the wait for the
        # worker; the cue stage itself is the worker's and not part of that sum.
        assert r.wall_ms >= r.inference_ms + r.tasks_ms + r.cue_wait_ms
        assert r.cue_ms > 0 and r.cue_wait_ms >= 0
    # Nothing ran beside the first cue stage: the main thread waited for all of it.
    assert ovl[1].cue_wait_ms >= ovl[1].cue_ms
    seq = _sequential(frames, "dis-ultrafast")
    assert all("wall" in r.timings_ms and "cue_wait" not in r.timings_ms for r in seq[1:])


class _OneThreadSim(SimChip):
    """The simulator, noting which threads drive it and whether two ever do at once."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._busy = threading.Lock()
        self.threads: list[str] = []
        self.overlaps = 0

    def _pulse_and_read(self, *args, **kw):
        if not self._busy.acquire(blocking=False):
            self.overlaps += 1
            self._busy.acquire()
        try:
            self.threads.append(threading.current_thread().name)
            return super()._pulse_and_read(*args, **kw)
        finally:
            self._busy.release()


def test_the_chip_is_driven_by_one_thread_at_a_time_and_calibrated_before_the_worker():
    frames = _frames("synthetic:pingpong", 6)
    with _OneThreadSim(seed=5) as chip:
        list(OverlappedPipeline(Pipeline(make_engine("dis-ultrafast"), chip=chip)).run(frames))
    assert chip.overlaps == 0
    main = threading.current_thread().name
    per_frame = [t for t in chip.threads if t != main]
    # calibration on this thread first, then exactly one step per frame pair on the worker
    assert chip.threads[: len(chip.threads) - len(per_frame)] == [main] * (
        len(chip.threads) - len(per_frame))
    assert len(per_frame) == len(frames) - 1
    assert all(t.startswith(WORKER_NAME) for t in per_frame)


def test_closing_early_stops_the_worker_and_the_pipeline_continues_with_step():
    frames = _frames("synthetic:vehicle", 6)
    seq = _sequential(frames, "dis-ultrafast")
    with open_chip(CHIP) as chip:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip)
        gen = OverlappedPipeline(pipe).run(frames[:4])
        got = [next(gen), next(gen), next(gen)]
        assert _workers(), "the worker runs while the loop does"
        gen.close()  # frame 3's cue stage has already run (results wait for the next one)
        assert not _workers()
        # The pipeline picks up where the overlapped run stopped (its previous frame is 3,
        # whose cue stage ran on the chip): the rest equals the sequential loop.
        rest = [pipe.step(f) for f in frames[4:]]
    _assert_same(seq[:3], got)
    _assert_same(seq[4:], rest)


class _FailingDis(DisEngine):
    """A real DIS engine that fails on its third ROI call: an error on the main thread while
    the worker runs the next frame's cue stage (injected; no real engine fails on demand)."""

    calls = 0

    def calc_rois(self, prev, cur, rois, out=None):
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("flow failed")
        return super().calc_rois(prev, cur, rois, out)


def test_an_error_during_flow_waits_for_the_running_cue_stage_and_stops_the_worker():
    frames = _frames("synthetic:vehicle", 6)
    with _OneThreadSim(seed=5) as chip:
        gen = OverlappedPipeline(Pipeline(_FailingDis("ultrafast"), chip=chip)).run(frames)
        with pytest.raises(RuntimeError, match="flow failed"):
            list(gen)
        assert not _workers()
        steps = len(chip.threads)
    # Flow failed on frame 3 with frame 4's cue stage handed over: that one ran (it is not
    # dropped, so the chip has seen every frame the pipeline took), none after it.
    worker_steps = [t for t in chip.threads if t.startswith(WORKER_NAME)]
    assert len(worker_steps) == 4 and chip.threads[-4:] == worker_steps
    assert steps == len(chip.threads)
    assert chip.overlaps == 0


def test_a_frame_of_another_size_fails_after_the_previous_result():
    frames = _frames("synthetic:uav", 4)
    odd = Frame(index=4, image=np.zeros((80, 80), np.uint8))
    out: list[FrameResult] = []
    with open_chip(CHIP) as chip:
        gen = OverlappedPipeline(Pipeline(make_engine("dis-ultrafast"), chip=chip)).run(
            [*frames, odd])
        with pytest.raises(ConfigError, match="frame 4 is 80x80"):
            for res in gen:
                out.append(res)
    assert [r.index for r in out] == [0, 1, 2, 3]
    assert not _workers()


def test_an_error_in_the_worker_reaches_the_caller_after_the_previous_result():
    frames = _frames("synthetic:uav", 3)
    broken = Frame(index=3, image=np.zeros(frames[0].shape, np.float32))  # wrong pixel type
    out: list[FrameResult] = []
    with open_chip(CHIP) as chip:
        gen = OverlappedPipeline(Pipeline(make_engine("dis-ultrafast"), chip=chip)).run(
            [*frames, broken])
        with pytest.raises(Exception) as err:  # noqa: PT011 - whatever the encoder raises
            for res in gen:
                out.append(res)
    with open_chip(CHIP) as chip:  # the sequential loop fails the same way on that frame
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip)
        for f in frames:
            pipe.step(f)
        with pytest.raises(type(err.value)):
            pipe.step(broken)
    assert [r.index for r in out] == [0, 1, 2]
    assert not _workers()


def test_only_the_neuromorphic_mode_overlaps():
    with pytest.raises(ConfigError, match="neuromorphic"):
        OverlappedPipeline(Pipeline(make_engine("dis-ultrafast"), mode="conventional"))
