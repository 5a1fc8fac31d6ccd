"""Optical-flow engines behind one interface, full frame or restricted to ROIs.

`FlowEngine.calc(prev, cur)` is the plain full-frame call (the conventional mode, no handicap);
`FlowEngine.calc_rois(prev, cur, rois)` runs the same engine with the same settings on each ROI
crop and assembles the full field (zero outside the ROIs). Engines by name (`make_engine`):
farneback, dis-ultrafast, dis-fast, dis-medium, and tvl1 / deepflow where opencv-contrib's
`cv2.optflow` is importable. `RaftEngine` runs a user-supplied TorchScript RAFT-style model.
"""

from __future__ import annotations

import abc
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.buffers import ZeroPool
from neuroflow_hil.vision.cues import Roi

Flow = NDArray[np.float32]
Grey = NDArray[np.uint8]


class FlowEngine(abc.ABC):
    """An optical-flow method. Subclasses implement `_flow` on one contiguous grey pair."""

    name: str = ""
    #: ROI padding (px) the engine needs for border accuracy.
    min_pad_px: int = 16
    #: Smallest ROI side (px) at which the engine still builds its full pyramid.
    min_side_px: int = 0
    #: Whether `_flow_into` reads the crops in place and writes their flow straight into the
    #: assembled field (no crop copies); else crops are copied to contiguous arrays.
    writes_in_place: bool = False
    #: Crop sides the engine runs fastest on are multiples of this; each ROI's crop is grown
    #: to it where the frame allows (its flow is kept only inside the ROI).
    side_multiple: int = 1

    def __init__(self, workers: int = 1) -> None:
        # `workers` > 1 computes several ROIs concurrently (OpenCV releases the GIL).
        self.workers = max(int(workers), 1)
        self._pool: ThreadPoolExecutor | None = None
        #: Pixels the last `calc`/`calc_rois` passed to the engine (the crops' total area).
        self.last_processed_px = 0
        self._fields = ZeroPool(np.float32, channels=2)

    @abc.abstractmethod
    def _flow(self, prev: Grey, cur: Grey, full_frame: bool) -> Flow: ...

    def _flow_into(self, prev: Grey, cur: Grey, out: Flow) -> Flow:
        """Flow of a crop (views of the frames) into `out` (a view of the field); engines with
        `writes_in_place` implement it and return what OpenCV wrote."""
        raise NotImplementedError

    def min_side_for(self, frame_shape: tuple[int, int]) -> int:
        """Smallest ROI side (both ways) that gets the same treatment as the whole frame."""
        return min(self.min_side_px, *frame_shape)

    def min_long_side_for(self, frame_shape: tuple[int, int]) -> int:
        """Smallest longer ROI side that gets the same treatment as the whole frame."""
        return 0

    def calc(self, prev: Grey, cur: Grey) -> Flow:
        """Dense flow from `prev` to `cur` over the whole frame (H x W x 2, px)."""
        self.last_processed_px = prev.shape[0] * prev.shape[1]
        return self._flow(prev, cur, True)

    def crop_of(self, r: Roi, frame_shape: tuple[int, int]) -> Roi:
        """The rectangle the engine computes on for ROI `r`."""
        return r.sides_multiple_of(self.side_multiple, frame_shape[1], frame_shape[0])

    def _crop_into(self, prev: Grey, cur: Grey, r: Roi, c: Roi, out: Flow) -> None:
        """The flow of ROI `r`, computed on its crop `c` (`crop_of`), into the field `out`."""
        ys, xs = r.slices()
        view = out[ys, xs]
        if self.writes_in_place:
            got = self._flow_into(prev[ys, xs], cur[ys, xs], view)
            if got is not view:  # OpenCV allocated after all
                view[...] = got
            return
        cys, cxs = c.slices()
        flow = self._flow(np.ascontiguousarray(prev[cys, cxs]),
                          np.ascontiguousarray(cur[cys, cxs]), False)
        view[...] = flow[r.y0 - c.y0 : r.y1 - c.y0, r.x0 - c.x0 : r.x1 - c.x0]

    def calc_rois(self, prev: Grey, cur: Grey, rois: list[Roi], out: Flow | None = None) -> Flow:
        """The flow inside each ROI (non-overlapping), zero elsewhere, or into the field `out`
        (H x W x 2, float32: e.g. the camera's flow, which the ROIs' flow then replaces). The
        zero field may be one returned before that nothing references any more (see
        `ZeroPool`)."""
        if out is None:
            out = self._fields.take(prev.shape[:2], rois)
        shape = prev.shape[:2]
        crops = [self.crop_of(r, shape) for r in rois]
        self.last_processed_px = sum(c.area for c in crops)
        if self.workers > 1 and len(rois) > 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.workers)
            list(self._pool.map(lambda rc: self._crop_into(prev, cur, *rc, out),
                                zip(rois, crops, strict=True)))
        else:
            for r, c in zip(rois, crops, strict=True):
                self._crop_into(prev, cur, r, c, out)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class FarnebackEngine(FlowEngine):
    name = "farneback"
    min_pad_px = 16
    # Farneback reads strided crops and writes into a strided view with results identical
    # to contiguous copies (checked by the tests).
    writes_in_place = True
    #: OpenCV builds no pyramid level smaller than this (px per side).
    PYRAMID_MIN_PX = 32

    def __init__(self, workers: int = 1, pyr_scale: float = 0.5, levels: int = 3,
                 winsize: int = 15, iterations: int = 3, poly_n: int = 5,
                 poly_sigma: float = 1.2) -> None:
        super().__init__(workers)
        self.args = (pyr_scale, levels, winsize, iterations, poly_n, poly_sigma, 0)
        self.pyr_scale, self.levels = pyr_scale, levels

    def _levels(self, side: int) -> int:
        n, scale = 0, 1.0
        while n < self.levels:
            scale *= self.pyr_scale
            if side * scale < self.PYRAMID_MIN_PX:
                break
            n += 1
        return n

    def min_side_for(self, frame_shape: tuple[int, int]) -> int:
        # A crop must get as many pyramid levels as the whole frame, or large motion that the
        # full-frame call catches is missed on the crop (the coarsest level sets the range).
        n = self._levels(min(frame_shape))
        side = int(np.ceil(self.PYRAMID_MIN_PX / self.pyr_scale**n))
        return min(side, *frame_shape)

    def _flow(self, prev: Grey, cur: Grey, full_frame: bool) -> Flow:
        return cv2.calcOpticalFlowFarneback(prev, cur, None, *self.args)

    def _flow_into(self, prev: Grey, cur: Grey, out: Flow) -> Flow:
        return cv2.calcOpticalFlowFarneback(prev, cur, out, *self.args)


DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


class DisEngine(FlowEngine):
    """DIS. An input too small for the preset's scales makes a DIS instance lower its finest
    scale and patch size for good (then full frames run ~10x slower), so the full-frame call
    keeps its own instance. Crops share one instance per thread (creating one costs 15-140 us,
    0.7 % of a full dis-fast frame on 800x800); one that a small crop has changed is dropped,
    so every crop runs exactly as on a fresh instance. Crops are copied: DIS asserts
    contiguous inputs, and handed an output array (even a zeroed one) it answers differently
    from a fresh call (OpenCV 5.1)."""

    min_pad_px = 32

    def __init__(self, preset: str = "fast", workers: int = 1) -> None:
        super().__init__(workers)
        if preset not in DIS_PRESETS:
            raise ConfigError(f"unknown DIS preset {preset!r}; known: {', '.join(DIS_PRESETS)}")
        self.preset = preset
        self.name = f"dis-{preset}"
        # DIS derives its scales from the longer side; below this (measured on OpenCV 5.1) it
        # drops its finest scale to 0 (full resolution, several times slower per pixel) ...
        self.min_long_px = 48 if preset == "medium" else 96
        # ... and until about twice that it runs a single scale, which misses motion the
        # frame's coarser scales catch (a 12-21 px ball: EPE 1.70 -> 1.35 px at 192).
        self.two_scale_long_px = 144 if preset == "medium" else 192
        self._full = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
        self._preset_scales = (self._full.getFinestScale(), self._full.getPatchSize())
        # DIS works at 1 / 2**finest scale and scales its flow back up at the end: crops whose
        # sides are multiples of that run 15-20 % faster per pixel (ultrafast; medium 5 %),
        # as the frames of the conventional mode already are (800, 640, 480, 160 px).
        self.side_multiple = 2 ** self._preset_scales[0]
        self._crop_dis = threading.local()  # one instance per worker thread

    def min_long_side_for(self, frame_shape: tuple[int, int]) -> int:
        long = max(frame_shape)
        if long >= self.two_scale_long_px:  # the frame itself runs several scales
            return self.two_scale_long_px
        return min(self.min_long_px, long)

    def _flow(self, prev: Grey, cur: Grey, full_frame: bool) -> Flow:
        if full_frame:
            return self._full.calc(prev, cur, None)
        dis = getattr(self._crop_dis, "dis", None)
        if dis is None:
            dis = self._crop_dis.dis = cv2.DISOpticalFlow_create(DIS_PRESETS[self.preset])
        flow = dis.calc(prev, cur, None)
        if (dis.getFinestScale(), dis.getPatchSize()) != self._preset_scales:
            self._crop_dis.dis = None  # this crop lowered its scales: not for the next one
        return flow


