"""The paper's downstream tasks on a flow field, over the whole frame or over ROIs only.

- motion prediction: the frame at t is predicted from the frame at t-1 and the flow by a Lanczos
  warp (cv2.INTER_LANCZOS4); scored by SSIM against the real frame t;
- segmentation: flow -> polar (magnitude, angle) -> HSV (hue = direction, value = speed) ->
  threshold -> erosion -> dilation -> mask; scored by pixel accuracy;
- tracking: polar -> threshold -> morphological opening -> contours -> boxes -> non-maximum
  suppression; scored by IoU against the true boxes.

`rois=None` is the conventional mode (the whole frame); a list restricts the work to the ROIs.
Segmentation and tracking take the flow relative to the camera: `camera`'s own flow
(vision/camera.py) is subtracted first, so what moves with the camera is still.
Their speed threshold follows the data (`Tasks.speed_threshold`): at least `min_speed_px`, and
with a moving camera at least `residual_factor` times the camera model's residual (how
uncertain a still background's flow is under that model), with a still one at least
`background_factor` times the median speed of the flow where the engine ran (most of it
background: what the engine reports for things that do not move).

With a still camera the two tasks also ask the frames for evidence (`Tasks.evidence`): a pixel
moves only within `evidence_px` of a pixel whose brightness changed by more than `evidence_z`
noise scales (after the global brightness offset), the noise and offset read from the frame
pair itself. Flow engines spread an object's motion onto the plain road or wall beside it
(their windows and regularisation), where the frames do not change at all; without this the
masks and boxes grow by that halo. A moving camera changes every textured pixel, so there the
camera model's residual sets the threshold alone.

The evidence also asks the frames before the pair (`history_frames`, the previous frame
counted): a pixel of the previous frame moves only near one that differs from the oldest of
them beyond the range that frame spans within a pixel, by more than the same level. An edge
swaying by a fraction of a pixel comes back, so it stays within that range; a thing that moves
at `min_speed_px` or faster has left it over the frames held. It also tells an object in the
previous frame from the strip it moves into, which was plain road in both. Segmentation asks it
of every pixel; tracking of each blob, which it boxes by those pixels (a plain object whose
interior did not change stays one box).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.vision.buffers import ZeroPool
from neuroflow_hil.vision.camera import CameraMotion, ChangeStats
from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.frames import Box
from neuroflow_hil.vision.settings import check_range

TASKS = ("prediction", "segmentation", "tracking")
#: The background speed is read on every SPEED_SAMPLE-th pixel each way, from at least
#: MIN_SPEED_SAMPLES of them.
SPEED_SAMPLE = 4
MIN_SPEED_SAMPLES = 64
#: The evidence's noise and offset are read from about this many pixels of the pair, spread
#: over the frame (a fixed cost whatever the frame size).
EVIDENCE_SAMPLES = 4096
#: The frames before the pair are asked once at least this many are held (the previous frame
#: counted): the oldest of them is then at least one frame before it.
MIN_HISTORY = 2


@dataclass(frozen=True)
class TaskParams:
    min_speed_px: float = 0.15  # segmentation / tracking: slower pixels are background
    vmax_px: float = 16.0  # speed that maps to HSV value 255
    kernel: int = 3  # erosion / dilation kernel (segmentation)
    open_kernel: int = 5  # opening kernel (tracking)
    close_kernel: int = 3  # closing before it, with the frames' evidence (0: none)
    min_box_area: int = 40  # px: smaller contours are noise
    nms_iou: float = 0.3
    residual_factor: float = 3.0  # the speed threshold over the camera model's residual
    background_factor: float = 3.0  # ... and over the flow's median speed (a still camera)
    evidence_z: float = 5.0  # a still camera: a moving pixel's brightness changed this many
    evidence_min_level: float = 2.0  # ... noise scales, and at least this (grey levels),
    evidence_px: int = 1  # ... within this many pixels (0: no evidence asked)
    history_frames: int = 14  # ... and it differs from the oldest of this many frames (0: not)
    min_moved_px: int = 3  # tracking: a blob holds at least this many such pixels

    def __post_init__(self) -> None:
        check_range("tasks", "evidence_z", self.evidence_z, lo=0)
        check_range("tasks", "evidence_min_level", self.evidence_min_level, lo=0)
        check_range("tasks", "evidence_px", self.evidence_px, lo=0)
        check_range("tasks", "close_kernel", self.close_kernel, lo=0)
        check_range("tasks", "history_frames", self.history_frames, lo=0, hi=64)
        check_range("tasks", "min_moved_px", self.min_moved_px, lo=1)


@dataclass(frozen=True)
class Evidence:
    """What a still camera's frame pair says moved: the pixels whose brightness changed by
    more than `level` grey levels after the global `offset` (see the module doc)."""

    prev: NDArray[np.uint8]
    cur: NDArray[np.uint8]
    offset: int  # grey levels, taken out of cur - prev
    level: float  # grey levels
    grow: NDArray[np.uint8]  # the kernel that grows a change to the pixels near it
    # the oldest frame held before the pair (see the module doc), None until there is one
    old: NDArray[np.uint8] | None = None
    # the grown masks made, by region: segmentation and tracking ask for the same ones
    _near: dict[tuple[int, ...], NDArray[np.uint8]] = field(
        default_factory=dict, compare=False, repr=False)
    _moved: dict[tuple[int, ...], NDArray[np.uint8]] = field(
        default_factory=dict, compare=False, repr=False)

    def changed(self, ys: slice, xs: slice) -> NDArray[np.uint8]:
        """255 where the region's brightness changed beyond the level."""
        a, b = self.prev[ys, xs], self.cur[ys, xs]
        if self.offset:
            a = (cv2.add if self.offset > 0 else cv2.subtract)(a, abs(self.offset))
        diff = cv2.absdiff(a, b)
        return cv2.threshold(diff, int(np.floor(self.level)), 255, cv2.THRESH_BINARY)[1]

    def near(self, ys: slice, xs: slice) -> NDArray[np.uint8]:
        """255 near (`grow`) where the region's brightness changed. Read only: the same
        mask is handed out again for the same region."""
        key = (ys.start, ys.stop, xs.start, xs.stop)
        m = self._near.get(key)
        if m is None:
            m = self._near[key] = cv2.dilate(self.changed(ys, xs), self.grow)
        return m

    def moved_on(self, ys: slice, xs: slice) -> NDArray[np.uint8] | None:
        """255 near (`grow`) the region's pixels of the previous frame that differ from `old`
        beyond the range `old` spans within a pixel of them, by more than the level; None
        without `old`. Read only, as `near`."""
        if self.old is None:
            return None
        key = (ys.start, ys.stop, xs.start, xs.stop)
        m = self._moved.get(key)
        if m is None:
            old, prev = self.old[ys, xs], self.prev[ys, xs]
            lo, hi = cv2.erode(old, _PIXEL), cv2.dilate(old, _PIXEL)
            level = int(np.floor(self.level))
            over = cv2.threshold(cv2.subtract(prev, hi), level, 255, cv2.THRESH_BINARY)[1]
            under = cv2.threshold(cv2.subtract(lo, prev), level, 255, cv2.THRESH_BINARY)[1]
            m = self._moved[key] = cv2.dilate(cv2.bitwise_or(over, under), self.grow)
        return m


