"""Temporal cues: active array cells to pixel regions of interest.

threshold (done by the readout) -> connected components (4/8) -> region expansion (grow by whole
cells) -> pixel rectangles -> tightening -> padding -> merging of overlaps.

Tightening: a 4 x 4 cell is 200 x 200 px of an 800 x 800 frame, far larger than what moved in
it. Inside each component's cells the per-pixel change image the encoder already computed is
thresholded and projected on both axes (two `cv2.reduce` calls); the rectangle shrinks to the
rows and columns that hold at least `min_count` changed pixels. A few isolated noise pixels
cannot hold a row or column, the moving object's edges always do. Where `split_gap_px` without
change separates groups of columns or rows, each group gets its own box (two objects in one
component); bands only a few pixels wide are edges swaying with the background. Padding
afterwards gives the flow engine the context it needs at the ROI border (>= 16 px Farneback,
>= 32 px DIS), and the engine's minimum crop size is applied last.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision import cue_kernel
from neuroflow_hil.vision.cue_kernel import CueKernel
from neuroflow_hil.vision.encoder import BlockGrid
from neuroflow_hil.vision.settings import check_range, parse_settings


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

    def at_least(self, side: int, width: int, height: int) -> Roi:
        """Grow (centred, kept inside the frame) to at least `side` px each way."""
        x0, x1 = _grow_span(self.x0, self.x1, side, width)
        y0, y1 = _grow_span(self.y0, self.y1, side, height)
        return Roi(x0, y0, x1, y1)

    def sides_multiple_of(self, m: int, width: int, height: int) -> Roi:
        """Grow (centred, kept inside the frame) so that both sides are multiples of `m` px;
        a side that would outgrow the frame becomes the frame's extent."""
        if m <= 1:
            return self
        x0, x1 = _grow_span(self.x0, self.x1, -(-self.width // m) * m, width)
        y0, y1 = _grow_span(self.y0, self.y1, -(-self.height // m) * m, height)
        return Roi(x0, y0, x1, y1)

    def long_side_at_least(self, side: int, width: int, height: int) -> Roi:
        """Grow the longer side (centred, inside the frame) to at least `side` px."""
        if max(self.width, self.height) >= side:
            return self
        # Along the ROI's longer axis if the frame holds `side` there, else along the other;
        # a frame too small both ways gives its longer extent.
        if width >= side and height >= side:
            along_x = self.width >= self.height
        elif width >= side or height >= side:
            along_x = width >= side
        else:
            along_x = width >= height
        if along_x:
            x0, x1 = _grow_span(self.x0, self.x1, side, width)
            return Roi(x0, self.y0, x1, self.y1)
        y0, y1 = _grow_span(self.y0, self.y1, side, height)
        return Roi(self.x0, y0, self.x1, y1)

    def padded(self, pad: int, width: int, height: int) -> Roi:
        return Roi(max(self.x0 - pad, 0), max(self.y0 - pad, 0),
                   min(self.x1 + pad, width), min(self.y1 + pad, height))


def _grow_span(a: int, b: int, side: int, limit: int) -> tuple[int, int]:
    missing = min(side, limit) - (b - a)
    if missing <= 0:
        return a, b
    a = max(a - missing // 2, 0)
    b = a + min(side, limit)
    if b > limit:
        a, b = limit - min(side, limit), limit
    return a, b


# The array grid (4 x 4 cells) is handled as plain Python lists: right after the flow engine
# has had the caches every numpy call starts cold (several microseconds each), more than a
# loop over 16 cells costs.

def _runs(idx: NDArray[np.intp], gap: int) -> list[tuple[int, int]]:
    """Runs (first, last) of sorted indices, split where consecutive ones are > gap apart."""
    if idx.size == 0:
        return []
    first, last = int(idx[0]), int(idx[-1])
    if last - first < idx.size - 1 + gap:  # no room for a gap: one run, no diff needed
        return [(first, last)]
    # Plain array methods: this runs every frame, and numpy's Python wrappers (diff,
    # flatnonzero, concatenate) cost more than the work on a few hundred indices.
    cut = ((idx[1:] - idx[:-1]) > gap).nonzero()[0].tolist()
    if not cut:
        return [(first, last)]
    starts = [0] + [c + 1 for c in cut]
    ends = cut + [idx.size - 1]
    return [(int(idx[a]), int(idx[b])) for a, b in zip(starts, ends, strict=True)]


def _at_least(values: NDArray[np.int32], level: float) -> NDArray[np.intp]:
    """Indices of the values >= level."""
    return (values >= level).nonzero()[0]


def _grid_components(cells: list[list[bool]], connectivity: int) -> list[tuple[int, int, int, int]]:
    """Bounding cells (r0, c0, r1, c1) of the connected true regions, in raster order of
    their first cell (the boxes cv2.connectedComponentsWithStats finds; merging the ROIs
    afterwards does not depend on their order)."""
    R, C = len(cells), len(cells[0])
    seen = [[False] * C for _ in range(R)]
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if connectivity == 8:
        steps += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    out = []
    for r in range(R):
        for c in range(C):
            if not cells[r][c] or seen[r][c]:
                continue
            seen[r][c] = True
            todo, r0, c0, r1, c1 = [(r, c)], r, c, r, c
            while todo:
                i, j = todo.pop()
                r0, r1, c0, c1 = min(r0, i), max(r1, i), min(c0, j), max(c1, j)
                for di, dj in steps:
                    y, x = i + di, j + dj
                    if 0 <= y < R and 0 <= x < C and cells[y][x] and not seen[y][x]:
                        seen[y][x] = True
                        todo.append((y, x))
            out.append((r0, c0, r1, c1))
    return out


def _union_while(boxes: list[Roi], together: Callable[[Roi, Roi], bool]) -> list[Roi]:
    """Replace the first pair `together` holds for by its union, until no pair is left."""
    out = list(boxes)
    joined = True
    while joined and len(out) > 1:
        joined = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                if together(out[i], out[j]):
                    out[i] = out[i].union(out.pop(j))
                    joined = True
                    break
            if joined:
                break
    return out


def _join_close(boxes: list[Roi], gap: int) -> list[Roi]:
    """Union boxes less than `gap` apart on both axes (one object seen in two cells)."""

    def close(a: Roi, b: Roi) -> bool:
        return (max(a.x0, b.x0) - min(a.x1, b.x1) <= gap
                and max(a.y0, b.y0) - min(a.y1, b.y1) <= gap)

    return _union_while(boxes, close)


def merge_rois(rois: list[Roi]) -> list[Roi]:
    """Replace overlapping rectangles by their union until none overlap."""
    return sorted(_union_while(rois, Roi.overlaps))


def roi_fraction(rois: list[Roi], shape: tuple[int, int]) -> float:
    """Fraction of the frame the (non-overlapping) ROIs cover."""
    return sum(r.area for r in rois) / float(shape[0] * shape[1])


@dataclass(frozen=True)
class CueParams:
    connectivity: int = 8
    expand_cells: int = 0  # region expansion, in whole cells
    pad_px: int = 16
    # Smallest ROI side: a flow pyramid on a small crop gets fewer levels than on the frame
    # and then misses large motion (Farneback needs ~128 px for 3 levels of 0.5).
    min_side_px: int = 0
    min_long_side_px: int = 0  # smallest longer side (DIS picks its scales from it)
    # The tasks look for objects in the tight box plus this margin (until the frames before
    # the pair bound their masks, `Tasks.run`): the flow's context padding is there for the
    # flow engine, and crop borders are where its flow is worst.
    task_pad_px: int = 8
    tighten: bool = True
    min_level: float = 8.0  # grey levels: the least per-pixel change counted when tightening
    noise_factor: float = 6.0  # ... or this times the common-mode change, if larger
    min_count: int = 3  # changed pixels a row/column needs to count ...
    min_share: float = 0.1  # ... and this share of the fullest row/column (sway on edges)
    grow_margin_px: int = 16  # changed pixels this close to an unflagged cell: look there too
    split_gap_px: int = 48  # a gap this wide without change splits a component's box in two
    min_band_px: int = 4  # narrower column bands of change are edges swaying
    band_share: float = 0.05  # ... as are bands this much fainter than the component's best
    # The break-even rule: crops covering this share of the frame cost about one full-frame
    # call (flow time is linear in area, plus a per-call overhead): the full call is made.
    full_frame_share: float = 0.85
    # The dense-motion rule: where the motion is not a few things on a background, the ROIs
    # would miss its weaker parts and save little; one full-frame call is made when at least
    # this share of the array's cells is active and this share of the pixels changed far
    # beyond noise (a still camera: a busy road has many cells, not many pixels), or the
    # camera model leaves at least this share of the tracked points moving on their own (a
    # moving camera).
    dense_cells_share: float = 0.5
    dense_pixels_share: float = 0.06
    dense_tracks_share: float = 0.6

    def __post_init__(self) -> None:
        if self.connectivity not in (4, 8):
            raise ConfigError(f"cue setting connectivity must be 4 or 8, got {self.connectivity}")
        for name in ("expand_cells", "pad_px", "min_side_px", "min_long_side_px", "task_pad_px",
                     "min_level", "noise_factor", "min_count", "grow_margin_px",
                     "split_gap_px", "min_band_px"):
            check_range("cue", name, getattr(self, name), lo=0)
        for name in ("min_share", "band_share"):
            check_range("cue", name, getattr(self, name), lo=0, hi=1)
        check_range("cue", "full_frame_share", self.full_frame_share, lo=0, lo_open=True)
        for name in ("dense_cells_share", "dense_pixels_share", "dense_tracks_share"):
            check_range("cue", name, getattr(self, name), lo=0, lo_open=True)


def parse_cue_settings(text: str) -> dict[str, Any]:
    """`"min_long_side_px=384,pad_px=24"` -> the `CueParams` fields to change (over the flow
    engine's defaults); errors are one line."""
    return parse_settings(CueParams(), text, "cue")


class CueDetector:
    def __init__(self, grid: BlockGrid, params: CueParams | None = None,
                 native: bool | None = None) -> None:
        """`native`: `detect_currents` through the compiled kernel (None: where available and
        the settings are covered, i.e. no region expansion; False: the Python code)."""
        self.params = pp = params or CueParams()  # its ranges checked when it was made
        self.grid = grid
        k = 2 * self.params.expand_cells + 1
        self._kernel = np.ones((k, k), np.uint8)
        cells = grid.grid_shape[0] * grid.grid_shape[1]
        self._native: CueKernel | None = None
        if native is not False and CueKernel.covers(pp) and cue_kernel.available(cells):
            self._native = CueKernel(grid, pp, Roi)
        elif native:
            raise ConfigError("the compiled cue detector is not available here "
                              f"({cue_kernel.status()}) or does not cover these "
                              "settings (region expansion, or this many cells)")

    @property
    def native(self) -> bool:
        """Whether `detect_currents` goes through the compiled kernel."""
        return self._native is not None

    def detect_currents(
        self,
        currents: NDArray[np.float64],
        threshold_a: NDArray[np.float64],
        change: NDArray[np.uint8] | None = None,
        row_step: int = 1,
        common_mode: float = 0.0,
        speck_boxes: Sequence[tuple[int, int, int, int, int]] = (),
    ) -> tuple[NDArray[np.bool_], list[Roi], list[Roi]]:
        """The chip's read currents to (active cells, flow ROIs, cue boxes): the threshold
        (a cell is active above `threshold_a`), then `detect_with_cores`, then the encoder's
        speck boxes (cell, x0, y0, x1, y1) of the cells the chip flagged."""
        kernel = self._native
        out = None
        if kernel is not None:
            try:
                out = kernel(currents, threshold_a, change, row_step, common_mode)
            except (TypeError, ValueError):  # arrays of another type, layout or shape
                out = None
        if out is None:
            active = currents > threshold_a
            out = (active, *self.detect_with_cores(active, change, row_step, common_mode))
        if speck_boxes:
            active, rois, cores = out
            return (active, *self._with_boxes(rois, cores, active, speck_boxes))
        return out

    def _with_boxes(self, rois: list[Roi], cores: list[Roi], active: NDArray[np.bool_],
                    boxes: Sequence[tuple[int, int, int, int, int]]) -> tuple[list[Roi], list[Roi]]:
        """`rois` and `cores` with the change boxes (cell, x0, y0, x1, y1) of the cells the
        chip flagged added, padded and grown as any other, and merged where they overlap."""
        flagged = active.ravel()
        extra = [Roi(x0, y0, x1, y1) for cell, x0, y0, x1, y1 in boxes if flagged[cell]]
        if not extra:
            return rois, cores
        more_rois, more_cores = rois_of_boxes(extra, self.params, self.grid.frame_shape)
        return merge_rois(rois + more_rois), merge_rois(cores + more_cores)

    def components(self, active: NDArray[np.bool_]) -> list[tuple[int, int, int, int]]:
        """Cell rectangles (r0, c0, r1, c1), inclusive, of the connected active regions."""
        if not self.params.expand_cells:
            return _grid_components(active.tolist(), self.params.connectivity)
        a = cv2.dilate(active.astype(np.uint8), self._kernel)
        n, _, stats, _ = cv2.connectedComponentsWithStats(a, connectivity=self.params.connectivity)
        return [(int(s[1]), int(s[0]), int(s[1] + s[3] - 1), int(s[0] + s[2] - 1))
                for s in stats[1:n]]

    def _tighten(self, r: Roi, change: NDArray[np.uint8], step: int, level: float,
                 floor: float = 0.0) -> tuple[list[Roi], float]:
        """Boxes around the rows/columns of `r` holding enough changed pixels, split where a
        gap of `split_gap_px` without any separates them (two objects in one component);
        `change` is the per-pixel |I(t) - I(t-1)| of every `step`-th row. A column counts
        with at least `floor` changed pixels too; returns the boxes and the fullest column."""
        s0, s1 = -(-r.y0 // step), -(-r.y1 // step)  # sampled rows inside r
        if s1 <= s0:
            return [], 0.0
        _, b = cv2.threshold(change[s0:s1, r.x0 : r.x1], level, 1, cv2.THRESH_BINARY)
        cols = cv2.reduce(b, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
        p = self.params
        # A few hundred column counts: plain array methods (numpy's Python wrappers such as
        # flatnonzero or amax cost more than the work).
        top = float(np.maximum.reduce(cols))
        col_min = p.min_count
        xs = _at_least(cols, max(col_min, floor))
        boxes = []
        for xa, xb in _runs(xs, p.split_gap_px):
            # Each band is trimmed against its own fullest column: a strongly swaying edge
            # elsewhere in the component must not hide a small object. Bands of a pixel or
            # two, or far fainter than the fullest, are edges swaying, not objects.
            band = cols[xa : xb + 1]
            band_top = float(np.maximum.reduce(band))
            if xb - xa + 1 < p.min_band_px or band_top < p.band_share * top:
                continue
            keep = _at_least(band, max(col_min, p.min_share * band_top, floor))
            xa, xb = xa + int(keep[0]), xa + int(keep[-1])
            rows = cv2.reduce(b[:, xa : xb + 1], 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
            ys = _at_least(rows, max(p.min_count, p.min_share * float(np.maximum.reduce(rows))))
            for ya, yb in _runs(ys, -(-p.split_gap_px // step)):
                # A sampled row stands for the rows up to the next sampled one either side.
                boxes.append(Roi(r.x0 + xa, max((s0 + ya) * step - step + 1, r.y0),
                                 r.x0 + xb + 1, min((s0 + yb + 1) * step, r.y1)))
        return boxes, top

    def _on_active(self, box: Roi, active: list[list[bool]]) -> bool:
        """Whether `box` overlaps a cell the chip flagged."""
        g = self.grid
        R, C = g.grid_shape
        r0, r1 = min(box.y0 // g.m, R - 1), min((box.y1 - 1) // g.m, R - 1)
        c0, c1 = min(box.x0 // g.n, C - 1), min((box.x1 - 1) // g.n, C - 1)
        return any(any(row[c0 : c1 + 1]) for row in active[r0 : r1 + 1])

    def _tighten_grow(self, cells: tuple[int, int, int, int], change: NDArray[np.uint8],
                      step: int, level: float, active: list[list[bool]]) -> list[Roi]:
        """Tighten inside the component's cells; where the moving pixels come within
        `grow_margin_px` of the edge of those cells next to an unflagged cell (an object
        straddling into a cell whose share stayed under the chip's threshold), tighten in that
        neighbour strip too."""
        R, C = self.grid.grid_shape
        r0, c0, r1, c1 = cells
        region = Roi(*self.grid.cell_rect(r0, c0, r1, c1))
        boxes, top = self._tighten(region, change, step, level)
        if not boxes:
            return [region]  # nothing passes the pixel test: the chip's word wins
        # A neighbour strip must show change like the flagged cells' own, not its own faint
        # best (background sway on an edge).
        floor = self.params.min_share * top
        g = self.params.grow_margin_px
        for _ in range(2):
            tight = boxes[0]
            for bx in boxes[1:]:
                tight = tight.union(bx)
            strips = []
            if tight.y0 - region.y0 < g and r0 > 0:
                r0 -= 1
                strips.append((r0, c0, r0, c1))
            if region.y1 - tight.y1 < g and r1 < R - 1:
                r1 += 1
                strips.append((r1, c0, r1, c1))
            if tight.x0 - region.x0 < g and c0 > 0:
                c0 -= 1
                strips.append((r0, c0, r1, c0))
            if region.x1 - tight.x1 < g and c1 < C - 1:
                c1 += 1
                strips.append((r0, c1, r1, c1))
            if not strips:
                break
            region = Roi(*self.grid.cell_rect(r0, c0, r1, c1))
            for cell_strip in strips:
                boxes += self._tighten(Roi(*self.grid.cell_rect(*cell_strip)), change, step,
                                       level, floor)[0]
        if len(boxes) == 1:
            return boxes
        boxes = _join_close(boxes, self.params.split_gap_px)
        # A box the component's bounding rectangle picked up in a cell the chip left alone
        # (an edge swaying in a corner of an L-shaped component) is not a cue.
        return [b for b in boxes if self._on_active(b, active)] or boxes

    def detect(
        self,
        active: NDArray[np.bool_],
        change: NDArray[np.uint8] | None = None,
        row_step: int = 1,
        common_mode: float = 0.0,
    ) -> list[Roi]:
        """ROIs of one frame from the active cells; `change` (the per-pixel |I(t) - I(t-1)|
        of every `row_step`-th row) lets the rectangles tighten."""
        return self.detect_with_cores(active, change, row_step, common_mode)[0]

    def detect_with_cores(
        self,
        active: NDArray[np.bool_],
        change: NDArray[np.uint8] | None = None,
        row_step: int = 1,
        common_mode: float = 0.0,
    ) -> tuple[list[Roi], list[Roi]]:
        """The flow ROIs and, inside them, the padded cue boxes before growing to the
        engine's minimum side (where the tasks look for the moving objects)."""
        cells = active.tolist()
        if not any(map(any, cells)):
            return [], []
        p = self.params
        level = max(p.min_level, p.noise_factor * common_mode)
        boxes: list[Roi] = []
        for r0, c0, r1, c1 in (self.components(active) if p.expand_cells
                               else _grid_components(cells, p.connectivity)):
            if p.tighten and change is not None:
                boxes += self._tighten_grow((r0, c0, r1, c1), change, row_step, level, cells)
            else:
                boxes.append(Roi(*self.grid.cell_rect(r0, c0, r1, c1)))
        return rois_of_boxes(boxes, p, self.grid.frame_shape)


def rois_of_boxes(boxes: list[Roi], p: CueParams, shape: tuple[int, int]
                  ) -> tuple[list[Roi], list[Roi]]:
    """Boxes of change to (flow ROIs, cue boxes): each padded for the flow engine and grown to
    its minimum sizes, and padded by the task margin; both merged where they overlap."""
    H, W = shape
    rois, cores = [], []
    for box in boxes:
        cores.append(box.padded(p.task_pad_px, W, H))
        roi = box.padded(p.pad_px, W, H)
        if p.min_side_px:
            roi = roi.at_least(p.min_side_px, W, H)
        if p.min_long_side_px:
            roi = roi.long_side_at_least(p.min_long_side_px, W, H)
        rois.append(roi)
    return merge_rois(rois), merge_rois(cores)
