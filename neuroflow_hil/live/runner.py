"""One live run from names: open the source and the chip, build the pipeline, stream, clean up.

This is what `neuroflow-hil demo` and `scripts/bench_live.py` call; the loop itself
(`run_live`) knows nothing about sources or pipelines.
"""

from __future__ import annotations

import contextlib
import itertools
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ChipError, ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.live.loop import LiveOptions, LiveReport, run_live
from neuroflow_hil.live.scoring import ScoreWorker
from neuroflow_hil.live.step import Step, StepView
from neuroflow_hil.live.timed_chip import TimedChip
from neuroflow_hil.live.web import LiveView, parse_bind
from neuroflow_hil.vision.colorwheel import flow_to_color
from neuroflow_hil.vision.cues import parse_cue_settings
from neuroflow_hil.vision.encoder import EncoderParams
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.sources import FrameSource, open_source
from neuroflow_hil.vision.tasks import TASKS

TASK_CHOICES = (*TASKS, "all")
# Flow speed (px/frame) shown at full saturation: the synthetic scenes move 10-20 px per frame.
OVERLAY_MAX_FLOW = 20.0


@dataclass(frozen=True)
class FlowColours:
    """The Middlebury colour code at a fixed saturation speed, so every ROI and every frame use
    one scale (the overlay's legend reads `max_flow`)."""

    max_flow: float

    def __call__(self, flow: NDArray[np.float32]) -> NDArray[np.uint8]:
        return flow_to_color(flow, max_flow=self.max_flow)


colour_code = FlowColours(OVERLAY_MAX_FLOW)


@dataclass
class RunConfig:
    source: str = "synthetic:vehicle"
    gt: str | None = None  # ground truth of a file or folder source (`open_source`'s gt)
    chip_url: str = "sim://"
    engine: str = "dis-fast"
    task: str = "all"
    out_dir: str | Path = "out/demo"
    frames: int | None = None
    realtime: bool = False
    fps: float | None = None  # None: the source's own rate
    show: bool = False
    preload: bool = False  # read the whole source into memory first (benchmarks)
    score: bool = False  # accuracy against ground truth per frame (costs latency)
    snapshot: int | None = None  # also save this processed frame as a PNG
    progress: bool = True
    serve: str | None = None  # [HOST:]PORT of a live view in the browser (web.LiveView)
    record_every: int = 1  # draw and record every N-th frame
    record_scale: float = 1.0  # ... at this share of its size
    encoder: str = ""  # Eq. 1-3 settings, KEY=VALUE,... (EncoderParams.parse)
    cues: str = ""  # cue settings over the engine's defaults (parse_cue_settings)


def _tasks(task: str) -> tuple[str, ...]:
    if task == "all":
        return TASKS
    if task not in TASKS:
        raise ConfigError(f"unknown task {task!r}; choose one of {', '.join(TASK_CHOICES)}")
    return (task,)


def _view(res: FrameResult, chip_ms: dict[str, float], tasks: tuple[str, ...]) -> StepView:
    t = res.timings_ms
    timings: dict[str, float] = {}
    if "grid_encode" in t:
        timings["grid"] = t["grid_encode"]
        timings.update(chip_ms)
        # The pipeline's chip stage also decodes Eq. 4 and thresholds; that is host work.
        timings["decode"] = max(t.get("chip", 0.0) - sum(chip_ms.values()), 0.0)
        timings["cues"] = t.get("cues", 0.0)
    if "inference" in t:
        timings["flow"] = t["inference"]
        timings["task"] = sum(t.get(k, 0.0) for k in tasks)
        for k in tasks:
            timings[f"task_{k}"] = t.get(k, 0.0)
    extra: dict[str, Any] = {"index": res.index}
    if res.scores:
        extra["scores"] = res.scores
    return StepView(
        rois=[(r.x0, r.y0, r.width, r.height) for r in res.rois],
        roi_fraction=res.roi_fraction,
        timings_ms=timings,
        array_state=res.chip.temporal if res.chip is not None else None,
        flow=res.flow,
        mask=res.mask,
        boxes=list(res.boxes),
        extra=extra,
    )