def contrib_available() -> bool:
    return hasattr(cv2, "optflow")


class ContribEngine(FlowEngine):
    """TV-L1 or DeepFlow from opencv-contrib's `cv2.optflow` (slow: seconds per 800x800)."""

    min_pad_px = 32

    def __init__(self, method: str, workers: int = 1) -> None:
        super().__init__(workers)
        if not contrib_available():
            raise ConfigError(f"flow engine {method!r} needs opencv-contrib-python "
                              "(cv2.optflow is not importable)")
        self.name = method
        self._make = {
            "tvl1": cv2.optflow.DualTVL1OpticalFlow_create,  # type: ignore[attr-defined]
            "deepflow": cv2.optflow.createOptFlow_DeepFlow,  # type: ignore[attr-defined]
        }[method]

    def _flow(self, prev: Grey, cur: Grey, full_frame: bool) -> Flow:
        return self._make().calc(prev, cur, None)


class RaftEngine(FlowEngine):
    """A RAFT-style network saved as TorchScript by the user (torch is optional).

    The model takes two float tensors (1, 3, H, W) in 0..255 and returns the flow (1, 2, H, W)
    or a list/tuple of refinements whose last item is the flow, as RAFT does.
    """

    name = "raft"
    min_pad_px = 32

    def __init__(self, weights: str | Path, workers: int = 1, device: str = "cpu") -> None:
        super().__init__(workers)
        try:
            import torch
        except ImportError:
            raise ConfigError("the raft engine needs PyTorch (pip install torch)") from None
        path = Path(weights).expanduser()
        if not path.is_file():
            raise ConfigError(f"RAFT weights file not found: {path}")
        try:
            self.model = torch.jit.load(str(path), map_location=device).eval()
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(f"cannot load {path} as a TorchScript model: {exc}") from None
        self._torch = torch
        self.device = device

    def _flow(self, prev: Grey, cur: Grey, full_frame: bool) -> Flow:
        torch = self._torch

        def tensor(img: Grey):  # noqa: ANN202 - torch type is optional
            rgb = np.repeat(img[None, :, :], 3, axis=0).astype(np.float32)
            return torch.from_numpy(rgb)[None].to(self.device)

        with torch.no_grad():
            out = self.model(tensor(prev), tensor(cur))
        if isinstance(out, (list, tuple)):
            out = out[-1]
        flow = out[0].permute(1, 2, 0).cpu().numpy().astype(np.float32)
        if flow.shape[:2] != prev.shape[:2] or flow.shape[2] != 2:
            raise ConfigError(f"the RAFT model returned shape {tuple(out.shape)}, expected "
                              f"(1, 2, {prev.shape[0]}, {prev.shape[1]})")
        return flow


ENGINES = ("farneback", "dis-ultrafast", "dis-fast", "dis-medium", "tvl1", "deepflow")


def available_engines() -> list[str]:
    return [e for e in ENGINES if contrib_available() or e not in ("tvl1", "deepflow")]


def make_engine(name: str, workers: int = 1) -> FlowEngine:
    """An engine by name; `raft:WEIGHTS.pt` loads a TorchScript RAFT model."""
    if name == "farneback":
        return FarnebackEngine(workers)
    if name.startswith("dis-"):
        return DisEngine(name[4:], workers)
    if name in ("tvl1", "deepflow"):
        return ContribEngine(name, workers)
    if name.startswith("raft:"):
        return RaftEngine(name[5:], workers)
    raise ConfigError(f"unknown flow engine {name!r}; known: {', '.join(ENGINES)}, raft:FILE")
