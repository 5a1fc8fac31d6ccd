"""Frame results kept aside so the benchmark scores them after the timed frames, not between.

Scoring (EPE, SSIM, pixel accuracy, IoU, recall) reads several whole frames and the ground
truth. Run between two timed frames, it evicts the caches and the next frame's flow call pays
for it: a ROI crop's DIS call takes ~1.4 ms after scoring against ~1.1 ms after the previous
frame's tasks alone (800x800 vehicle, dis-fast), while the full-frame call, whose working set
never fitted the caches, hardly changes. A deployed loop scores nothing, so `ScoreQueue` parks
each result and scores a batch at a time after the loop has run over it.

A parked result keeps its outputs as copies of the rectangles its mode wrote (the neuromorphic
mode: the flow in its ROIs and the prediction in its cue boxes, both whole when the camera
moves, and the mask in its ROIs and cue boxes; the conventional mode: the whole frame); outside
them the flow and mask are zero and the prediction is the previous frame,
as `FlowEngine.calc_rois` and `Tasks` leave them. So the engine's pooled fields go back to its
pool, and `restore` rebuilds the same arrays bit for bit for scoring.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline

#: Parked copies kept before a batch is scored (the conventional mode keeps whole frames:
#: 6.4 MB per 800x800 frame, so 40 frames).
PARK_BUDGET_BYTES = 256 << 20


@dataclass
class Patches:
    """An H x W (x C) array that equals `base` (zero when None) outside `regions`."""

    shape: tuple[int, ...]
    dtype: np.dtype
    base: NDArray | None
    regions: list[tuple[slice, slice]]
    crops: list[NDArray]

    @classmethod
    def of(cls, array: NDArray, regions: list[tuple[slice, slice]],
           base: NDArray | None = None) -> Patches:
        return cls(array.shape, array.dtype, base, regions,
                   [array[ys, xs].copy() for ys, xs in regions])

    def restore(self) -> NDArray:
        out = np.zeros(self.shape, self.dtype) if self.base is None else self.base.copy()
        for (ys, xs), crop in zip(self.regions, self.crops, strict=True):
            out[ys, xs] = crop
        return out


def _regions(shape: tuple[int, int], rois: list[Roi] | None) -> list[tuple[slice, slice]]:
    if rois is None:
        return [(slice(0, shape[0]), slice(0, shape[1]))]
    return [r.slices() for r in rois]


@dataclass
class ParkedResult:
    prev: Frame
    cur: Frame
    res: FrameResult
    flow: Patches | None
    prediction: Patches | None
    mask: Patches | None

    @classmethod
    def of(cls, prev: Frame, cur: Frame, res: FrameResult) -> ParkedResult:
        """Park `res` (its images are dropped from it; `restore` puts them back)."""
        shape = prev.image.shape[:2]
        neuro = res.mode == "neuromorphic"
        # with a moving camera the field outside the ROIs is the camera's and the prediction
        # warps the whole frame; else the prediction warps the cue boxes; the mask is found in
        # the cue boxes or, where the frames before the pair were asked, in the ROIs
        in_parts = neuro and not (res.camera is not None and res.camera.moving)
        flow_regions = _regions(shape, res.rois if in_parts else None)
        predicted = _regions(shape, res.task_rois if in_parts else None)
        masked = _regions(shape, [*res.rois, *res.task_rois] if neuro else None)
        parked = cls(
            prev, cur, res,
            None if res.flow is None else Patches.of(res.flow, flow_regions),
            None if res.prediction is None else Patches.of(
                res.prediction, predicted, prev.image if in_parts else None),
            None if res.mask is None else Patches.of(res.mask, masked),
        )
        res.flow = res.prediction = res.mask = None
        return parked

    def restore(self) -> FrameResult:
        for name in ("flow", "prediction", "mask"):
            patches = getattr(self, name)
            setattr(self.res, name, None if patches is None else patches.restore())
        return self.res


def batch_frames(shape: tuple[int, int], budget_bytes: int | None = None) -> int:
    """How many frames of `shape` to run before scoring them: the conventional mode parks a
    whole flow field (8 bytes a pixel), prediction and mask (1 byte each) per frame."""
    budget = PARK_BUDGET_BYTES if budget_bytes is None else budget_bytes
    return max(1, budget // (shape[0] * shape[1] * 10))


class ScoreQueue:
    """Results of one pipeline waiting to be scored."""

    def __init__(self, pipe: Pipeline) -> None:
        self.pipe = pipe
        self._parked: list[ParkedResult] = []

    def park(self, prev: Frame, cur: Frame, res: FrameResult) -> None:
        self._parked.append(ParkedResult.of(prev, cur, res))

    def __len__(self) -> int:
        return len(self._parked)

    def flush(self) -> None:
        """Score every parked result (into its `scores`) and drop its images again."""
        for parked in self._parked:
            res = parked.restore()
            res.scores = self.pipe.scores(parked.prev, parked.cur, res)
            res.flow = res.prediction = res.mask = None
        self._parked.clear()
