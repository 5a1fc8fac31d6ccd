"""One frame step of the vision loop, with per-stage timings.

    frame -> grid -> Eq. 1-3 -> chip step (any `Chip`) -> Eq. 4 -> ROIs -> flow -> tasks

`res.rois` are the rectangles the flow was computed in; `res.task_rois` the tighter cue boxes
inside them where the tasks look for the moving objects (or, once the frames before the pair
bound the masks, in the ROIs: `Tasks.run`).

    from neuroflow_hil.driver.registry import open_chip
    from neuroflow_hil.vision.flow import make_engine
    from neuroflow_hil.vision.pipeline import Pipeline
    from neuroflow_hil.vision.sources import open_source

    with open_chip("sim://") as chip, open_source("synthetic:vehicle") as src:
        pipe = Pipeline(make_engine("farneback"), chip=chip)
        for frame in src:
            res = pipe.step(frame)      # FrameResult
            res.rois, res.flow, res.mask, res.boxes, res.timings_ms, res.scores

`mode="conventional"` (no chip needed) is the plain whole-frame loop: same engine and tasks,
no cues. The first frame only primes the loop (no flow, `res.flow is None`). In the
neuromorphic mode `res.flow` and `res.mask` come from pools that reuse an array only once
nothing references it (`vision/buffers.py`): keep a result and it stays intact.

Timings (ms): `grid_encode` (block means, Eq. 1-3), `chip` (pulses and read), `cues` (the
Eq. 4 threshold, applied to the currents, and the ROIs; the three sum to `cue_ms`; the
compiled kernels of `vision/cue_kernel.py` do the first and the last where available),
`inference`, one entry per task
(`tasks_ms`), `processing_ms` = cues + inference + tasks, and `wall` (`wall_ms`: the step's
wall time without scoring). `vision/overlap.py` runs the cue stage of the next frame on a
worker thread while this frame's flow is computed, with the same results. Scores (not timed) use the ground
truth of the previous frame for flow, mask and boxes (the flow lives on its grid) and the
current frame for the prediction's SSIM; a score without ground truth is None.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from time import perf_counter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision import metrics
from neuroflow_hil.vision.camera import CameraMotion, fit_flow
from neuroflow_hil.vision.cues import CueDetector, CueParams, Roi, roi_fraction
from neuroflow_hil.vision.encoder import Encoder, EncoderParams
from neuroflow_hil.vision.flow import FlowEngine
from neuroflow_hil.vision.frames import Box, Frame
from neuroflow_hil.vision.groundtruth import roi_truth
from neuroflow_hil.vision.readout import ChipStep, TemporalArray
from neuroflow_hil.vision.tasks import TASKS, TaskParams, Tasks

MODES = ("neuromorphic", "conventional")
CUE_STAGES = ("grid_encode", "chip", "cues")


@dataclass
class FrameResult:
    index: int
    mode: str
    rois: list[Roi] = field(default_factory=list)  # where the flow was computed
    task_rois: list[Roi] = field(default_factory=list)  # the cue boxes (see the module doc)
    roi_fraction: float = 0.0
    chip: ChipStep | None = None  # currents, Eq. 4 temporal image, active cells
    pulses: NDArray[np.float64] | None = None
    camera: CameraMotion | None = None  # the camera's motion from the previous frame
    full_frame: bool = False  # the flow was one full-frame call (the break-even rule)
    flow: NDArray[np.float32] | None = None
    prediction: NDArray[np.uint8] | None = None
    mask: NDArray[np.bool_] | None = None
    boxes: list[Box] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    scores: dict[str, float | None] = field(default_factory=dict)
    # the segmentation mask's pixel counts against the truth (for a sequence's scores)
    confusion: metrics.Confusion | None = None

    @property
    def primed(self) -> bool:
        """False for the first frame, which only primes the loop."""
        return self.flow is not None

    @property
    def cue_ms(self) -> float:
        return sum(self.timings_ms.get(k, 0.0) for k in CUE_STAGES)

    @property
    def inference_ms(self) -> float:
        return self.timings_ms.get("inference", 0.0)

    @property
    def tasks_ms(self) -> float:
        """The tasks, with the conventional mode's camera fit they work from."""
        return sum(self.timings_ms.get(k, 0.0) for k in (*TASKS, "camera"))

    @property
    def processing_ms(self) -> float:
        return self.cue_ms + self.inference_ms + self.tasks_ms

    @property
    def wall_ms(self) -> float:
        """Wall time of the frame's processing on the calling thread (scoring excluded): in
        `step` about `processing_ms`; overlapped, the hand-off, flow, tasks and the wait for
        the next frame's cue stage (`vision/overlap.py`)."""
        return self.timings_ms.get("wall", self.processing_ms)

    @property
    def cue_wait_ms(self) -> float:
        """Overlapped only: how long the main thread waited for the cue-stage worker."""
        return self.timings_ms.get("cue_wait", 0.0)


