"""A software peer of the chip's cue stage: host-only change detection, no chip.

What a software user would do without the chip to find where the scene changed:

    |I(t) - I(t-1)| (cv2.absdiff) -> threshold from the frame's own noise -> 3 x 3 opening
    -> connected components (outer contours) -> boxes -> boxes at most `split_gap_px` apart
       joined (one object's fragments, as the chip's cue stage joins them)

and then exactly the chip's rules from box to flow ROI (`vision.cues`): the box padded by
`task_pad_px` is where the tasks look, padded by `pad_px` and grown to the engine's minimum
sides (`min_side_px`, `min_long_side_px`) it is where the flow is computed, and both lists are
merged until nothing overlaps. The `CueParams` are built as `Pipeline` builds them for the
chip: the engine's padding and minimum sides for this frame size, then the `--cues` changes.
So the benchmark's peer row differs from the chip's only in how change is detected.
`PeerPipeline` runs the loop after it as the chip's neuromorphic loop does (the engine's
`calc_rois` on the peer's ROIs, the tasks in its task boxes, the same scores).

Threshold: the noise of the difference is read off a histogram of every `sample_step`-th
pixel of every `sample_step`-th row (40 000 pixels of an 800 x 800 frame), whose quartiles are
taken to be noise (anything that moves covers far less than a quarter of the frame). |d| for
d ~ N(0, s^2) has its quartiles at 0.319 s and 1.150 s, so s = (q75 - q25) / 0.832, and the
threshold is the median plus `noise_z` (4) times s, at least `min_level` grey levels (the
level from which the chip's cue stage counts a pixel as changed). A global brightness change
moves the median and widens the spread, so the threshold follows it as it follows the sensor.
The quantiles are interpolated inside the histogram's bins: the differences are integers,
and the noise of a clean sensor spans only a few levels. A Gaussian difference passes the
threshold (0.67 s + 4 s) with a chance of 3 * 10^-6; the 3 x 3 opening removes what passes alone, and
components whose box is under `min_area_px` are dropped. On the synthetic scenes without
objects (noise 2 grey levels, drift, sway) nothing is left, frame after frame.

Why frame differencing and not a background subtractor (cv2.createBackgroundSubtractorMOG2,
3 x 3 opening and the same boxes after it, measured on this machine, one OpenCV thread): MOG2
updates a mixture on every pixel, 9.2 ms a frame on 800 x 800 (synthetic:vehicle) against
0.6 ms here, 1.35 ms on CDnet's 320 x 240 against 0.3 ms; its first frame is all foreground;
and it answers another question (what differs from the background it has learnt, into which
a car present from the start or one that stops is taken) than the chip (what changed since the
previous frame): on the 12-frame CDnet highway cut its ROIs held 0.88 of the moving
pixels, frame differencing's 0.98.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from time import perf_counter
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision import metrics
from neuroflow_hil.vision.cues import CueParams, Roi, merge_rois, roi_fraction, rois_of_boxes
from neuroflow_hil.vision.flow import FlowEngine
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.groundtruth import roi_truth
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.settings import check_range
from neuroflow_hil.vision.tasks import TASKS, TaskParams, Tasks

#: What the benchmark's peer row calls the method.
METHOD = "frame differencing"
#: Half-normal quantiles: |d| for d ~ N(0, s^2) has its quartiles at 0.319 s and 1.150 s.
_HALF_NORMAL_Q25, _HALF_NORMAL_Q75 = 0.3186, 1.1503


@dataclass(frozen=True)
class PeerParams:
    noise_z: float = 4.0  # threshold: the median |d| plus this many noise deviations ...
    min_level: float = 8.0  # ... and at least this many grey levels
    open_px: int = 3  # side of the opening's square kernel (0: no opening)
    min_area_px: int = 16  # smaller components (after the opening) are noise
    sample_step: int = 4  # the noise histogram reads every Nth pixel of every Nth row

    def __post_init__(self) -> None:
        for name in ("noise_z", "min_level", "open_px", "min_area_px"):
            check_range("peer", name, getattr(self, name), lo=0)
        check_range("peer", "sample_step", self.sample_step, lo=1)


@dataclass
class PeerCues:
    """One frame pair through the peer: flow ROIs, the tasks' boxes, what was found."""

    rois: list[Roi]  # where the flow is computed (padded, grown, merged)
    task_rois: list[Roi]  # the boxes plus `task_pad_px`, merged (where the tasks look)
    boxes: list[Roi]  # the change boxes themselves
    threshold: float  # grey levels
    cue_ms: float  # the whole detection, frames to ROIs
    timings_ms: dict[str, float] = field(default_factory=dict)