class PipelineStats:
    """The pipeline's own figures over the run (as `neuroflow-hil bench` reports them). The
    scores may arrive from the scoring thread (`add_scores`)."""

    SCORES = ("recall", "epe_moving", "ssim", "pa", "iou", "f_measure")

    def __init__(self) -> None:
        self.cue_ms: list[float] = []
        self.inference_ms: list[float] = []
        self.processing_ms: list[float] = []
        self.frames_with_roi = 0
        self.scores: dict[str, list[float]] = {k: [] for k in self.SCORES}
        self._lock = threading.Lock()

    def add(self, res: FrameResult) -> None:
        if not res.primed:
            return
        self.cue_ms.append(res.cue_ms)
        self.inference_ms.append(res.inference_ms)
        self.processing_ms.append(res.processing_ms)
        self.frames_with_roi += bool(res.rois)
        self.add_scores(res)

    def add_scores(self, res: FrameResult) -> None:
        with self._lock:
            for k in self.SCORES:
                v = res.scores.get(k)
                if v is not None:
                    self.scores[k].append(float(v))

    def summary(self) -> dict[str, Any]:
        def med(xs: list[float]) -> float | None:
            return float(np.median(xs)) if xs else None

        return {
            "cue_ms": med(self.cue_ms),
            "inference_ms": med(self.inference_ms),
            "processing_ms": med(self.processing_ms),
            "frames_with_roi": self.frames_with_roi,
            **{k: (float(np.mean(v)) if v else None) for k, v in self.scores.items()},
        }


def pipeline_step(pipe: Pipeline, chip: TimedChip, stats: PipelineStats | None = None,
                  scorer: ScoreWorker | None = None) -> Step:
    """Adapt `Pipeline.step` to what the loop consumes; with `scorer`, each result is offered
    to the scoring thread (the pipeline itself then does not score)."""
    last: list[Frame] = []

    def step(frame: Frame) -> StepView:
        chip.take_timings()
        res = pipe.step(frame)
        if stats is not None:
            stats.add(res)
        view = _view(res, chip.take_timings(), pipe.tasks)
        if scorer is not None:
            if last and res.primed:
                scorer.offer(last[0], frame, res)
            last[:] = [frame]
        return view

    return step


def _frames(src: FrameSource, pipe: Pipeline, preload: bool) -> Iterator[Frame]:
    """Set the pipeline up (chip calibration included) on the first frame's size before the
    clock starts; the first frame then goes through the loop like every other."""
    it = iter(src)
    try:
        first = next(it)
    except StopIteration:
        raise ConfigError(f"frame source {src.name!r} has no frames") from None
    pipe.prepare(first.shape)
    frames = itertools.chain([first], it)
    return iter(list(frames)) if preload else frames


def run_configured(cfg: RunConfig, say: Callable[[str], None] = print) -> LiveReport:
    """Run the live loop as `cfg` says; user mistakes raise `ChipError`s (one-line errors),
    everything that happens once frames flow is in the returned report."""
    tasks = _tasks(cfg.task)
    encoder_params = EncoderParams.parse(cfg.encoder)
    cue_settings = parse_cue_settings(cfg.cues)
    engine = make_engine(cfg.engine)
    live = cfg.source.startswith("camera:")
    with open_source(cfg.source, gt=cfg.gt, max_frames=cfg.frames) as src:
        chip = open_chip(cfg.chip_url)
        try:
            timed = TimedChip(chip)
            # The loop never waits for scores: a thread scores what it can (`bench` scores
            # every frame, after the timed ones).
            off_path = cfg.score
            pipe = Pipeline(engine, chip=timed, tasks=tasks, score=cfg.score and not off_path,
                            encoder_params=encoder_params, cue_settings=cue_settings)
            stats = PipelineStats()
            scorer = ScoreWorker(pipe, stats.add_scores) if off_path else None
            frames = _frames(src, pipe, cfg.preload)
            fps = cfg.fps or src.fps or 25.0
            opts = LiveOptions(
                realtime=cfg.realtime,
                fps=fps,
                max_frames=cfg.frames,
                live_source=live,
                show=cfg.show,
                progress=cfg.progress,
                total_hint=len(src) or None,
                snapshot=cfg.snapshot,
                record_every=cfg.record_every,
                record_scale=cfg.record_scale,
            )

            def info() -> dict[str, Any]:
                if scorer is not None:  # the frame being scored is finished first
                    scorer.close()
                scoring = scorer.summary() if scorer is not None else {
                    "scored": len(stats.cue_ms) if cfg.score else 0, "offered": len(stats.cue_ms)}
                return {"source": cfg.source, "engine": cfg.engine, "tasks": list(tasks),
                        "scoring": "off the loop (a sample)" if scorer is not None
                        else "inline" if cfg.score else "off", **scoring, **stats.summary()}

            view = None
            if cfg.serve is not None:
                view = LiveView(*parse_bind(cfg.serve))
                view.publish(None, {"chip": f"{timed.scheme}://", "source": cfg.source,
                                    "engine": cfg.engine, "frame": 0, "state": "starting"})
                say(f"live view: {view.start()}")
            try:
                report = run_live(
                    frames, pipeline_step(pipe, timed, stats, scorer), timed, cfg.out_dir,
                    opts, colour_code, say, run_info=info, live_view=view,
                )
            finally:
                if scorer is not None:
                    scorer.close()
                if view is not None:
                    view.close()
        finally:
            with contextlib.suppress(ChipError):  # a lost link: the report already says so
                chip.close()
            engine.close()
    return report
