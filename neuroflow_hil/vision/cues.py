"""Temporal cues: active array cells to pixel regions of interest.

threshold (done by the readout) -> connected components (4/8) -> region expansion (grow by whole
cells) -> pixel rectangles -> tightening -> padding -> merging of overlaps.

Tightening: a 4 x 4 cell is 200 x 200 px of an 800 x 800 frame, far larger than what moved in
it. Inside each component's cells the per-pixel change image the encoder already computed is
thresholded and projected on both axes (two `cv2.reduce` calls); the rectangle shrinks to the
rows and columns that hold at least `min_count` changed pixels. A few isolated noise pixels
cannot hold a row or column, the moving object's edges always do. Padding afterwards gives the
flow engine the context it needs at the ROI border (>= 16 px Farneback, >= 32 px DIS).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.encoder import BlockGrid


@dataclass(frozen=True, order=True)
class Roi:
    """A pixel rectangle with exclusive ends: columns x0..x1-1, rows y0..y1-1."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def area(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    def slices(self) -> tuple[slice, slice]:
        return slice(self.y0, self.y1), slice(self.x0, self.x1)

    def overlaps(self, o: Roi) -> bool:
        return self.x0 < o.x1 and o.x0 < self.x1 and self.y0 < o.y1 and o.y0 < self.y1

    def union(self, o: Roi) -> Roi:
        return Roi(min(self.x0, o.x0), min(self.y0, o.y0), max(self.x1, o.x1), max(self.y1, o.y1))

    def padded(self, pad: int, width: int, height: int) -> Roi:
        return Roi(max(self.x0 - pad, 0), max(self.y0 - pad, 0),
                   min(self.x1 + pad, width), min(self.y1 + pad, height))


def merge_rois(rois: list[Roi]) -> list[Roi]:
    """Replace overlapping rectangles by their union until none overlap."""
    out = list(rois)
    changed = True
    while changed and len(out) > 1:
        changed = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                if out[i].overlaps(out[j]):
                    out[i] = out[i].union(out.pop(j))
                    changed = True
                    break
            if changed:
                break
    return sorted(out)


def roi_fraction(rois: list[Roi], shape: tuple[int, int]) -> float:
    """Fraction of the frame the (non-overlapping) ROIs cover."""
    return sum(r.area for r in rois) / float(shape[0] * shape[1])


@dataclass(frozen=True)
class CueParams:
    connectivity: int = 8
    expand_cells: int = 0  # region expansion, in whole cells
    pad_px: int = 16
    tighten: bool = True
    min_level: float = 8.0  # grey levels: the least per-pixel change counted when tightening
    noise_factor: float = 6.0  # ... or this times the common-mode change, if larger
    min_count: int = 3  # changed pixels a row/column needs to count


class CueDetector:
    def __init__(self, grid: BlockGrid, params: CueParams | None = None) -> None:
        self.params = params or CueParams()
        if self.params.connectivity not in (4, 8):
            raise ConfigError(f"connectivity must be 4 or 8, got {self.params.connectivity}")
        if self.params.pad_px < 0 or self.params.expand_cells < 0:
            raise ConfigError("ROI padding and region expansion must be non-negative")
        self.grid = grid
        k = 2 * self.params.expand_cells + 1
        self._kernel = np.ones((k, k), np.uint8)

    def components(self, active: NDArray[np.bool_]) -> list[tuple[int, int, int, int]]:
        """Cell rectangles (r0, c0, r1, c1), inclusive, of the connected active regions."""
        a = active.astype(np.uint8)
        if self.params.expand_cells:
            a = cv2.dilate(a, self._kernel)
        n, _, stats, _ = cv2.connectedComponentsWithStats(a, connectivity=self.params.connectivity)
        return [(int(s[1]), int(s[0]), int(s[1] + s[3] - 1), int(s[0] + s[2] - 1))
                for s in stats[1:n]]

    def _tighten(self, r: Roi, absdiff: NDArray[np.uint8], level: float) -> Roi | None:
        crop = absdiff[r.y0 : r.y1, r.x0 : r.x1]
        _, b = cv2.threshold(crop, level, 1, cv2.THRESH_BINARY)
        cols = cv2.reduce(b, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        xs = np.flatnonzero(cols >= self.params.min_count)
        if xs.size == 0:
            return None
        rows = cv2.reduce(b[:, xs[0] : xs[-1] + 1], 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        ys = np.flatnonzero(rows >= self.params.min_count)
        if ys.size == 0:
            return None
        return Roi(r.x0 + int(xs[0]), r.y0 + int(ys[0]), r.x0 + int(xs[-1]) + 1,
                   r.y0 + int(ys[-1]) + 1)

    def detect(
        self,
        active: NDArray[np.bool_],
        absdiff: NDArray[np.uint8] | None = None,
        common_mode: float = 0.0,
    ) -> list[Roi]:
        """ROIs of one frame from the active cells (and the per-pixel change, to tighten)."""
        if not active.any():
            return []
        p = self.params
        H, W = self.grid.frame_shape
        level = max(p.min_level, p.noise_factor * common_mode)
        rois = []
        for r0, c0, r1, c1 in self.components(active):
            roi = Roi(*self.grid.cell_rect(r0, c0, r1, c1))
            if p.tighten and absdiff is not None:
                # A cell the chip flagged keeps its whole rectangle if nothing in it passes the
                # pixel test: the chip's word wins over the cheap refinement.
                roi = self._tighten(roi, absdiff, level) or roi
            rois.append(roi.padded(p.pad_px, W, H))
        return merge_rois(rois)
