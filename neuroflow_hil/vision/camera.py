"""Camera motion and global change: what the cue stage compares each frame with.

When the camera moves, every textured cell changes, so the change must be taken against the
previous frame *moved with the camera*; then the chip sees only what moves on its own. Global
brightness changes (drift, gain, flicker) and sensor noise are taken out the same way, by a
model of them, rather than by discarding change that covers many cells.

- `ChangeStats` reads a histogram of the signed pixel change, which the encoder's own pass over
  the frames fills (every 8th sampled row, every 4th pixel). From it come the share of pixels
  that changed far beyond noise (most of them when the camera moves over a textured scene, the
  object's when it is still), the median change (the global brightness offset), and the noise
  scale: a low quantile of the change about that median, which the pixels of moving things
  cannot reach while at least a quarter of the pixels is still.
- `CameraMotionEstimator.track` runs only when that share is large. Pyramidal Lucas-Kanade
  tracks a fixed grid of points on frames reduced to 1/4 per side, or less where that would
  leave fewer than FINE_MIN_PX pixels along the longer side. Where their median
  translation explains them to within half a pixel, that translation is the model; otherwise
  a homography is fitted to them (PROSAC, then least squares on its inliers).
- `CameraMotion` warps the previous frame onto the sampled rows of the current one, and gives
  the camera's flow field for the background outside the ROIs.
- `ToleratedReference` (the default, a pixel's tolerance) compares each sampled pixel with the
  range of the previous frame around where the model puts it, each 16-pixel block of a row
  moved by the model's offset at its centre (compiled: `cue_kernel.c`, `nf_tolerated`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.vision import cue_kernel

#: Reduction factor (per side) of the frames the tracking works on ...
FINE = 4
#: ... at most, so that the reduced frame keeps this many pixels along its longer side: the
#: tracks' precision is a fraction of a reduced pixel (the dog clip at 321 x 241, reduced to
#: 80 x 60, left the model 0.4-1.0 px from its tracks; unreduced, 0.15-0.5 px).
FINE_MIN_PX = 200
#: The share of pixels changed by more than CHANGED_LEVEL grey levels (about the median
#: change) above which the camera is taken to have moved, and the tracking runs.
MOVING_SHARE = 0.3
CHANGED_LEVEL = 16
#: Noise quantile: the share of the absolute differences taken to be noise alone.
NOISE_QUANTILE = 0.25
#: Half-normal |d| (d ~ N(0, s^2)): its 25 % quantile is 0.3186 s, its mean 0.7979 s, the
#: standard deviation 0.6028 s.
_Q_PER_S = 0.3186
MEAN_PER_S = 0.7979
SD_PER_S = 0.6028
#: Grid of points tracked for the homography (rows, columns) and the LK window.
TRACK_GRID = (4, 6)
LK_WINDOW = (11, 11)
LK_LEVELS = 2
#: RANSAC (OpenCV's USAC "fast" variant) inlier distance of the homography fit (px, full
#: resolution).
HOMOGRAPHY_FIT_PX = 4.0
#: Fewer tracks than this (a flat or dark frame) give no estimate.
MIN_TRACKS = 8
#: A translation whose tracks agree within this (px, full resolution) needs no homography.
TRANSLATION_FIT_PX = 0.5
#: A track further than this from the model (px) moves on its own.
OUTLIER_PX = 1.0
#: Below this displacement anywhere in the frame (px) the camera counts as still.
STILL_PX = 0.5
#: The camera's flow field is computed on cells of this many pixels and interpolated.
FIELD_CELL = 8
#: A dense flow field is fitted on a grid of this many points (rows, columns).
FIT_GRID = (12, 16)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class CameraMotion:
    """The previous frame's motion to the current one, as a homography (full-resolution
    pixel coordinates, previous -> current). `model` is "static", "translation" or
    "homography"."""

    model: str
    matrix: F64
    frame_shape: tuple[int, int]
    #: how far the motion the model was fitted to strays from it (px, median): the flow of a
    #: still background is uncertain by about this much
    residual_px: float = 0.0
    #: the share of those tracks more than OUTLIER_PX from the model: the scene's own motion
    #: (objects, parallax); where it is most of the scene, the motion is dense
    outlier_share: float = 0.0

    @classmethod
    def still(cls, frame_shape: tuple[int, int]) -> CameraMotion:
        return cls("static", STILL, frame_shape)

    @property
    def moving(self) -> bool:
        return self.model != "static"

    def displacement(self, x: F64, y: F64) -> tuple[F64, F64]:
        """(u, v) of the previous frame's pixels (x, y)."""
        return displacement(self.matrix, x, y)

    def median_px(self) -> float:
        """Median displacement over a grid of the frame (px)."""
        if not self.moving:
            return 0.0
        H, W = self.frame_shape
        y, x = np.mgrid[0:H:H / 16, 0:W:W / 16]
        u, v = self.displacement(x.astype(np.float64), y.astype(np.float64))
        return float(np.median(np.hypot(u, v)))

    def flow(self, region: tuple[slice, slice] | None = None) -> NDArray[np.float32]:
        """The camera's flow (u, v) over `region` of the frame (all of it if None), on the
        previous frame's grid. A homography's flow is smooth: computed on the centres of
        FIELD_CELL-pixel cells reaching a cell beyond the region and interpolated bilinearly
        (cv2.resize maps those centres back onto themselves), within 0.001 px of the exact
        field for a 1 % zoom."""
        H, W = self.frame_shape
        ys, xs = region or (slice(0, H), slice(0, W))
        y0, y1, _ = ys.indices(H)
        x0, x1, _ = xs.indices(W)
        h, w = y1 - y0, x1 - x0
        if not self.moving or self.model == "translation":
            out = np.empty((h, w, 2), np.float32)
            out[..., 0] = self.matrix[0, 2] if self.moving else 0.0
            out[..., 1] = self.matrix[1, 2] if self.moving else 0.0
            return out
        # one cell more on every side, so that the region itself lies between cell centres
        c = FIELD_CELL
        ch, cw = -(-h // c) + 2, -(-w // c) + 2
        x = (x0 - c + (np.arange(cw) + 0.5) * c - 0.5)[None, :]
        y = (y0 - c + (np.arange(ch) + 0.5) * c - 0.5)[:, None]
        u, v = self.displacement(x, y)
        coarse = np.dstack([u, v]).astype(np.float32)
        grown = cv2.resize(coarse, (cw * c, ch * c), interpolation=cv2.INTER_LINEAR)
        return grown[c : c + h, c : c + w]

    def field(self) -> NDArray[np.float32] | None:
        """The camera's flow over the whole frame (H x W x 2), or None for a still camera."""
        return self.flow() if self.moving else None

    @property
    def inverse(self) -> F64:
        """The homography back from the current frame to the previous one (the 3 x 3
        closed form on plain floats: a general inversion costs more than the arithmetic)."""
        (a, b, c), (d, e, f), (g, h, i) = self.matrix.tolist()
        A, B, C = e * i - f * h, c * h - b * i, b * f - c * e
        det = a * A + d * B + g * C
        k = 1.0 / det if det else 1.0  # a singular model maps nothing back: left unscaled
        return np.array([[A * k, B * k, C * k],
                         [(f * g - d * i) * k, (a * i - c * g) * k, (c * d - a * f) * k],
                         [(d * h - e * g) * k, (b * g - a * h) * k, (a * e - b * d) * k]])

    def warp_rows(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8], step: int,
                  out: NDArray[np.uint8]) -> None:
        """The previous frame moved with the camera (bilinear), on every `step`-th row of the
        current frame, into `out` (rows x W). Where the moved frame has no pixel (it came
        into view), the current frame's own pixel is kept: no change there."""
        rows = out.shape[0]
        np.copyto(out, cur[::step][:rows])
        # out(x, s) = prev(H^-1 (x, s * step)): the inverse map of H^-1 composed with the row
        # sampling.
        sample = np.array([[1.0, 0.0, 0.0], [0.0, float(step), 0.0], [0.0, 0.0, 1.0]])
        cv2.warpPerspective(prev, self.inverse @ sample, (out.shape[1], rows), dst=out,
                            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_TRANSPARENT)