@dataclass
class CueResult:
    rois: list[Roi]
    task_rois: list[Roi]
    chip: ChipStep
    pulses: NDArray[np.float64]
    timings_ms: dict[str, float]
    camera: CameraMotion | None = None  # the encoder's camera estimate (camera reference)
    changed_share: float | None = None  # the share of pixels changed far beyond noise

    @property
    def cue_ms(self) -> float:
        return sum(self.timings_ms.values())


class Pipeline:
    """The per-frame loop. Keeps the previous frame; `step` is called once per frame."""

    def __init__(
        self,
        engine: FlowEngine,
        chip: Chip | None = None,
        mode: str = "neuromorphic",
        tasks: Sequence[str] = TASKS,
        encoder_params: EncoderParams | None = None,
        cue_params: CueParams | None = None,
        cue_settings: Mapping[str, Any] | None = None,
        task_params: TaskParams | None = None,
        score: bool = True,
    ) -> None:
        if mode not in MODES:
            raise ConfigError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        unknown = set(tasks) - set(TASKS)
        if unknown:
            raise ConfigError(f"unknown task(s) {', '.join(sorted(unknown))}; "
                              f"known: {', '.join(TASKS)}")
        if mode == "neuromorphic" and chip is None:
            raise ConfigError("the neuromorphic mode needs a chip (e.g. sim://)")
        self.engine = engine
        self.chip = chip
        self.mode = mode
        self.tasks = tuple(t for t in TASKS if t in tasks)
        self.encoder_params = encoder_params or EncoderParams()
        self.cue_params = cue_params
        # Changes over the cue parameters (the engine's defaults, or `cue_params`), e.g. from
        # `--cues min_long_side_px=384`.
        self.cue_settings = dict(cue_settings or {})
        self.runner = Tasks(task_params)
        self.score = score
        self._prev: Frame | None = None
        self._encoder: Encoder | None = None
        self._array: TemporalArray | None = None
        self._cues: CueDetector | None = None
        self._cue_params = CueParams()

    def _setup(self, shape: tuple[int, int]) -> None:
        if self.mode != "neuromorphic":
            return
        assert self.chip is not None
        self._encoder = Encoder(shape, self.chip.shape, self.encoder_params,
                                vmax_abs=self.chip.limits.vgs_max_abs_v)
        self._array = TemporalArray(self.chip, self._encoder)
        self._array.calibrate()
        cp = self.cue_params or CueParams(
            pad_px=self.engine.min_pad_px,
            min_side_px=self.engine.min_side_for(shape),
            min_long_side_px=self.engine.min_long_side_for(shape),
        )
        cp = replace(cp, **self.cue_settings)
        self._cue_params = cp
        self._cues = CueDetector(self._encoder.grid, cp)

    def prepare(self, shape: tuple[int, int]) -> None:
        """Set up (and calibrate the chip) for frames of `shape` now, so the first frame of a
        live stream does not carry the calibration in its latency."""
        if self._encoder is None:
            self._setup(shape)

    def cues(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8]) -> CueResult:
        """The cue stage alone on two grey frames (frame -> grid -> Eq. 1-3 -> chip step ->
        Eq. 4 -> ROIs), timed; `step` calls it, the benchmark also times it on its own."""
        if self.mode != "neuromorphic":
            raise ConfigError("the conventional mode has no cue stage")
        if self._encoder is None:
            self._setup(prev.shape[:2])
        assert self._encoder and self._array and self._cues
        t0 = perf_counter()
        enc = self._encoder.encode(prev, cur)
        t1 = perf_counter()
        currents = self._array.read(enc.pulses)
        t2 = perf_counter()
        active, rois, cores = self._cues.detect_currents(
            currents, self._array.threshold_a, enc.absdiff, enc.row_step, enc.common_mode,
            enc.speck_boxes)
        t3 = perf_counter()
        step = ChipStep(currents, active)
        timings = {"grid_encode": (t1 - t0) * 1e3, "chip": (t2 - t1) * 1e3,
                   "cues": (t3 - t2) * 1e3}
        return CueResult(rois, cores, step, enc.pulses, timings, enc.camera, enc.changed_share)

    def reset(self) -> None:
        """Forget the previous frame (a new scene starts priming again)."""
        self._prev = None
        self.runner.reset()

    def advance(self, frame: Frame) -> Frame | None:
        """Make `frame` the current one (its size checked against the earlier frames; the
        first one sets up and calibrates the chip) and return the previous one, if any."""
        prev = self._prev
        if prev is not None and prev.shape != frame.shape:
            raise ConfigError(f"frame {frame.index} is {frame.shape[1]}x{frame.shape[0]}, "
                              f"earlier frames were {prev.shape[1]}x{prev.shape[0]}")
        if self._encoder is None and self.mode == "neuromorphic":
            self._setup(frame.shape)
        self._prev = frame
        return prev

    def step(self, frame: Frame) -> FrameResult:
        prev = self.advance(frame)
        res = FrameResult(index=frame.index, mode=self.mode)
        if prev is None:
            return res
        t0 = perf_counter()
        cue = self.cues(prev.image, frame.image) if self.mode == "neuromorphic" else None
        self.flow_and_tasks(prev, frame, res, cue)
        res.timings_ms["wall"] = (perf_counter() - t0) * 1e3
        if self.score:
            res.scores = self.scores(prev, frame, res)
        return res

    def flow_and_tasks(self, prev: Frame, frame: Frame, res: FrameResult,
                       cue: CueResult | None) -> None:
        """The stages after the cue stage, into `res`: velocity inference (in the cue's ROIs,
        or on the whole frame without a cue) and the tasks, timed. Touches no chip, so it can
        run while another thread computes the next frame's cues (`vision/overlap.py`).

        In the ROIs the field is the engine's flow; outside them it is the camera's (zero for
        a still camera), so the whole field is the motion of the frame. Where the ROIs' crops
        would cost as much as one full-frame call (`CueParams.full_frame_share` of the frame),
        or where the motion is dense (`_dense`), the full call is made instead. Segmentation
        and tracking work on the flow relative to the camera's: in the conventional mode the
        camera's motion is fitted to the whole field."""
        t = res.timings_ms
        a, b = prev.image, frame.image
        cores: list[Roi] | None = None
        camera = None
        if cue is not None:
            t.update(cue.timings_ms)
            rois, cores = cue.rois, cue.task_rois
            camera = cue.camera if cue.camera is not None and cue.camera.moving else None
            res.chip, res.pulses, res.rois, res.task_rois = cue.chip, cue.pulses, rois, cores
            t0 = perf_counter()
            shape = frame.shape
            if rois and (self._crops_share(rois, shape) >= self._cue_params.full_frame_share
                         or self._dense(cue)):
                res.full_frame = True
                rois = res.rois = [Roi(0, 0, shape[1], shape[0])]
                flow = self.engine.calc(a, b)
            else:
                background = None if camera is None else camera.field()
                flow = self.engine.calc_rois(a, b, rois, out=background)
            res.roi_fraction = roi_fraction(rois, shape)
        else:
            res.roi_fraction = 1.0
            t0 = perf_counter()
            flow = self.engine.calc(a, b)
        t["inference"] = (perf_counter() - t0) * 1e3
        res.flow = flow
        if cue is None and set(self.tasks) - {"prediction"}:
            t0 = perf_counter()
            fitted = fit_flow(flow)  # the conventional mode's camera: from its own field
            camera = fitted if fitted.moving else None
            t["camera"] = (perf_counter() - t0) * 1e3
        res.camera = camera
        # With a moving camera the whole frame changes: the prediction warps all of it.
        predict_in = cores if camera is None else None
        res.prediction, res.mask, res.boxes = self.runner.run(
            self.tasks, a, b, flow, res.rois if cue else None, cores, camera, predict_in, t)

    def _dense(self, cue: CueResult) -> bool:
        """The dense-motion rule (`CueParams.dense_cells_share`, `dense_tracks_share`)."""
        p = self._cue_params
        camera = cue.camera
        if camera is not None and camera.moving:
            return camera.outlier_share >= p.dense_tracks_share
        active = cue.chip.active
        changed = cue.changed_share
        return (int(active.sum()) >= p.dense_cells_share * active.size
                and (changed is None or changed >= p.dense_pixels_share))

    def _crops_share(self, rois: list[Roi], shape: tuple[int, int]) -> float:
        """The share of the frame the engine's crops of `rois` cover."""
        return sum(self.engine.crop_of(r, shape).area for r in rois) / float(shape[0] * shape[1])

    def scores(self, prev: Frame, cur: Frame, res: FrameResult) -> dict[str, float | None]:
        """The result's accuracies against the ground truth (None where there is none), each
        only on the pixels the truth evaluates (`mask_valid`, `flow_valid`). ROI recall and
        precision take the moving pixels of both frames: the masks, else the pixels whose
        true flow is at least 0.5 px."""
        s: dict[str, float | None] = dict.fromkeys(metrics.FRAME_SCORES)
        assert res.flow is not None
        gt = prev.gt
        if gt is not None and gt.flow is not None:
            moving = gt.moving_flow_mask()
            s["epe_moving"] = metrics.epe(res.flow, gt.flow, moving)
            s["epe_all"] = metrics.epe(res.flow, gt.flow, gt.flow_valid)
            s["fl_all"] = metrics.fl_all(res.flow, gt.flow, gt.flow_valid)
        if res.prediction is not None:
            s["ssim"] = metrics.ssim(res.prediction, cur.image)
        if gt is not None and gt.mask is not None:
            if res.mask is not None:
                s["pa"] = metrics.pixel_accuracy(res.mask, gt.mask, gt.mask_valid)
                s["pa_background"] = metrics.pa_background(gt.mask, gt.mask_valid)
                seg = res.confusion = metrics.Confusion.of(res.mask, gt.mask, gt.mask_valid)
                s["seg_precision"], s["seg_recall"] = seg.precision, seg.recall
                s["f_measure"] = seg.f_measure
            if "tracking" in self.tasks:
                s["iou"] = metrics.boxes_iou(res.boxes, gt.boxes, gt.mask_valid)
                # the same boxes with the unevaluated pixels counted as background
                s["iou_all_pixels"] = metrics.boxes_iou(res.boxes, gt.boxes)
        truth = roi_truth(gt, cur.gt) if self.mode == "neuromorphic" else None
        if truth is not None:
            s.update(metrics.roi_scores(truth[0], res.rois, truth[1]))
        return s