_PIXEL = np.ones((3, 3), np.uint8)  # the range a frame spans within a pixel


def _regions(shape: tuple[int, int], rois: Sequence[Roi] | None) -> list[tuple[slice, slice]]:
    if rois is None:
        return [(slice(0, shape[0]), slice(0, shape[1]))]
    return [r.slices() for r in rois]


def flow_hsv(flow: NDArray[np.float32], vmax_px: float) -> NDArray[np.uint8]:
    """Polar coordinates of the flow as an HSV image: hue = direction, value = speed."""
    mag, ang = cv2.cartToPolar(flow[..., 0], flow[..., 1], angleInDegrees=True)
    hsv = np.empty((*flow.shape[:2], 3), np.uint8)
    hsv[..., 0] = (ang * 0.5).astype(np.uint8)
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(mag * (255.0 / vmax_px), 0, 255).astype(np.uint8)
    return hsv


def _speed_mask(flow: NDArray[np.float32], p: TaskParams, min_speed: float) -> NDArray[np.uint8]:
    hsv = flow_hsv(flow, p.vmax_px)
    v_lo = min(int(np.ceil(min_speed * 255.0 / p.vmax_px)), 255)
    return cv2.inRange(hsv, (0, 0, v_lo), (180, 255, 255))


def _morph(m: NDArray[np.uint8], op: int, kernel: NDArray[np.uint8], ys: slice, xs: slice,
           shape: tuple[int, int]) -> NDArray[np.uint8]:
    """`cv2.morphologyEx(m, op, kernel)` of the region (ys, xs) of a frame of `shape`'s mask.
    Beyond a region edge inside the frame is background: what a cue box cuts is not what it
    holds (a swaying post beside a ball), and an opening must not keep a sliver of it there
    (OpenCV's erosion takes the outside for set). Beyond the frame's own edge the mask goes
    on as at the edge, as OpenCV takes it: a car entering the frame is still a car."""
    H, W = shape
    cut = (ys.start > 0, ys.stop < H, xs.start > 0, xs.stop < W)
    if not any(cut):
        return cv2.morphologyEx(m, op, kernel)
    ry, rx = kernel.shape[0] // 2, kernel.shape[1] // 2
    h, w = m.shape
    grown = cv2.copyMakeBorder(m, ry, ry, rx, rx, cv2.BORDER_REPLICATE)
    if cut[0]:
        grown[:ry] = 0
    if cut[1]:
        grown[ry + h :] = 0
    if cut[2]:
        grown[:, :rx] = 0
    if cut[3]:
        grown[:, rx + w :] = 0
    return cv2.morphologyEx(grown, op, kernel)[ry : ry + h, rx : rx + w]