def cue_params_for(engine: FlowEngine, shape: tuple[int, int],
                   cue_params: CueParams | None = None,
                   cue_settings: Mapping[str, Any] | None = None) -> CueParams:
    """The ROI rules the chip's cue stage uses with `engine` on frames of `shape`: as
    `Pipeline` builds them (the engine's padding and minimum sides, or `cue_params`, then
    the `cue_settings` changes)."""
    cp = cue_params or CueParams(
        pad_px=engine.min_pad_px,
        min_side_px=engine.min_side_for(shape),
        min_long_side_px=engine.min_long_side_for(shape),
    )
    return replace(cp, **dict(cue_settings or {}))


def join_close(boxes: list[Roi], gap: int) -> list[Roi]:
    """Union boxes at most `gap` px apart on both axes, as the chip's cue stage joins the
    boxes of one component (fragments of one object: the difference of a uniform object shows
    its leading and trailing edges)."""
    if len(boxes) < 2:
        return list(boxes)
    # Grown (unclipped) by lo before and hi after, two boxes overlap iff their gap <= lo + hi - 1.
    lo, hi = gap // 2 + 1, gap - gap // 2
    grown = [Roi(b.x0 - lo, b.y0 - lo, b.x1 + hi, b.y1 + hi) for b in boxes]
    return [Roi(r.x0 + lo, r.y0 + lo, r.x1 - hi, r.y1 - hi) for r in merge_rois(grown)]


class FrameDifferencePeer:
    """Host-only change detection on two consecutive grey frames, with the chip's ROI rules.

        peer = FrameDifferencePeer.for_engine(engine, frame.shape, cue_settings=...)
        cues = peer.detect(prev.image, cur.image)   # PeerCues: .rois, .task_rois, .cue_ms
    """

    method = METHOD

    def __init__(self, shape: tuple[int, int], cue_params: CueParams,
                 params: PeerParams | None = None) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.cue_params = cue_params
        self.params = p = params or PeerParams()
        self._kernel = (cv2.getStructuringElement(cv2.MORPH_RECT, (p.open_px, p.open_px))
                        if p.open_px > 1 else None)
        self._diff = np.empty(self.shape, np.uint8)
        self._mask = np.empty(self.shape, np.uint8)

    @classmethod
    def for_engine(cls, engine: FlowEngine, shape: tuple[int, int],
                   cue_params: CueParams | None = None,
                   cue_settings: Mapping[str, Any] | None = None,
                   params: PeerParams | None = None) -> FrameDifferencePeer:
        """The peer with the ROI rules the chip's cue stage would use with `engine`."""
        return cls(shape, cue_params_for(engine, shape, cue_params, cue_settings), params)

    def threshold(self, diff: NDArray[np.uint8]) -> float:
        """Grey levels above which a pixel of |I(t) - I(t-1)| counts as changed."""
        p = self.params
        s = p.sample_step
        hist = cv2.calcHist([diff[::s, ::s]], [0], None, [256], [0, 256]).ravel()
        cum = np.cumsum(hist)
        n = float(cum[-1])
        q25, q50, q75 = (_hist_quantile(cum, n, q) for q in (0.25, 0.5, 0.75))
        sd = max(q75 - q25, 0.0) / (_HALF_NORMAL_Q75 - _HALF_NORMAL_Q25)
        return max(p.min_level, q50 + p.noise_z * sd)

    def change_boxes(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8]) -> tuple[list[Roi], float]:
        """The boxes of what changed from `prev` to `cur`, and the threshold used."""
        if prev.shape[:2] != self.shape or cur.shape[:2] != self.shape:
            raise ValueError(f"frames of {prev.shape[:2]} / {cur.shape[:2]}, the peer was set up "
                             f"for {self.shape}")
        p = self.params
        diff = cv2.absdiff(prev, cur, dst=self._diff)
        level = self.threshold(diff)
        # THRESH_BINARY keeps what is strictly above the level.
        mask = cv2.threshold(diff, level, 255, cv2.THRESH_BINARY, dst=self._mask)[1]
        if self._kernel is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel, dst=self._mask)
        # The outer contours' bounding rectangles are the 8-connected components' boxes (a
        # component inside another's hole lies inside its box); findContours takes 0.15 ms
        # on 800 x 800 where connectedComponentsWithStats takes ~5 ms (OpenCV 5.1, 1 thread).
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        boxes = []
        for c in contours:
            x, y, w, h = cv2.boundingRect(c)
            if w * h >= p.min_area_px:
                boxes.append(Roi(x, y, x + w, y + h))
        return join_close(boxes, self.cue_params.split_gap_px), level

    def detect(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8]) -> PeerCues:
        """Change detection and the ROI rules on two grey frames, timed."""
        t0 = perf_counter()
        boxes, level = self.change_boxes(prev, cur)
        t1 = perf_counter()
        rois, cores = rois_of_boxes(boxes, self.cue_params, self.shape)
        t2 = perf_counter()
        timings = {"detect": (t1 - t0) * 1e3, "rois": (t2 - t1) * 1e3}
        return PeerCues(rois, cores, boxes, level, (t2 - t0) * 1e3, timings)