def displacement(h: F64, x: F64, y: F64) -> tuple[F64, F64]:
    """(u, v): how far homography `h` moves points (x, y) (the compiled tolerated reference
    takes its block offsets in the same steps)."""
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    u = (h[0, 0] * x + h[0, 1] * y + h[0, 2]) / w - x
    v = (h[1, 0] * x + h[1, 1] * y + h[1, 2]) / w - y
    return u, v


#: Pixels per block of a sampled row in the tolerated reference: a block takes the camera
#: model's offset at its centre, to the nearest pixel (a 1 % zoom moves the ends of a block
#: 0.08 px from that, far inside the tolerance), so its range is read from whole rows.
TOL_BLOCK = 16


def _nearest(d: F64) -> NDArray[np.int64]:
    """floor(d + 0.5), clamped to +-2^20 (far outside any frame), as the compiled kernel
    computes it (the truncation of a positive double)."""
    t = np.nan_to_num((d + 0.5) + 1048576.0, nan=0.0)
    return np.clip(t, 0.0, 2097152.0).astype(np.int64) - 1048576


class ToleratedReference:
    """The previous frame moved with the camera, as the reference of a change that tolerates
    the estimate's residual error: each current pixel is compared with the range (min to max)
    of the previous frame within `px` pixels of where the camera model puts it. A pixel the
    model puts within a pixel of where it was shows no change on texture, while things that
    moved on their own by more than that still do. Written as the current pixel clamped into
    that range, so |cur - reference| is the distance to it and the encoder's pass is
    unchanged. The compiled kernel (`cue_kernel.tolerated`) and the numpy code give the same
    bytes; `native=False` keeps the numpy code."""

    def __init__(self, px: int = 1, native: bool | None = None) -> None:
        self.px = px
        self._kernel = cue_kernel.tolerated() if px >= 1 and native is not False else None
        self._square = np.ones((2 * px + 1, 2 * px + 1), np.uint8)

    def write(self, motion: CameraMotion, prev: NDArray[np.uint8], cur: NDArray[np.uint8],
              step: int, out: NDArray[np.uint8], offset: int = 0) -> None:
        """The reference for `cur`'s every `step`-th row into `out` (rows x W); `offset`
        (grey levels) brightens the moved previous frame first (the global brightness
        change)."""
        if self.px == 0:  # brightened first, so what came into view keeps no change
            if offset:
                prev = (cv2.add if offset > 0 else cv2.subtract)(prev, abs(offset))
            motion.warp_rows(prev, cur, step, out)
            return
        back = motion.inverse if motion.moving else STILL
        if self._kernel is not None:
            try:
                self._kernel(prev, cur, out, step, back, self.px, offset)
                return
            except (TypeError, ValueError):  # not uint8, or a layout it cannot read
                pass
        self._numpy(back, prev, cur, step, out, offset)

    def _numpy(self, back: F64, prev: NDArray[np.uint8], cur: NDArray[np.uint8], step: int,
               out: NDArray[np.uint8], offset: int) -> None:
        H, W = cur.shape[:2]
        rows = out.shape[0]
        # each block's offset: round(H^-1 (xc, y) - (xc, y)) at its centre xc
        x0 = np.arange(0, W, TOL_BLOCK)
        xc = x0 + 0.5 * (np.minimum(W - x0, TOL_BLOCK) - 1)
        y = (np.arange(rows) * step).astype(np.float64)[:, None]
        u, v = displacement(back, xc, y)
        ox, oy = _nearest(u), _nearest(v)
        sx = np.arange(W) + np.repeat(ox, TOL_BLOCK, axis=1)[:, :W]
        sy = y.astype(np.int64) + np.repeat(oy, TOL_BLOCK, axis=1)[:, :W]
        inside = (sx >= 0) & (sx < W) & (sy >= 0) & (sy < H)
        at = np.clip(sy, 0, H - 1), np.clip(sx, 0, W - 1)
        # the range within px pixels, the frame's border left out (OpenCV's default border)
        lo = cv2.erode(prev, self._square)[at].astype(np.int16) + offset
        hi = cv2.dilate(prev, self._square)[at].astype(np.int16) + offset
        now = cur[::step][:rows]
        clamped = np.minimum(np.maximum(now, np.clip(lo, 0, 255)), np.clip(hi, 0, 255))
        out[...] = np.where(inside, clamped, now)