def _relative(flow: NDArray[np.float32], camera: CameraMotion | None, ys: slice, xs: slice
              ) -> NDArray[np.float32]:
    """The flow of a region relative to the camera's (the region itself without a camera)."""
    if camera is None or not camera.moving:
        return flow[ys, xs]
    return cv2.subtract(flow[ys, xs], camera.flow(region=(ys, xs)))


class Tasks:
    def __init__(self, params: TaskParams | None = None) -> None:
        self.p = params or TaskParams()
        self._k_seg = np.ones((self.p.kernel, self.p.kernel), np.uint8)
        self._k_open = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.p.open_kernel,) * 2)
        self._k_close = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.p.close_kernel,) * 2)
                         if self.p.close_kernel > 1 else None)
        self._grid_cache: NDArray[np.float32] | None = None
        self._masks = ZeroPool(np.bool_)
        self._background_speed = 0.0  # the flow's speed on still background, last measured
        r = self.p.evidence_px
        self._k_evidence = (np.ones((3, 3), np.uint8) if r == 1 else
                            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2))
        # the frames up to the pair's first, for the evidence (references: a stream's frames
        # are not written again)
        self._history: deque[NDArray[np.uint8]] = deque(maxlen=max(self.p.history_frames, 1))

    def reset(self) -> None:
        """Forget the frames held (a new scene)."""
        self._history.clear()

    def _hold(self, prev: NDArray[np.uint8] | None) -> NDArray[np.uint8] | None:
        """Hold `prev` (None: a frame the evidence cannot ask, after which the frames held
        no longer line up) and return the oldest frame held, where the evidence may ask it."""
        history = self._history
        if prev is None or self.p.history_frames == 0:
            history.clear()
            return None
        if history and history[-1].shape != prev.shape:
            history.clear()
        history.append(prev)
        return history[0] if len(history) >= MIN_HISTORY else None

    def evidence(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8],
                 camera: CameraMotion | None = None) -> Evidence | None:
        """The frames' evidence of motion for `segment` and `track` (None with a moving
        camera, without grey 8-bit frames, or when turned off). Each call holds `prev` as the
        newest frame before the next pair."""
        p = self.p
        still_grey = ((camera is None or not camera.moving)
                      and prev.dtype == np.uint8 and prev.ndim == 2)
        old = self._hold(prev if still_grey else None)
        if (p.evidence_px == 0 or not still_grey or cur.dtype != np.uint8
                or prev.shape != cur.shape):
            return None
        h, w = prev.shape
        step = max(1, int(np.sqrt(h * w / EVIDENCE_SAMPLES)))
        stats = ChangeStats.of(prev[::step, ::step], cur[::step, ::step])
        offset = int(round(stats.offset))
        level = max(p.evidence_z * stats.noise_s, p.evidence_min_level)
        return Evidence(prev, cur, offset, level, self._k_evidence, old)

    def run(self, names: Sequence[str], prev: NDArray[np.uint8], cur: NDArray[np.uint8],
            flow: NDArray[np.float32], rois: Sequence[Roi] | None, cores: Sequence[Roi] | None,
            camera: CameraMotion | None, predict_in: Sequence[Roi] | None,
            timings_ms: dict[str, float]
            ) -> tuple[NDArray[np.uint8] | None, NDArray[np.bool_] | None, list[Box]]:
        """The tasks `names` on one frame pair's flow, each timed into `timings_ms` ->
        (prediction, mask, boxes), None / [] for a task not run. `rois`: where the engine
        ran (None: the whole frame); `cores`: where segmentation and tracking look (None:
        the whole frame) unless the frames before the pair are asked, which bound the masks
        wherever the engine ran (then they look in `rois`); `predict_in`: where the
        prediction warps."""
        prediction, mask, boxes = None, None, []
        speed: float | None = None
        evidence: Evidence | None = None
        look = cores
        for name in names:
            t0 = perf_counter()
            if name == "prediction":
                prediction = self.predict(prev, flow, predict_in)
            else:
                if speed is None:  # from where the engine ran: mostly background
                    speed = self.speed_threshold(flow, rois, camera, cores or ())
                    evidence = self.evidence(prev, cur, camera)
                    if evidence is not None and evidence.old is not None:
                        look = rois
                if name == "segmentation":
                    mask = self.segment(flow, look, camera, speed, evidence)
                else:
                    boxes = self.track(flow, look, camera, speed, evidence)
            timings_ms[name] = (perf_counter() - t0) * 1e3
        return prediction, mask, boxes

    def speed_threshold(self, flow: NDArray[np.float32], rois: Sequence[Roi] | None,
                        camera: CameraMotion | None = None,
                        objects: Sequence[Roi] = ()) -> float:
        """The speed (px per frame) above which a pixel moves on its own: from the camera
        model where it moves, else from the median speed of the still camera's field outside
        the `objects` boxes: the engine's flow in `rois` (where it ran; the whole frame if
        None) and zero elsewhere. Without such pixels the last frame's background speed
        stands."""
        p = self.p
        if camera is not None and camera.moving:
            return max(p.min_speed_px, p.residual_factor * camera.residual_px)
        regions = rois if rois is not None else [Roi(0, 0, flow.shape[1], flow.shape[0])]
        samples = []
        for r in regions:
            uv = flow[r.y0 : r.y1 : SPEED_SAMPLE, r.x0 : r.x1 : SPEED_SAMPLE]
            keep = np.ones(uv.shape[:2], bool)
            for o in objects:  # the cue boxes: the moving things, not background
                if o.overlaps(r):
                    keep[max(o.y0 - r.y0, 0) // SPEED_SAMPLE: -(-(o.y1 - r.y0) // SPEED_SAMPLE),
                         max(o.x0 - r.x0, 0) // SPEED_SAMPLE: -(-(o.x1 - r.x0) // SPEED_SAMPLE)] = False
            samples.append(uv[keep])
        uv = np.concatenate(samples) if samples else np.empty((0, 2), np.float32)
        # The field outside the ROIs is zero, and background too: without it the median
        # would be the ROIs' margins', where engines spread the objects' motion (DIS on an
        # 800 x 800 car: 9 px, which put the threshold above the car's own 15 px).
        H, W = flow.shape[:2]
        zeros = 0 if rois is None else max(
            0, round((H * W - sum(r.area for r in regions)) / SPEED_SAMPLE**2))
        n = len(uv) + zeros
        if n >= MIN_SPEED_SAMPLES:
            k = n // 2 - zeros  # the median's rank among the engine's samples
            speeds = np.hypot(uv[:, 0], uv[:, 1])
            self._background_speed = 0.0 if k < 0 else float(np.partition(speeds, k)[k])
        return max(p.min_speed_px, p.background_factor * self._background_speed)

    def _moving(self, flow: NDArray[np.float32], camera: CameraMotion | None, speed: float,
                evidence: Evidence | None, ys: slice, xs: slice) -> NDArray[np.uint8]:
        """255 where the region's flow relative to the camera is at least `speed` (and the
        frames changed near it, given `evidence`)."""
        m = _speed_mask(_relative(flow, camera, ys, xs), self.p, speed)
        if evidence is not None:
            cv2.bitwise_and(m, evidence.near(ys, xs), dst=m)
        return m

    def segment(self, flow: NDArray[np.float32], rois: Sequence[Roi] | None,
                camera: CameraMotion | None = None, speed: float | None = None,
                evidence: Evidence | None = None) -> NDArray[np.bool_]:
        """The moving pixels' mask, in `rois` (the whole frame if None); `speed`: the
        threshold (`speed_threshold` of the flow there if None); `evidence`: the frames'
        (`evidence`), asked where given."""
        # Thresholded region by region: no pass over the frame outside the ROIs (the mask
        # there is zero from the pool; the whole frame is one region, written in full).
        shape = flow.shape[:2]
        mask = np.empty(shape, np.bool_) if rois is None else self._masks.take(shape, list(rois))
        if speed is None:
            speed = self.speed_threshold(flow, rois, camera)
        for ys, xs in _regions(shape, rois):
            m = self._moving(flow, camera, speed, evidence, ys, xs)
            moved = None if evidence is None else evidence.moved_on(ys, xs)
            if moved is not None:
                cv2.bitwise_and(m, moved, dst=m)
            m = _morph(m, cv2.MORPH_OPEN, self._k_seg, ys, xs, shape)  # erosion, dilation
            np.greater(m, 0, out=mask[ys, xs])
        return mask

    def track(self, flow: NDArray[np.float32], rois: Sequence[Roi] | None,
              camera: CameraMotion | None = None, speed: float | None = None,
              evidence: Evidence | None = None) -> list[Box]:
        """Boxes of the moving objects in `rois` (the whole frame if None); `speed` and
        `evidence` as for `segment`."""
        boxes: list[list[int]] = []
        if speed is None:
            speed = self.speed_threshold(flow, rois, camera)
        shape = flow.shape[:2]
        for ys, xs in _regions(shape, rois):
            m = self._moving(flow, camera, speed, evidence, ys, xs)
            if evidence is not None and self._k_close is not None:
                # the evidence leaves pinholes where a plain part of an object did not change;
                # unclosed, an arm falls apart into several boxes
                m = _morph(m, cv2.MORPH_CLOSE, self._k_close, ys, xs, shape)
            m = _morph(m, cv2.MORPH_OPEN, self._k_open, ys, xs, shape)
            moved = None if evidence is None else evidence.moved_on(ys, xs)
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            for c in contours:
                x, y, w, h = cv2.boundingRect(c)
                if moved is not None:  # the blob's box is that of its pixels that moved on
                    inside = np.zeros((h, w), np.uint8)
                    cv2.drawContours(inside, [c], -1, 255, cv2.FILLED, offset=(-x, -y))
                    cv2.bitwise_and(inside, moved[y : y + h, x : x + w], dst=inside)
                    if cv2.countNonZero(inside) < self.p.min_moved_px:
                        continue  # a swaying edge, or the strip an object moves into
                    dx, dy, w, h = cv2.boundingRect(inside)
                    x, y = x + dx, y + dy
                if w * h >= self.p.min_box_area:
                    boxes.append([x + xs.start, y + ys.start, w, h])
        if len(boxes) < 2:
            return [tuple(b) for b in boxes]  # type: ignore[misc]
        scores = [float(b[2] * b[3]) for b in boxes]
        keep = cv2.dnn.NMSBoxes(boxes, scores, 0.0, self.p.nms_iou)
        return [tuple(boxes[int(i)]) for i in np.asarray(keep).ravel()]  # type: ignore[misc]

    def _grid(self, h: int, w: int) -> NDArray[np.float32]:
        """Pixel coordinates (x, y) of an h x w frame, kept between frames."""
        if self._grid_cache is None or self._grid_cache.shape[:2] != (h, w):
            gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            self._grid_cache = np.dstack([gx, gy])
        return self._grid_cache

    def predict(
        self, prev: NDArray[np.uint8], flow: NDArray[np.float32], rois: Sequence[Roi] | None
    ) -> NDArray[np.uint8]:
        """Frame t predicted from frame t-1 and the flow t-1 -> t.

        The flow lives on frame t-1's grid; a backward warp needs it on frame t's grid, so the
        moving pixels' flow is first splatted to where they land (nearest pixel), then frame
        t-1 is sampled with Lanczos interpolation at x - flow.
        """
        # Outside the ROIs the prediction is frame t-1; the whole frame is one region, written
        # in full.
        out = np.empty_like(prev) if rois is None else prev.copy()
        H, W = prev.shape[:2]
        grid = self._grid(H, W)
        for ys, xs in _regions((H, W), rois):
            back = flow[ys, xs].copy()
            h, w = back.shape[:2]
            moving = np.flatnonzero(cv2.magnitude(back[..., 0], back[..., 1]) >= 0.5)
            if moving.size:
                # A pixel's (u, v) as one 8-byte item: gathering and scattering 1-D items is
                # several times faster than (N, 2) rows. Later pixels win where two land on
                # the same target, in raster order as before.
                items = back.view(np.uint64).reshape(-1)
                src = items[moving]
                uv = src.view(np.float32).reshape(-1, 2)
                yy, xx = np.divmod(moving, w)
                tx = np.clip(np.rint(xx + uv[:, 0]).astype(np.intp), 0, w - 1)
                target = np.clip(np.rint(yy + uv[:, 1]).astype(np.intp), 0, h - 1)
                target *= w
                target += tx
                items[target] = src
            # One two-channel map (absolute source coordinates) for the whole region.
            out[ys, xs] = cv2.remap(prev, grid[ys, xs] - back, None, cv2.INTER_LANCZOS4,
                                    borderMode=cv2.BORDER_REPLICATE)
        return out