class PeerPipeline:
    """The neuromorphic loop with the software peer in the chip's place: per frame the peer's
    ROIs, the engine's flow in them (`calc_rois`) and the tasks in the peer's task boxes.

    Its `FrameResult`s have mode "neuromorphic" (ROI-restricted results, parked and scored
    like the chip loop's) and one cue stage, `cues` (the peer's whole detection, frames to
    ROIs), so `cue_ms`, `inference_ms` and `processing_ms` mean what they mean for the chip
    loop. `scores` are the chip loop's: the same accuracies and the ROI recall and precision
    against the same truth (`groundtruth.roi_truth`)."""

    def __init__(self, engine: FlowEngine, tasks: Sequence[str] = TASKS,
                 cue_params: CueParams | None = None,
                 cue_settings: Mapping[str, Any] | None = None,
                 peer_params: PeerParams | None = None,
                 task_params: TaskParams | None = None, score: bool = True) -> None:
        # Task names and order checked and kept as the chip loop does; its scores on a result
        # (all but the ROI ones, which a conventional loop has no ROIs for).
        self._scorer = Pipeline(engine, mode="conventional", tasks=tasks, score=False)
        self.engine = engine
        self.tasks = self._scorer.tasks
        self.cue_params = cue_params
        self.cue_settings = dict(cue_settings or {})
        self.peer_params = peer_params
        self.runner = Tasks(task_params)
        self.score = score
        self.peer: FrameDifferencePeer | None = None
        self._prev: Frame | None = None

    def step(self, frame: Frame) -> FrameResult:
        prev = self._prev
        if prev is not None and prev.shape != frame.shape:
            raise ConfigError(f"frame {frame.index} is {frame.shape[1]}x{frame.shape[0]}, "
                              f"earlier frames were {prev.shape[1]}x{prev.shape[0]}")
        if self.peer is None:
            self.peer = FrameDifferencePeer.for_engine(self.engine, frame.shape, self.cue_params,
                                                       self.cue_settings, self.peer_params)
        self._prev = frame
        res = FrameResult(index=frame.index, mode="neuromorphic")
        if prev is None:
            return res
        t = res.timings_ms
        a, b = prev.image, frame.image
        t0 = perf_counter()
        cue = self.peer.detect(a, b)
        t["cues"] = cue.cue_ms
        res.rois, res.task_rois = cue.rois, cue.task_rois
        res.roi_fraction = roi_fraction(cue.rois, frame.shape)
        t1 = perf_counter()
        flow = self.engine.calc_rois(a, b, cue.rois)
        t["inference"] = (perf_counter() - t1) * 1e3
        res.flow = flow
        cores = cue.task_rois
        # the chip loop's tasks, on the peer's boxes
        res.prediction, res.mask, res.boxes = self.runner.run(
            self.tasks, a, b, flow, cue.rois, cores, None, cores, t)
        t["wall"] = (perf_counter() - t0) * 1e3
        if self.score:
            res.scores = self.scores(prev, frame, res)
        return res

    def scores(self, prev: Frame, cur: Frame, res: FrameResult) -> dict[str, float | None]:
        """The chip loop's scores (`Pipeline.scores`) of a peer result."""
        s = self._scorer.scores(prev, cur, res)
        truth = roi_truth(prev.gt, cur.gt)
        if truth is not None:
            s.update(metrics.roi_scores(truth[0], res.rois, truth[1]))
        return s


def _hist_quantile(cum: NDArray[np.float32], n: float, q: float) -> float:
    """The q-quantile of integer values with cumulative counts `cum`, interpolated inside
    the bin (the differences are integers: a plain quantile would jump a level at a time)."""
    target = q * n
    k = int(np.searchsorted(cum, target))
    below = float(cum[k - 1]) if k > 0 else 0.0
    count = float(cum[k]) - below
    return k + ((target - below) / count if count > 0 else 0.0) - 0.5