STILL = np.eye(3)


class CameraMotionEstimator:
    """Tracks the camera between frames of one size; each frame is reduced once (the
    reductions of the last two frames are kept)."""

    def __init__(self, frame_shape: tuple[int, int]) -> None:
        H, W = frame_shape
        self.frame_shape = (H, W)
        self.fine = fine_factor((H, W))
        self.fine_shape = (max(H // self.fine, 8), max(W // self.fine, 8))
        h, w = self.fine_shape
        self.scale = (W / w, H / h)
        # the pyramid reaches as far in full-resolution pixels as on frames reduced by FINE
        self.levels = LK_LEVELS + (FINE // self.fine).bit_length() - 1
        gy, gx = np.mgrid[0:TRACK_GRID[0], 0:TRACK_GRID[1]]
        margin = LK_WINDOW[0]  # grid points a window's width inside the border
        xs = margin + gx * (w - 2 * margin) / max(TRACK_GRID[1] - 1, 1)
        ys = margin + gy * (h - 2 * margin) / max(TRACK_GRID[0] - 1, 1)
        self._points = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)[:, None, :]
        # (frame, its reduction) of the last two frames reduced: the frame is held, so it is
        # the same array when it comes back (an id alone can be a freed frame's)
        self._reduced: list[tuple[NDArray[np.uint8], NDArray[np.uint8]]] = []

    def _reduce(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        if self.fine_shape == frame.shape[:2]:
            return frame
        for seen, small in self._reduced:
            if seen is frame:
                return small
        h, w = self.fine_shape
        small = cv2.resize(frame, (w, h), interpolation=cv2.INTER_LINEAR)
        self._reduced = [*self._reduced[-1:], (frame, small)]
        return small

    def track(self, prev: NDArray[np.uint8], cur: NDArray[np.uint8]) -> CameraMotion:
        """The camera's motion from frame `prev` to frame `cur` (full size): the grid's
        tracks, and the model that explains them."""
        pts = self._points
        moved, status, _ = cv2.calcOpticalFlowPyrLK(
            self._reduce(prev), self._reduce(cur), pts, None, winSize=LK_WINDOW,
            maxLevel=self.levels)
        ok = status.ravel() == 1
        if int(ok.sum()) < MIN_TRACKS:
            return CameraMotion("static", STILL, self.frame_shape)  # nothing to go by
        to_full = np.array(self.scale, np.float64)
        return _model(pts[ok, 0] * to_full, moved[ok, 0] * to_full, self.frame_shape)


def fine_factor(frame_shape: tuple[int, int]) -> int:
    """The tracking's reduction factor per side for frames of `frame_shape` (FINE, or less
    on small frames: see FINE_MIN_PX)."""
    return max(1, min(FINE, max(frame_shape) // FINE_MIN_PX))


def translation(shift: tuple[float, float], spread: float, frame_shape: tuple[int, int],
                outliers: float = 0.0) -> CameraMotion:
    if math.hypot(*shift) < STILL_PX:
        return CameraMotion("static", STILL, frame_shape, spread, outliers)
    m = np.eye(3)
    m[0, 2], m[1, 2] = shift
    return CameraMotion("translation", m, frame_shape, spread, outliers)


def _still(h: Sequence[Sequence[float]], frame_shape: tuple[int, int]) -> bool:
    """Whether homography `h` moves no pixel of the frame by STILL_PX or more. Checked at the
    corners and the centre: an affine motion's displacement has a convex length, largest at
    a corner, and a camera's homography between two frames is close to affine."""
    H, W = frame_shape
    points = ((0.0, 0.0), (W - 1.0, 0.0), (0.0, H - 1.0), (W - 1.0, H - 1.0),
              (0.5 * (W - 1), 0.5 * (H - 1)))
    return all(_distance(h, x, y, x, y) < STILL_PX for x, y in points)


def _distance(h: Sequence[Sequence[float]], x: float, y: float, u: float, v: float) -> float:
    """How far homography `h` puts point (x, y) from point (u, v)."""
    w = h[2][0] * x + h[2][1] * y + h[2][2]
    return math.hypot((h[0][0] * x + h[0][1] * y + h[0][2]) / w - u,
                      (h[1][0] * x + h[1][1] * y + h[1][2]) / w - v)


def _median(values: Sequence[float]) -> float:
    """The median of a few values (plain floats: numpy's calls cost more than the work)."""
    ordered = sorted(values)
    n = len(ordered)
    return float(ordered[n // 2]) if n % 2 else 0.5 * float(ordered[n // 2 - 1] + ordered[n // 2])


def _model(src: F64, dst: F64, frame_shape: tuple[int, int]) -> CameraMotion:
    """The camera model of point motions src -> dst (full resolution, N x 2): their median
    translation where it explains them to within TRANSLATION_FIT_PX, else a homography
    (USAC: RANSAC with local optimisation and a final least-squares fit on the inliers).
    The few points are worked on as plain floats, apart from the fit."""
    a, b = src.tolist(), dst.tolist()
    du = [q[0] - p[0] for p, q in zip(a, b, strict=True)]
    dv = [q[1] - p[1] for p, q in zip(a, b, strict=True)]
    shift = (_median(du), _median(dv))
    off = [math.hypot(u - shift[0], v - shift[1]) for u, v in zip(du, dv, strict=True)]
    spread = _median(off)
    shifted = sum(d > OUTLIER_PX for d in off) / len(off)
    if spread <= TRANSLATION_FIT_PX:
        return translation(shift, spread, frame_shape, shifted)
    h, inliers = cv2.findHomography(src, dst, cv2.USAC_FAST, HOMOGRAPHY_FIT_PX)
    if h is None or inliers is None or int(inliers.sum()) < MIN_TRACKS:
        return translation(shift, spread, frame_shape, shifted)
    hl = h.tolist()
    if _still(hl, frame_shape):  # tracks scattered about no motion at all
        return CameraMotion("static", STILL, frame_shape, spread, shifted)
    dist = [_distance(hl, p[0], p[1], q[0], q[1]) for p, q in zip(a, b, strict=True)]
    kept = [d for d, k in zip(dist, inliers.ravel().tolist(), strict=True) if k]
    return CameraMotion("homography", h, frame_shape, _median(kept),
                        sum(d > OUTLIER_PX for d in dist) / len(dist))


def fit_flow(flow: NDArray[np.float32]) -> CameraMotion:
    """The camera's motion as a dense flow field shows it (the conventional mode, which has
    the whole field): the model of a grid of its vectors, as `track` fits the grid's tracks."""
    H, W = flow.shape[:2]
    gy = np.linspace(0, H - 1, FIT_GRID[0]).round().astype(np.intp)
    gx = np.linspace(0, W - 1, FIT_GRID[1]).round().astype(np.intp)
    yy, xx = np.meshgrid(gy, gx, indexing="ij")
    src = np.stack([xx.ravel(), yy.ravel()], 1).astype(np.float64)
    return _model(src, src + flow[yy.ravel(), xx.ravel()].astype(np.float64), (H, W))


@dataclass(frozen=True)
class ChangeStats:
    """What a histogram of the signed change cur - reference tells (see the module doc)."""

    changed_share: float  # share of pixels changed by more than CHANGED_LEVEL about the median
    offset: float  # median change (grey levels): the global brightness offset
    noise_s: float  # scale s of the noise difference d ~ N(0, s^2) about the offset

    @classmethod
    def of(cls, ref: NDArray, cur: NDArray) -> ChangeStats:
        """The statistics of cur - ref (two images of one shape, grey levels 0..255; other
        types than 8-bit are truncated to whole levels)."""
        d = cur.astype(np.int16)
        d -= ref.astype(np.int16)
        d += 255
        return cls.from_hist(np.bincount(d.ravel(), minlength=511))

    @classmethod
    def from_hist(cls, hist: NDArray[np.integer]) -> ChangeStats:
        """`hist[d + 255]`: the count of pixels whose change is d (-255..255)."""
        cum = hist.cumsum().tolist()  # plain floats: a few lookups, no numpy calls
        total = float(cum[-1])
        if total <= 0:
            return cls(0.0, 0.0, 0.0)

        def upto(i: int) -> float:  # count of bins 0..i
            return float(cum[min(i, 510)]) if i >= 0 else 0.0

        half = 0.5 * total
        m = bisect.bisect_left(cum, half)
        offset = (m - 0.5 + (half - upto(m - 1)) / max(upto(m) - upto(m - 1), 1.0)) - 255.0
        c = int(round(offset)) + 255
        k = CHANGED_LEVEL
        changed = total - (upto(c + k) - upto(c - k - 1))
        # the NOISE_QUANTILE quantile of |d - offset| about the integer centre c: the least r
        # with NOISE_QUANTILE of the pixels within r of it, interpolated inside the ring at r
        # (r = 0 holds [0, 0.5), ring r >= 1 holds [r - 0.5, r + 0.5))
        want = NOISE_QUANTILE * total
        inside, r = upto(c) - upto(c - 1), 0
        while inside < want and r < 255:
            r += 1
            inside = upto(c + r) - upto(c - r - 1)
        before = upto(c + r - 1) - upto(c - r) if r > 0 else 0.0
        lo, width = (0.0, 0.5) if r == 0 else (r - 0.5, 1.0)
        q = lo + width * (want - before) / max(inside - before, 1.0)
        return cls(changed / total, offset, q / _Q_PER_S)
