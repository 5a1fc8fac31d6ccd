"""Eq. 1-3: frames to one gate pulse per array cell.

Block averaging maps an H x W frame onto the R x C array (m x n pixels per cell). The change a
cell sees is, by default, the block mean of the per-pixel |I(t) - I(t-1)| (`change="mean-abs"`):
at 4 x 4 a pedestrian moving inside a 200 x 200 block barely changes the block's *mean* (it
only swaps which background it hides), while the mean absolute change counts every pixel it
touched. `change="block-mean"` is the paper's literal |mean_t - mean_(t-1)|.

The change is taken against a reference frame (`reference`):
- `"camera"` (default): the previous frame moved with the camera (vision/camera.py: a
  homography or translation estimated on reduced frames, only when most of the frame changed)
  and corrected by the global brightness offset (drift, gain, flicker: the median change of
  block means). From the change image that leaves, the sensor's noise is estimated (a low
  quantile of the per-pixel change, see camera.noise_scale). The noise floor subtracted before
  Eq. 1 is the mean change of a still cell plus `noise_z` standard deviations of a cell's mean
  over its sampled pixels. It therefore follows the sensor, the scene and the cell size: a
  12 x 12 px cell of a 64 x 64 array averages far fewer pixels than a 200 x 200 px one, and its
  floor sits higher.
- `"previous"`: the previous frame as it is, the paper's frame difference. Global drift and
  noise are then rejected by a common-mode level, a low quantile over the cells
  (`common_mode_quantile`), so motion on more than three quarters of the cells is taken for
  drift. With `change="block-mean"` and `common_mode_quantile=none` this is the paper's Eq. 1
  literally.

    Eq. 1  V  = a * (change - floor)
    Eq. 2  V^ = |V|
    Eq. 3  V~ = plus1 * (V^ - bia1)   if V^ > Vth   (strong change: negative pulse, potentiate)
           V~ = plus2 * (V^ - bia2)   otherwise     (mild change: positive pulse, depress)

The defaults make the mild branch a strong positive pulse, so every frame a quiet cell is
depressed again and the array forgets old motion: the ROI follows the object.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision import cue_kernel
from neuroflow_hil.vision.camera import (
    MEAN_PER_S,
    MOVING_SHARE,
    SD_PER_S,
    CameraMotion,
    CameraMotionEstimator,
    ChangeStats,
    ToleratedReference,
)
from neuroflow_hil.vision.cue_kernel import EncodeKernel
from neuroflow_hil.vision.settings import check_range, parse_settings
from neuroflow_hil.vision.specks import SpeckBox, SpeckDetector, SpeckParams

F64 = NDArray[np.float64]
#: `row_step=0`: every DEFAULT_ROW_STEP-th row, or every SPARSE_ROW_STEP-th where a cell then
#: still keeps MIN_SAMPLED_ROWS sampled rows.
DEFAULT_ROW_STEP = 4
SPARSE_ROW_STEP = 8
MIN_SAMPLED_ROWS = 25
#: Eq. 1's change per cell: the mean absolute pixel change, or the paper's literal difference
#: of block means.
CHANGE_KINDS = ("mean-abs", "block-mean")
#: What the change is taken against: the previous frame moved with the camera, or as it is.
REFERENCES = ("camera", "previous")
#: The noise and the brightness offset are read on every NOISE_ROW_STEP-th row of the
#: sampled change image, every HIST_COL_STEP-th pixel (as native/cue_kernel.c does).
NOISE_ROW_STEP = 8
HIST_COL_STEP = 4
NOISE_SAMPLES = 2000
#: Cells smaller than this (px) take the change within `tolerance_px` on a still camera too
#: (below it an edge swaying by a fraction of a pixel can fill enough of a cell).
STILL_TOLERANCE_CELL_PX = 50 * 50
#: Up to this many cells Eq. 1-3 run on plain floats, beyond it on numpy arrays.
PLAIN_CELLS = 64
#: A brightness offset smaller than this (grey levels) is left to the noise floor.
MIN_OFFSET = 1.0


@dataclass(frozen=True)
class EncoderParams:
    a: float = 1.0  # V per grey level of change
    # V: above it a change is "strong". Measured on the synthetic scenes: drift, noise and
    # background sway alone stay below 0.7 V per cell, a 19 px ball split over four 160 x 120
    # cells still gives 1.45 V in one of them.
    vth: float = 1.0
    plus1: float = -1.0
    bia1: float = -12.0  # strong branch: V~ = -(V^ + 12) V, i.e. -13 V at threshold
    plus2: float = -0.5
    bia2: float = 30.0  # mild branch: V~ = 15 - V^/2 V, a full depress
    width_s: float = 1e-4  # pulse width
    change: str = "mean-abs"  # or "block-mean" (the paper's literal Eq. 1 on block means)
    # Average every row_step-th pixel row of each block (the stage is bound by reading the
    # frames). 0: every 4th row, every 8th where each cell still keeps >= 25 sampled rows
    # (cells of >= 200 rows, e.g. 800 x 800 on 4 x 4: the same recall and ROIs within a few
    # px, ~30 us less per frame right after the flow engine).
    row_step: int = 0
    common_mode_quantile: float | None = 0.25  # reference "previous": None, no common mode
    reference: str = "camera"  # or "previous" (the frame difference, with the common mode)
    # reference "camera": the floor's margin, in standard deviations of a still cell's mean
    noise_z: float = 6.0
    # reference "camera", a moving camera (or cells under STILL_TOLERANCE_CELL_PX): the
    # camera model's error (a swaying edge's) tolerated, px, see camera.ToleratedReference
    tolerance_px: int = 1
    # ... and the change image the cue stage tightens on is opened along its rows over this
    # many pixels: the residual texture the model leaves is specks, moving edges are runs
    open_px: int = 5
    # ... and a cell over the floor by this share of the strong level (vth / a) that touches
    # a strong cell, directly or through such cells, is made strong too (hysteresis): a
    # camera that follows an object leaves weak change on the object's parts between those
    # that move against the background (a dog's back between its legs and head). 0: off
    join_share: float = 0.5
    # reference "camera", a still camera: specks (vision/specks.py), small things whose
    # cell's mean hardly changes. A cell with speck_px sampled pixels changed by more than
    # speck_z noise scales and speck_level grey levels, against the previous frame and
    # against the frame speck_frames back, is a strong change. speck_z=0: the mean alone.
    speck_z: float = 8.0
    speck_level: float = 16.0
    speck_px: int = 2
    speck_frames: int = 8

    def __post_init__(self) -> None:
        if self.change not in CHANGE_KINDS:
            raise ConfigError(f"encoder setting change must be {' or '.join(CHANGE_KINDS)}, "
                              f"got {self.change!r}")
        if self.reference not in REFERENCES:
            raise ConfigError(f"encoder setting reference must be {' or '.join(REFERENCES)}, "
                              f"got {self.reference!r}")
        if self.reference == "camera" and self.change != "mean-abs":
            raise ConfigError("encoder setting change=block-mean needs reference=previous (the "
                              "camera reference works on the per-pixel change)")
        check_range("encoder", "noise_z", self.noise_z, lo=0)
        check_range("encoder", "tolerance_px", self.tolerance_px, lo=0, hi=3)
        check_range("encoder", "open_px", self.open_px, lo=0, hi=31)
        check_range("encoder", "join_share", self.join_share, lo=0, hi=1)
        check_range("encoder", "speck_z", self.speck_z, lo=0)
        check_range("encoder", "speck_level", self.speck_level, lo=0, hi=255)
        check_range("encoder", "speck_px", self.speck_px, lo=1)
        check_range("encoder", "speck_frames", self.speck_frames, lo=1, hi=64)
        check_range("encoder", "a", self.a, lo=0, lo_open=True)
        check_range("encoder", "width_s", self.width_s, lo=0, lo_open=True)
        check_range("encoder", "row_step", self.row_step, lo=0)
        for name in ("vth", "plus1", "bia1", "plus2", "bia2"):
            check_range("encoder", name, getattr(self, name))
        if self.common_mode_quantile is not None:
            check_range("encoder", "common_mode_quantile", self.common_mode_quantile, lo=0, hi=1)

    @classmethod
    def parse(cls, text: str) -> EncoderParams:
        """`"vth=1.5,width_s=2e-4"` -> params (the defaults elsewhere); errors are one line."""
        base = cls()
        return replace(base, **parse_settings(base, text, "encoder"))


class BlockGrid:
    """Sums m x n pixel blocks of a frame onto an R x C grid (exact, via one cv2.reduce)."""

    def __init__(self, frame_shape: tuple[int, int], grid_shape: tuple[int, int]) -> None:
        H, W = frame_shape
        R, C = grid_shape
        if H < R or W < C:
            raise ConfigError(f"frame {W}x{H} is smaller than the {R}x{C} array")
        self.frame_shape = (H, W)
        self.grid_shape = (R, C)
        self.m, self.n = H // R, W // C
        # Pixel edges of each cell; the last row/column of cells also takes the remainder.
        self.y_edges = [i * self.m for i in range(R)] + [H]
        self.x_edges = [j * self.n for j in range(C)] + [W]
        self._inv_area = 1.0 / float(self.m * self.n)
        # Row-run sums of uint8 images go into these buffers (no allocation per frame).
        self._runs = np.empty((R * self.m * C, 1), np.int32)
        self._sums = np.empty((R, C), np.int32)

    def sums(self, img: NDArray) -> NDArray:
        """Sum of each m x n block (the remainder rows/columns are left out)."""
        R, C = self.grid_shape
        m, n = self.m, self.n
        core = img[: R * m, : C * n]
        if core.strides[1] != core.itemsize or core.strides[0] != core.shape[1] * core.itemsize:
            core = np.ascontiguousarray(core)
        # Each image row split into C runs of n pixels; summing a run is one reduce, and the
        # m runs of a block one more (exact in int32 for uint8 images).
        if img.dtype == np.uint8:
            runs = cv2.reduce(core.reshape(R * m * C, n), 1, cv2.REDUCE_SUM, dst=self._runs,
                              dtype=cv2.CV_32S)
            return np.add.reduce(runs.reshape(R, m, C), axis=1, out=self._sums)
        runs = cv2.reduce(core.reshape(R * m * C, n), 1, cv2.REDUCE_SUM, dtype=cv2.CV_64F)
        return np.add.reduce(runs.reshape(R, m, C), axis=1)

    def mean(self, img: NDArray) -> NDArray[np.float64]:
        """Mean of each m x n block (the remainder rows/columns are left out of the mean)."""
        return self.sums(img) * self._inv_area

    def mean_list(self, img: NDArray) -> list[float]:
        """`mean` as a row-major list of Python floats (what the per-frame path works on)."""
        inv = self._inv_area
        return [s * inv for s in self.sums(img).ravel().tolist()]

    def cell_rect(self, r0: int, c0: int, r1: int, c1: int) -> tuple[int, int, int, int]:
        """Pixel rectangle (x0, y0, x1, y1), exclusive ends, of cells r0..r1 x c0..c1."""
        return self.x_edges[c0], self.y_edges[r0], self.x_edges[c1 + 1], self.y_edges[r1 + 1]


@dataclass
class Encoded:
    """One frame through Eq. 1-3. `change`, `v` and `v_abs` are built when asked: the
    per-frame path works on the cells as plain floats."""

    cells: Sequence[float]  # change per cell, row-major, grey levels (before the floor)
    grid_shape: tuple[int, int]
    a: float  # Eq. 1 gain (V per grey level)
    # The change of a still cell (grey levels): the common mode, or with the camera
    # reference the noise's mean |d|; the cue stage's per-pixel levels scale with it.
    common_mode: float
    pulses: F64  # Eq. 3, clipped to the board limit (V)
    # |I(t) - reference| of every row_step-th row ("mean-abs"). It lives in one of the
    # encoder's two buffers: valid until the encode after next.
    absdiff: NDArray[np.uint8] | None
    row_step: int
    floor: float | None = None  # subtracted before Eq. 1 (None: the common mode)
    camera: CameraMotion | None = None  # the camera reference's motion estimate
    offset: float = 0.0  # the global brightness offset taken out (grey levels)
    # the camera reference: the share of the sampled pixels changed far beyond noise
    changed_share: float | None = None
    # cells made strong by specks alone, each with the box of its specks
    speck_boxes: tuple[SpeckBox, ...] = ()
    # cells made strong by touching a strong cell (a moving camera, `join_share`), row-major
    joined: tuple[int, ...] = ()

    @cached_property
    def change(self) -> F64:
        """Per cell, grey levels (before common-mode rejection)."""
        return np.array(self.cells).reshape(self.grid_shape)

    @cached_property
    def v(self) -> F64:
        """Eq. 1 (V)."""
        floor = self.common_mode if self.floor is None else self.floor
        return (self.change - floor) * self.a

    @cached_property
    def v_abs(self) -> F64:
        """Eq. 2 (V)."""
        return np.abs(self.v)


class Encoder:
    """Turns consecutive frames into the per-cell gate pulses of Eq. 1-3."""

    def __init__(
        self,
        frame_shape: tuple[int, int],
        grid_shape: tuple[int, int],
        params: EncoderParams | None = None,
        vmax_abs: float = 15.0,
        native: bool | None = None,
    ) -> None:
        """`native`: use the compiled kernel (None: where it is available and covers the
        settings; False: the Python code, e.g. to compare the two)."""
        self.params = params or EncoderParams()  # its ranges checked when it was made
        self.grid = BlockGrid(frame_shape, grid_shape)
        step = self.params.row_step
        if step == 0:
            sparse = frame_shape[0] // grid_shape[0] >= SPARSE_ROW_STEP * MIN_SAMPLED_ROWS
            step = SPARSE_ROW_STEP if sparse else DEFAULT_ROW_STEP
        # The sampled rows must fall into the cells as the frame's rows do: the step divides
        # the cell height (a 480-row frame on 64 rows of cells has 7-row cells, read whole;
        # on 32 rows, 15-row cells, every 3rd row).
        cell_rows = max(frame_shape[0] // grid_shape[0], 1)
        below = max(d for d in range(1, step + 1) if cell_rows % d == 0)
        above = min(d for d in range(step, cell_rows + 1) if cell_rows % d == 0) \
            if cell_rows >= 2 * step else below
        step = below if below > 1 or above > 2 * step else above
        self._step = step
        # The same cells over the row-sampled image.
        self._sampled = BlockGrid(((frame_shape[0] + step - 1) // step, frame_shape[1]), grid_shape)
        self.vmax_abs = float(vmax_abs)
        self._prev_mean: list[float] | None = None
        n_cells = grid_shape[0] * grid_shape[1]
        q = self.params.common_mode_quantile
        camera = self.params.reference == "camera"
        self._cm_rank = None if q is None or camera else min(int(q * (n_cells - 1)), n_cells - 1)
        self._camera = CameraMotionEstimator(frame_shape) if camera else None
        self._tolerated = ToleratedReference(self.params.tolerance_px,
                                             native=False if native is False else None,
                                             ) if camera else None
        self._open = np.ones((1, self.params.open_px), np.uint8) if self.params.open_px > 1 \
            else None
        self._still_tolerance = camera and self.params.tolerance_px > 0 \
            and self.grid.m * self.grid.n < STILL_TOLERANCE_CELL_PX
        rows = -(-frame_shape[0] // step)  # sampled rows
        self._hist = np.zeros(511, np.longlong)
        # every k-th sampled row into the histogram, k up to NOISE_ROW_STEP while at least
        # NOISE_SAMPLES pixels are read (a small frame reads all its sampled rows)
        per_row = -(-frame_shape[1] // HIST_COL_STEP)
        self._hist_rows = int(min(NOISE_ROW_STEP, max(1, rows * per_row // NOISE_SAMPLES)))
        # The reference frame's sampled rows, laid out so that a view of it reads like a
        # full frame sampled every `step`-th row (row s * step of the view is row s here):
        # both paths then read it as they read the previous frame.
        pitch = step * -(-frame_shape[1] // step)
        self._ref_store = np.zeros(rows * pitch + pitch, np.uint8)
        self._ref_rows = np.lib.stride_tricks.as_strided(
            self._ref_store, shape=(rows, frame_shape[1]), strides=(pitch, 1))
        self._ref_view = np.lib.stride_tricks.as_strided(
            self._ref_store, shape=frame_shape, strides=(pitch // step, 1))
        # The noise floor's margin: noise_z standard deviations of a cell's mean over its
        # sampled pixels.
        sampled_px = self._sampled.m * self._sampled.n if step > 1 else self.grid.m * self.grid.n
        self._floor_per_s = MEAN_PER_S + self.params.noise_z * SD_PER_S / np.sqrt(sampled_px)
        # Two change buffers, alternating, so a frame's change image is not overwritten by the
        # next frame's while someone still holds it, and nothing is allocated per frame.
        self._diff = [np.empty((rows, frame_shape[1]), np.uint8) for _ in range(2)]
        p = self.params
        self._specks = SpeckDetector(
            self.grid, self._sampled if step > 1 else self.grid, step,
            SpeckParams(p.speck_z, p.speck_level, p.speck_px, p.speck_frames),
            native=False if native is False else None,
        ) if camera and p.speck_z > 0 else None
        self._pass_specks: list[int] = []  # the last camera pass's speck count per cell
        self._flip = 0
        self._eq3_x, self._eq3_v = self._eq3_table()
        self._native: EncodeKernel | None = None
        if native is not False and self.params.change == "mean-abs" \
                and cue_kernel.available(n_cells):
            self._native = EncodeKernel(self._sampled if step > 1 else self.grid, step,
                                        self.params, self.vmax_abs, self._cm_rank)
        elif native:
            raise ConfigError("the compiled encoder is not available here "
                              f"({cue_kernel.status()}) or does not cover change="
                              f"{self.params.change!r} or {n_cells} cells")

    @property
    def native(self) -> bool:
        """Whether frames go through the compiled kernel."""
        return self._native is not None

    def _eq3(self, v_abs: F64) -> F64:
        p = self.params
        # a product past the float range is clipped to the board limit like any other
        with np.errstate(over="ignore"):
            out = np.where(v_abs > p.vth, p.plus1 * (v_abs - p.bia1), p.plus2 * (v_abs - p.bia2))
        return np.clip(out, -self.vmax_abs, self.vmax_abs)

    def _eq3_table(self) -> tuple[F64, F64]:
        """Eq. 3 with its clipping is piecewise linear in V^: its breakpoints, so a frame's
        pulses are one `np.interp` (one call instead of seven on a few cells)."""
        p = self.params
        vmax = self.vmax_abs

        def kinks(gain: float, bias: float, lo: float, hi: float) -> list[float]:
            if gain == 0:
                return []
            return sorted(x for x in (bias + vmax / gain, bias - vmax / gain) if lo < x < hi)

        start = np.nextafter(max(p.vth, 0.0), np.inf)  # the first "strong" value
        strong = kinks(p.plus1, p.bia1, start, np.inf)
        xs = [0.0] + kinks(p.plus2, p.bia2, 0.0, p.vth) + [p.vth] if p.vth >= 0 else []
        xs += [start, *strong, max([start, *strong]) + 1.0]  # constant (clipped) beyond
        x = np.array(xs, np.float64)
        return x, self._eq3(x)

    def pulses_for(self, v_abs: F64) -> F64:
        """Eq. 3 for given Eq. 2 values, clipped to the board's |V_gs| limit."""
        return np.interp(v_abs, self._eq3_x, self._eq3_v)

    def _pulses_of(self, cells: Sequence[float], cm: float, over_floor: bool = False) -> F64:
        """Eq. 1-3 of one frame's cells, as plain floats: on a few cells a handful of float
        operations cost less than the numpy calls they replace (each one a cold start right
        after the flow engine has had the caches). The same branches as `_eq3`. `over_floor`:
        `cm` is the camera reference's noise floor, and a change below it is none (Eq. 2's
        absolute value only for the common mode, which sits inside the cells' spread)."""
        p = self.params
        if len(cells) > PLAIN_CELLS:  # a large array: numpy's loops, the same arithmetic
            v = (np.asarray(cells, np.float64) - cm) * p.a
            v_abs = np.maximum(v, 0.0) if over_floor else np.abs(v)
            with np.errstate(over="ignore"):
                x = np.where(v_abs > p.vth, p.plus1 * (v_abs - p.bia1),
                             p.plus2 * (v_abs - p.bia2))
            return np.clip(x, -self.vmax_abs, self.vmax_abs).reshape(self.grid.grid_shape)
        a, vth, vmax = p.a, p.vth, self.vmax_abs
        g1, b1, g2, b2 = p.plus1, p.bia1, p.plus2, p.bia2
        out = []
        for c in cells:
            v = (c - cm) * a
            v_abs = (v if v > 0.0 else 0.0) if over_floor else abs(v)
            x = g1 * (v_abs - b1) if v_abs > vth else g2 * (v_abs - b2)
            out.append(vmax if x > vmax else -vmax if x < -vmax else x)
        return np.array(out).reshape(self.grid.grid_shape)

    def _pass(self, ref: NDArray[np.uint8], cur: NDArray[np.uint8]
              ) -> tuple[Sequence[float], NDArray[np.uint8] | None, F64, float]:
        """The change against `ref` (the previous frame): (cells, change image, pulses, common
        mode)."""
        p = self.params
        st = self._step
        kernel = self._native
        if kernel is not None and ref.shape == cur.shape == self.grid.frame_shape:
            absdiff = self._diff[self._flip ^ 1]
            try:
                cells, pulses, cm = kernel(ref, cur, absdiff)
            except (TypeError, ValueError):  # not uint8, or a layout it cannot read
                pass
            else:
                self._flip ^= 1
                return cells, absdiff, pulses, cm
        grid = self._sampled if st > 1 else self.grid
        absdiff = None
        if p.change == "mean-abs":
            self._flip ^= 1
            absdiff = cv2.absdiff(cur[::st], ref[::st], dst=self._diff[self._flip])
            cells = grid.mean_list(absdiff)
        else:
            m = grid.mean_list(cur[::st])
            prev_m = self._prev_mean if self._prev_mean is not None else grid.mean_list(ref[::st])
            cells = [abs(x - y) for x, y in zip(m, prev_m, strict=True)]
            self._prev_mean = m
        cm = 0.0 if self._cm_rank is None else sorted(cells)[self._cm_rank]
        return cells, absdiff, self._pulses_of(cells, cm), cm

    def _camera_pass(self, ref: NDArray[np.uint8], cur: NDArray[np.uint8]
                     ) -> tuple[Sequence[float], NDArray[np.uint8], F64, ChangeStats]:
        """The change against `ref` with the camera reference's statistics (its histogram of
        the signed change) and the pulses over the noise floor they give. With specks, their
        count per cell goes to `_pass_specks`."""
        st = self._step
        kernel = self._native
        lim = None if self._specks is None else self._specks.lim
        if kernel is not None and ref.shape == cur.shape == self.grid.frame_shape:
            absdiff = self._diff[self._flip ^ 1]
            hist = self._hist
            hist.fill(0)
            try:
                cells, pulses, got, specks = kernel.with_floor(
                    ref, cur, absdiff, hist, self._hist_rows, self._floor_per_s, lim)
            except (TypeError, ValueError):  # not uint8, or a layout it cannot read
                pass
            else:
                self._flip ^= 1
                self._pass_specks = specks
                return cells, absdiff, pulses, ChangeStats(*got)
        self._flip ^= 1
        absdiff = cv2.absdiff(cur[::st], ref[::st], dst=self._diff[self._flip])
        grid = self._sampled if st > 1 else self.grid
        cells = grid.mean_list(absdiff)
        if lim is not None:
            over = cv2.threshold(absdiff, lim, 1, cv2.THRESH_BINARY)[1]
            self._pass_specks = grid.sums(over).ravel().tolist()
        stats = ChangeStats.of(ref[::st][:: self._hist_rows, ::HIST_COL_STEP],
                               cur[::st][:: self._hist_rows, ::HIST_COL_STEP])
        floor = self._floor_per_s * stats.noise_s
        return cells, absdiff, self._pulses_of(cells, floor, over_floor=True), stats

    def encode(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8]) -> Encoded:
        p = self.params
        st = self._step
        shape = self.grid.grid_shape
        if self._camera is None:
            cells, absdiff, pulses, cm = self._pass(prev, cur)
            return Encoded(cells, shape, p.a, cm, pulses, absdiff, st)
        # The camera reference: the change against the previous frame as it is, which also
        # says whether the camera moved and by how much the light changed; again against the
        # previous frame moved and brightness-corrected where it has to be.
        cells, absdiff, pulses, stats = self._camera_pass(prev, cur)
        counted: NDArray[np.uint8] | None = None  # the change image the cells came from
        speck_boxes: tuple[SpeckBox, ...] = ()
        motion = CameraMotion.still(self.grid.frame_shape)
        rows = self._ref_rows
        tolerated = self._tolerated
        assert tolerated is not None
        # the reference is built on whole 8-bit frames (the tracking and warping need them)
        full = prev.shape == cur.shape == self.grid.frame_shape and prev.dtype == cur.dtype == np.uint8
        if stats.changed_share >= MOVING_SHARE and full:
            motion = self._camera.track(prev, cur)
        shift = 0
        if motion.moving:
            tolerated.write(motion, prev, cur, st, rows)
            cells, absdiff, pulses, stats = self._camera_pass(self._ref_view, cur)
            shift = _offset(stats)
            if shift:  # the light changed too: the same reference, brightness-corrected
                tolerated.write(motion, prev, cur, st, rows, shift)
                cells, absdiff, pulses, stats = self._camera_pass(self._ref_view, cur)
        elif full:
            shift = _offset(stats)
            if shift:
                # the previous frame's rows brightened or darkened by the offset (saturating)
                (cv2.add if shift > 0 else cv2.subtract)(prev[::st][: rows.shape[0]], abs(shift),
                                                          dst=rows)
                cells, absdiff, pulses, stats = self._camera_pass(self._ref_view, cur)
            if self._still_tolerance:
                # Small cells on a still camera: an edge swaying by a fraction of a pixel
                # changes enough of a cell to read as motion, so its change is taken within a
                # pixel too; the cue stage still tightens on the plain change image.
                plain = absdiff
                tolerated.write(motion, prev, cur, st, rows, shift)
                cells, counted, pulses, stats = self._camera_pass(self._ref_view, cur)
                absdiff = plain
        if motion.moving and self._open is not None:
            cv2.morphologyEx(absdiff, cv2.MORPH_OPEN, self._open, dst=absdiff)
        floor = self._floor_per_s * stats.noise_s
        if motion.moving:
            # Most of a moving camera's frame is background: the change its model leaves
            # there (texture, blur, parallax), the median cell's, is no motion either.
            ordered = sorted(cells)
            n = len(ordered)
            median = ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])
            if median > floor:
                floor = median
                pulses = self._pulses_of(cells, floor, over_floor=True)
        # what a cell made strong gets: just into Eq. 3's strong branch (a margin above float
        # rounding)
        strong = floor + p.vth / p.a + 1e-6 * (1.0 + abs(floor))
        joined: tuple[int, ...] = ()
        if motion.moving and p.join_share > 0 and p.vth > 0:
            joined = joined_cells(cells, shape, floor + p.vth / p.a,
                                  floor + p.join_share * p.vth / p.a)
            if joined:
                cells = list(cells)
                for i in joined:
                    cells[i] = strong
                pulses = self._pulses_of(cells, floor, over_floor=True)
        specks = self._specks
        if specks is not None and motion.moving:
            specks.forget()
        elif specks is not None and full:
            pair_offset = shift + stats.offset  # the offset taken out and what it left
            speck_boxes = specks.find(self._pass_specks, absdiff if counted is None else counted,
                                      cur, pair_offset, cells, strong)
            if speck_boxes:
                cells = list(cells)
                for box in speck_boxes:
                    cells[box[0]] = strong
                pulses = self._pulses_of(cells, floor, over_floor=True)
            specks.remember(cur, pair_offset, stats.noise_s)
        return Encoded(cells, shape, p.a, MEAN_PER_S * stats.noise_s, pulses, absdiff, st,
                       floor, motion, float(shift), stats.changed_share, speck_boxes, joined)


def joined_cells(cells: Sequence[float], shape: tuple[int, int], strong: float,
                 weak: float) -> tuple[int, ...]:
    """The cells (row-major) over `weak` but not over `strong` that reach a cell over
    `strong` through cells over `weak`, 8-connected. Walked on the plain list: a few cells,
    where numpy's and OpenCV's calls cost more than the walk."""
    R, C = shape
    todo = [i for i, v in enumerate(cells) if v > strong]
    reached = set(todo)
    while todo:
        i = todo.pop()
        r, c = divmod(i, C)
        for y in range(max(r - 1, 0), min(r + 2, R)):
            for x in range(max(c - 1, 0), min(c + 2, C)):
                j = y * C + x
                if j not in reached and cells[j] > weak:
                    reached.add(j)
                    todo.append(j)
    return tuple(sorted(i for i in reached if not cells[i] > strong))


def _offset(stats: ChangeStats) -> int:
    """The global brightness offset to take out (grey levels; small ones are left to the
    noise floor)."""
    return int(round(stats.offset)) if abs(stats.offset) >= MIN_OFFSET else 0
