"""Specks: small things moving in front of a still camera, which no cell's mean change shows.

A car of a few dozen pixels far down a road changes an 80 x 60 px cell's mean by a fraction
of a grey level, under the noise floor. The pixels it covers change by far more than noise
does, though. A cell with at least `px` sampled pixels whose change exceeds the speck level
(`z` noise scales, at least `level` grey levels) is a candidate. The encoder's pass counts
those pixels as it takes the change (`lim`, the level from the previous frame's noise).

Thin edges swaying by a fraction of a pixel change as strongly, every frame in the same place.
So a candidate counts only if its pixels also changed against the frame `frames` back, beyond
the range the current frame spans within one pixel of each of them (the range
`camera.ToleratedReference` takes, the other way round): sway comes back, a moving thing moves
on. A distant car moving under a pixel per frame has moved several pixels over eight frames.

The detector holds the last `frames` frames (references: the frames of a stream are not
written again); a moving camera drops them (they no longer line up with the current frame).
Until it holds that many, the oldest it holds counts, from two frames back (MIN_HELD).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision import cue_kernel
from neuroflow_hil.vision.cue_kernel import SpeckKernel

if TYPE_CHECKING:
    from neuroflow_hil.vision.encoder import BlockGrid

#: (cell, x0, y0, x1, y1): a cell (row-major index) and the box of its specks, in frame pixels
#: with exclusive ends.
SpeckBox = tuple[int, int, int, int, int]
#: Specks this close (px) to the edge shared with a strong cell belong to what is there
#: (native/cue_kernel.c SPECK_EDGE_PX).
EDGE_PX = 2
#: The older frame counts within NEAR_PX pixels along the row and NEAR_ROWS sampled rows of
#: a pixel changed over the level now (SPECK_NEAR_PX, SPECK_NEAR_ROWS): at a moving thing,
#: not where another one passed since.
NEAR_PX = 4
NEAR_ROWS = 1
#: Until `frames` frames are held (a stream's first frames, or after the camera moved), the
#: oldest one held counts if it is at least this many back: sway stays within the pixel of
#: tolerance against any frame, a thing that moves a pixel a frame has left it after two.
MIN_HELD = 2


@dataclass(frozen=True)
class SpeckParams:
    z: float = 8.0
    level: float = 16.0
    px: int = 2
    frames: int = 8


class SpeckDetector:
    """Finds the cells holding specks among one encoder's frames."""

    def __init__(self, grid: BlockGrid, sampled: BlockGrid, step: int,
                 params: SpeckParams, native: bool | None = None) -> None:
        """`sampled`: the cells over the sampled rows (`grid` itself for step 1). `native`:
        the comparison with the older frame through the compiled kernel (None: where it is
        available; False: the Python code, e.g. to compare the two)."""
        self.params = params
        compiled = native is not False and cue_kernel.available(grid.grid_shape[0]
                                                                * grid.grid_shape[1])
        if native and not compiled:
            raise ConfigError("the compiled speck test is not available here "
                              f"({cue_kernel.status()})")
        self._kernel = SpeckKernel(grid, sampled, step) if compiled else None
        self._grid, self._sampled, self._step = grid, sampled, step
        #: the speck level of this frame's pass (grey levels, integer: a change counts when
        #: it is greater), from the previous frame's noise
        self.lim = self._lim(0.0)
        # the frames, oldest first, and each one's brightness offset from the frame before
        self._held: deque[NDArray[np.uint8]] = deque(maxlen=params.frames)
        self._offsets: deque[float] = deque(maxlen=params.frames)
        self._across = np.ones((1, 3), np.uint8)
        self._near_window = np.ones((2 * NEAR_ROWS + 1, 2 * NEAR_PX + 1), np.uint8)

    def _lim(self, noise_s: float) -> int:
        p = self.params
        return min(int(math.floor(max(p.z * noise_s, p.level))), 255)

    def forget(self) -> None:
        """Drop the older frames (the camera moved: they no longer line up)."""
        self._held.clear()
        self._offsets.clear()

    def remember(self, cur: NDArray[np.uint8], pair_offset: float, noise_s: float) -> None:
        """Hold `cur` (its brightness offset from the frame before, grey levels), and take the
        next frame's speck level from its noise scale."""
        self._held.append(cur)
        self._offsets.append(pair_offset)
        self.lim = self._lim(noise_s)

    def find(self, counts: list[int], change: NDArray[np.uint8], cur: NDArray[np.uint8],
             pair_offset: float, cells: Sequence[float], strong: float
             ) -> tuple[SpeckBox, ...]:
        """The cells (row-major) whose change is under `strong` and which hold specks, each
        with the box of its specks: `counts` are their pixels above `lim` in `change` (the
        sampled |cur - previous frame|, `pair_offset` the brightness offset between the two),
        against the oldest frame held (`frames` back once as many are held, at least
        MIN_HELD back before)."""
        p = self.params
        if len(self._held) < MIN_HELD or max(counts) < p.px:
            return ()
        old = self._held[0]
        # the brightness offset old - cur: that of every pair since, the current one's too
        offset = -int(round(sum(self._offsets) - self._offsets[0] + pair_offset))
        if self._kernel is not None:
            try:
                return tuple(self._kernel(old, cur, change, self.lim, offset, cells, strong,
                                          counts, p.px))
            except (TypeError, ValueError):  # frames of another type or layout
                pass
        weak = [i for i, k in enumerate(counts) if k >= p.px and cells[i] < strong]
        C = self._grid.grid_shape[1]
        R = len(cells) // C
        spec = []
        for i in weak:
            r, c = divmod(i, C)
            sides = ((r > 0 and cells[i - C] >= strong)
                     | (r < R - 1 and cells[i + C] >= strong) << 1
                     | (c > 0 and cells[i - 1] >= strong) << 2
                     | (c < C - 1 and cells[i + 1] >= strong) << 3)
            spec.append((*self._rect(i), sides))
        found = [self._cell(old, cur, change, offset, cell) for cell in spec]
        return tuple((i, *box) for i, (k, *box) in zip(weak, found, strict=True) if k >= p.px)

    def _cell(self, old: NDArray[np.uint8], cur: NDArray[np.uint8], change: NDArray[np.uint8],
              offset: int, cell: tuple[int, ...]) -> tuple[int, int, int, int, int]:
        """(count, x0, y0, x1, y1) of one cell (s0, s1, x0, x1, y0, y1, sides: its sampled
        rows, columns and pixel rows, exclusive ends, and the sides it shares with a strong
        cell, 1 top, 2 bottom, 4 left, 8 right): the frame box of the change over `lim`, and
        the count of `_beyond_range`, or -1 where there is no box or it reaches within EDGE_PX
        of a strong side (the part of an object in that neighbour that spills over: the cue
        stage's tightening finds it by growing into this cell, CueParams.grow_margin_px).
        The compiled kernel's nf_speck_cell does the same."""
        s0, s1, x0, x1, ya, yb, sides = cell
        st = self._step
        x, y, w, h = cv2.boundingRect((change[s0:s1, x0:x1] > self.lim).view(np.uint8))
        if not w:
            return -1, 0, 0, 0, 0
        # a sampled row stands for the rows up to the next sampled one either side
        bx0, bx1 = x0 + x, x0 + x + w
        by0, by1 = max((s0 + y) * st - st + 1, ya), min((s0 + y + h) * st, yb)
        e = EDGE_PX
        if by1 <= by0 or (sides & 1 and by0 - ya < e) or (sides & 2 and yb - by1 < e) \
                or (sides & 4 and bx0 - x0 < e) or (sides & 8 and x1 - bx1 < e):
            return -1, bx0, by0, bx1, by1
        return self._beyond_range(old, cur, change, offset, (s0, s1, x0, x1)), bx0, by0, bx1, by1

    def _rect(self, cell: int) -> tuple[int, int, int, int, int, int]:
        """(s0, s1, x0, x1, y0, y1): the sampled rows, the columns and the pixel rows of
        `cell`, exclusive ends."""
        grid, sampled = self._grid, self._sampled
        r, c = divmod(cell, grid.grid_shape[1])
        return (sampled.y_edges[r], sampled.y_edges[r + 1], grid.x_edges[c],
                grid.x_edges[c + 1], grid.y_edges[r], grid.y_edges[r + 1])

    def _near(self, frame: NDArray[np.uint8], s0: int, s1: int, d: int, xa: int, xb: int
              ) -> NDArray[np.uint8]:
        """Columns xa..xb of the rows `d` below sampled rows s0..s1 (a view where they are
        all in the frame; the frame's edge row stands in for a row beyond it)."""
        st, H = self._step, frame.shape[0]
        first, last = s0 * st + d, (s1 - 1) * st + d
        if first >= 0 and last < H:
            return frame[first : last + 1 : st, xa:xb]
        rows = np.clip(np.arange(s0, s1) * st + d, 0, H - 1)
        return frame[rows, xa:xb]

    def _beyond_range(self, old: NDArray[np.uint8], cur: NDArray[np.uint8],
                      change: NDArray[np.uint8], offset: int, rect: tuple[int, int, int, int]
                      ) -> int:
        """Among the sampled pixels of `rect` (sampled rows s0..s1, columns x0..x1) near
        those whose `change` is over `lim` (NEAR_PX, NEAR_ROWS), those of the older frame
        `old` further than `lim` from the range of the current frame within a pixel of them,
        that range moved by the brightness offset `offset` = old - cur (a ToleratedReference
        of one pixel, the other way round; the compiled kernel's nf_specks_beyond does the
        same). Only near them: a thing that passed through the cell since the older frame is
        not a speck now."""
        s0, s1, x0, x1 = rect
        xa, xb = max(x0 - 1, 0), min(x1 + 1, self._grid.frame_shape[1])  # a pixel either side
        above, on, below = (self._near(cur, s0, s1, d, xa, xb) for d in (-1, 0, 1))
        lo = cv2.min(above, on)
        hi = cv2.max(above, on)
        cv2.min(lo, below, dst=lo)
        cv2.max(hi, below, dst=hi)
        lo = cv2.erode(lo, self._across)[:, x0 - xa : x1 - xa]
        hi = cv2.dilate(hi, self._across)[:, x0 - xa : x1 - xa]
        if offset:
            shift = cv2.add if offset > 0 else cv2.subtract
            lo, hi = shift(lo, abs(offset)), shift(hi, abs(offset))
        # the distance of each old pixel to the range: old - hi above it, lo - old below
        o = self._near(old, s0, s1, 0, x0, x1)
        far = cv2.max(cv2.subtract(o, hi), cv2.subtract(lo, o))
        # near the pixels changed over the limit now (the window clipped to the cell)
        near = cv2.dilate((change[s0:s1, x0:x1] > self.lim).view(np.uint8), self._near_window)
        return int(np.count_nonzero((far > self.lim) & (near > 0)))
