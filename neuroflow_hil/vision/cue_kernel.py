"""Bindings of the compiled cue stage (`neuroflow_hil/native/cue_kernel.c`, as the
extension module `cue_module.c`).

`Encoder`, `CueDetector`, `SpeckDetector` and `camera.ToleratedReference` call these when the
kernel is available (`native.extension`) and their settings are ones it covers; their results
equal the Python code's bit for bit. What
does not change per frame is packed once into a context, so a frame costs one call each with
the arrays as they are plus the conversion of its few results.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil import native

if TYPE_CHECKING:
    from neuroflow_hil.vision.cues import CueParams, Roi
    from neuroflow_hil.vision.encoder import BlockGrid, EncoderParams

NAME = "cue_module"


def _kernel() -> ModuleType | None:
    return native.extension(NAME)  # built and imported once, then cached there


def available(cells: int = 16) -> bool:
    """Whether the kernel is here and covers an array of `cells` cells (larger ones keep the
    Python code: the kernel sizes its per-cell scratch on the stack)."""
    mod = _kernel()
    return mod is not None and cells <= mod.layout()["max_cells"]


def status() -> str:
    """"native" or "python (<why not>)"."""
    _kernel()
    return native.status(NAME)


def tolerated() -> Callable[..., None] | None:
    """`tolerated(prev, cur, out, step, hinv, px, offset)`, the compiled
    `camera.ToleratedReference` (None where the kernel is not here)."""
    mod = _kernel()
    return None if mod is None else mod.tolerated


class EncodeKernel:
    """Eq. 1-3 ("mean-abs" change, every `step`-th row) of a frame pair in one call."""

    def __init__(self, sampled: BlockGrid, step: int, params: EncoderParams, vmax: float,
                 cm_rank: int | None) -> None:
        mod = _kernel()
        assert mod is not None
        self._fn = mod.encode
        R, C = sampled.grid_shape
        self.shape = (R, C)
        self.cells = R * C
        rows, width = sampled.frame_shape
        self._ctx = struct.pack("=8i7d", rows, width, step, R, C, sampled.m, sampled.n,
                                -1 if cm_rank is None else cm_rank, params.a, params.vth,
                                params.plus1, params.bia1, params.plus2, params.bia2, vmax)
        assert len(self._ctx) == mod.layout()["encode_ctx"]

    def __call__(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8],
                 diff: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """-> (change per cell (K), pulses (R x C), common mode), fresh arrays per frame (so
        results that are kept stay intact); `diff` receives the change image. TypeError or
        ValueError: frames it cannot read as they are."""
        cells = np.empty(self.cells)
        pulses = np.empty(self.shape)
        return cells, pulses, self._fn(self._ctx, prev, cur, diff, cells, pulses)

    def with_floor(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8],
                   diff: NDArray[np.uint8], hist: NDArray[np.longlong], hist_rows: int,
                   floor_per_s: float, speck_lim: int | None = None,
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float, float],
                              list[int] | None]:
        """The camera reference's pass: as `__call__`, and `hist` (511 counts, zeroed) gets
        the histogram of cur - prev + 255 over every `hist_rows`-th sampled row and every 4th
        pixel; the pulses are taken over floor_per_s times the noise scale it gives. With
        `speck_lim`, per cell the pixels of the change image greater than it. -> (cells,
        pulses, (changed share, offset, noise scale) as `camera.ChangeStats`, counts)."""
        cells = np.empty(self.cells)
        pulses = np.empty(self.shape)
        if speck_lim is None:
            stats = self._fn(self._ctx, prev, cur, diff, cells, pulses, hist, hist_rows,
                             floor_per_s)
            return cells, pulses, stats, None
        counts = np.empty(self.cells, np.int32)
        stats = self._fn(self._ctx, prev, cur, diff, cells, pulses, hist, hist_rows, floor_per_s,
                         speck_lim, counts)
        return cells, pulses, stats, counts.tolist()


class CueKernel:
    """Threshold of the read currents and `CueDetector.detect_with_cores` in one call."""

    def __init__(self, grid: BlockGrid, params: CueParams, make_roi: Callable[..., Roi]) -> None:
        mod = _kernel()
        assert mod is not None
        self._fn = mod.cues
        R, C = grid.grid_shape
        H, W = grid.frame_shape
        self.shape = (R, C)
        p = params
        ints = (R, C, H, W, grid.m, grid.n, p.connectivity, p.pad_px, p.min_side_px,
                p.min_long_side_px, p.task_pad_px, int(p.tighten), p.min_count,
                p.grow_margin_px, p.split_gap_px, p.min_band_px, 0)
        layout = mod.layout()
        head = struct.pack(f"={len(ints)}i", *ints)
        head += bytes(layout["cue_dp"] - len(head))
        head += struct.pack("=4d", p.min_level, p.noise_factor, p.min_share, p.band_share)
        assert len(head) == layout["cue_ctx"]
        edges = [*grid.y_edges, *grid.x_edges]
        self._ctx = head + struct.pack(f"={len(edges)}i", *edges)
        self._roi = make_roi

    def __call__(self, currents: NDArray[np.float64], threshold: NDArray[np.float64],
                 change: NDArray[np.uint8] | None, step: int, common_mode: float
                 ) -> tuple[NDArray[np.bool_], list[Roi], list[Roi]] | None:
        """(active cells, ROIs, cue boxes), or None where the kernel gives up (more boxes
        than it has room for): the caller then runs the Python code, as it does on TypeError
        or ValueError (arrays of another type, layout or shape)."""
        active = np.empty(self.shape, np.bool_)
        out = self._fn(self._ctx, currents, threshold, active, change, step, common_mode)
        if out is None:
            return None
        make = self._roi
        return active, [make(*b) for b in out[0]], [make(*b) for b in out[1]]

    @staticmethod
    def covers(params: CueParams) -> bool:
        return params.expand_cells == 0


class SpeckKernel:
    """`SpeckDetector.find`'s cells and their comparison with the older frame in one call
    (`specks` of cue_module.c)."""

    def __init__(self, grid: BlockGrid, sampled: BlockGrid, step: int) -> None:
        mod = _kernel()
        assert mod is not None
        self._fn = mod.specks
        self._step = step
        R, C = grid.grid_shape
        edges = (R, C, *grid.y_edges, *grid.x_edges, *sampled.y_edges)
        self._ctx = struct.pack(f"={len(edges)}i", *edges)

    def __call__(self, old: NDArray[np.uint8], cur: NDArray[np.uint8],
                 change: NDArray[np.uint8], lim: int, offset: int, cells: Sequence[float],
                 strong: float, counts: list[int], px: int) -> list[tuple[int, int, int, int, int]]:
        """[(cell, x0, y0, x1, y1)]. TypeError or ValueError: frames it cannot read as they
        are."""
        return self._fn(self._ctx, old, cur, change, self._step, float(lim), offset, cells,
                        strong, counts, px)
