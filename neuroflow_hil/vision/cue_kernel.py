"""ctypes bindings of the compiled cue stage (`neuroflow_hil/native/cue_kernel.c`).

`Encoder` and `CueDetector` call these when the kernel is available (`native.library`) and
their settings are ones it covers; their results equal the Python code's bit for bit. Each
binding packs what does not change per frame once, so a frame costs one foreign call plus the
conversion of its few results.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil import native

if TYPE_CHECKING:
    from neuroflow_hil.vision.cues import CueParams, Roi
    from neuroflow_hil.vision.encoder import BlockGrid, EncoderParams

#: Larger arrays keep the Python code (the kernel sizes its per-cell scratch on the stack).
MAX_CELLS = 4096
#: ROIs a frame may produce in the kernel; more (never seen) falls back to Python.
MAX_BOXES = 1024

_P = ctypes.c_void_p
_I = ctypes.c_int
_lib: ctypes.CDLL | None = None
_bound = False


def _kernel() -> ctypes.CDLL | None:
    global _lib, _bound
    if not _bound:
        _bound = True
        lib = native.library("cue_kernel")
        if lib is not None:
            lib.nf_encode_mean_abs.restype = None
            lib.nf_encode_mean_abs.argtypes = [_P, ctypes.c_ssize_t, _P, ctypes.c_ssize_t, _I, _I,
                                               _I, _P, _I, _I, _I, _I, _I, _P, _P]
            lib.nf_cues.restype = _I
            lib.nf_cues.argtypes = [_P, _P, _P, _P, _P, _P, _P, _I, _I, ctypes.c_double, _P, _P,
                                    _P, _P, _I, _P]
        _lib = lib
    return _lib


def available() -> bool:
    return _kernel() is not None


def _addr(a: np.ndarray) -> int:
    return a.ctypes.data


class EncodeKernel:
    """Eq. 1-3 ("mean-abs" change, every `step`-th row) of a frame pair in one call."""

    def __init__(self, sampled: BlockGrid, step: int, params: EncoderParams, vmax: float,
                 cm_rank: int | None) -> None:
        lib = _kernel()
        assert lib is not None
        self._fn = lib.nf_encode_mean_abs
        R, C = sampled.grid_shape
        self.cells = R * C
        self.rows, self.width = sampled.frame_shape
        self._geometry = (self.rows, self.width, step, R, C, sampled.m, sampled.n,
                          -1 if cm_rank is None else cm_rank)
        self._eq = np.array([params.a, params.vth, params.plus1, params.bia1, params.plus2,
                             params.bia2, vmax], np.float64)
        self._eq_addr = _addr(self._eq)

    def __call__(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8],
                 diff: NDArray[np.uint8]) -> NDArray[np.float64]:
        """-> [cells (K), pulses (K), common mode] as one float64 array (a fresh one per
        frame: results that are kept stay intact). `diff` receives the change image."""
        out = np.empty(2 * self.cells + 1)
        rows, w, step, R, C, m, n, rank = self._geometry
        self._fn(_addr(prev), prev.strides[0], _addr(cur), cur.strides[0], rows, w, step,
                 _addr(diff), R, C, m, n, rank, self._eq_addr, _addr(out))
        return out

    @staticmethod
    def accepts(a: NDArray, shape: tuple[int, int]) -> bool:
        """Frames the kernel reads as they are: uint8, `shape`, pixels adjacent in a row."""
        return (a.dtype == np.uint8 and a.shape == shape and a.strides[1] == 1
                and a.strides[0] > 0)


class CueKernel:
    """Threshold of the read currents and `CueDetector.detect_with_cores` in one call."""

    def __init__(self, grid: BlockGrid, params: CueParams, make_roi: Callable[..., Roi]) -> None:
        lib = _kernel()
        assert lib is not None
        self._fn = lib.nf_cues
        R, C = grid.grid_shape
        H, W = grid.frame_shape
        self.shape = (R, C)
        self._grid = np.array([R, C, H, W, grid.m, grid.n], np.int32)
        self._y = np.array(grid.y_edges, np.int32)
        self._x = np.array(grid.x_edges, np.int32)
        p = params
        self._ip = np.array([p.connectivity, p.pad_px, p.min_side_px, p.min_long_side_px,
                             p.task_pad_px, int(p.tighten), p.min_count, p.grow_margin_px,
                             p.split_gap_px, p.min_band_px], np.int32)
        self._dp = np.array([p.min_level, p.noise_factor, p.min_share, p.band_share], np.float64)
        self._rois = np.empty((MAX_BOXES, 4), np.int32)
        self._cores = np.empty((MAX_BOXES, 4), np.int32)
        self._counts = np.zeros(2, np.int32)
        self._fixed = tuple(_addr(a) for a in (self._grid, self._y, self._x))
        self._params = (_addr(self._ip), _addr(self._dp), _addr(self._rois), _addr(self._cores),
                        MAX_BOXES, _addr(self._counts))
        self._roi = make_roi

    def __call__(self, currents: NDArray[np.float64], threshold: NDArray[np.float64],
                 change: NDArray[np.uint8] | None, step: int, common_mode: float
                 ) -> tuple[NDArray[np.bool_], list[Roi], list[Roi]] | None:
        """(active cells, ROIs, cue boxes), or None where the kernel gives up (more boxes
        than it has room for): the caller then runs the Python code."""
        active = np.empty(self.shape, np.bool_)
        grid, y, x = self._fixed
        ip, dp, rois, cores, cap, counts = self._params
        if change is None:
            status = self._fn(_addr(currents), _addr(threshold), _addr(active), grid, y, x,
                              None, 0, 1, common_mode, ip, dp, rois, cores, cap, counts)
        else:
            status = self._fn(_addr(currents), _addr(threshold), _addr(active), grid, y, x,
                              _addr(change), change.shape[0], step, common_mode, ip, dp, rois,
                              cores, cap, counts)
        if status != 0:
            return None
        n_rois, n_cores = self._counts.tolist()
        make = self._roi
        return (active, [make(*b) for b in self._rois[:n_rois].tolist()],
                [make(*b) for b in self._cores[:n_cores].tolist()])

    @staticmethod
    def covers(params: CueParams, cells: int) -> bool:
        return params.expand_cells == 0 and cells <= MAX_CELLS
