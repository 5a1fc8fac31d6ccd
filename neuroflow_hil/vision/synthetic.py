"""Synthetic scenes with exact ground truth for the paper's four scenario kinds.

Each scene is a textured static background with rigid textured sprites moving by whole pixels
per frame (so the true flow is exact), plus the nuisances the temporal cues must reject: a slow
global lighting drift (gain and offset), Gaussian sensor noise and a small sub-pixel sway of the
whole background (camera shake). Everything is drawn from one seed, so a scene replays exactly.

| kind       | size (H x W) | moving object                                        |
|------------|--------------|------------------------------------------------------|
| vehicle    | 800 x 800    | pedestrian ~200 x 70 px running across, 10-20 px/frame |
| uav        | 160 x 160    | small drone ~12 px, fast, changing direction          |
| pingpong   | 480 x 640    | ball r = 9 px on a bouncing parabola, 12-21 px/frame    |
| grasp      | 480 x 640    | robot arm + gripper carrying a box, 6-10 px/frame       |
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.frames import Box, Frame, GroundTruth

KINDS = ("vehicle", "uav", "pingpong", "grasp")
MAX_OBJECTS = 3
#: Sensor noise: this many banks of noise frames per scene, each this many px larger than the
#: frame each way (a frame's noise is a window of one of them).
NOISE_BANKS = 4
NOISE_MARGIN = 64
F32 = NDArray[np.float32]


@dataclass(frozen=True)
class Nuisance:
    """Scene nuisances. Drift is per frame; `sway_px` is the background shake amplitude."""

    noise_sigma: float = 2.0  # grey levels, per pixel and frame
    gain_drift: float = 0.002  # relative brightness change per frame
    offset_drift: float = 0.15  # grey levels per frame
    sway_px: float = 0.3  # peak sub-pixel background displacement


@dataclass
class Sprite:
    texture: F32  # h x w grey levels
    alpha: NDArray[np.bool_]  # h x w, where the sprite is opaque
    path: NDArray[np.int64]  # frames x 2 top-left (x, y) per frame


def _smooth_noise(rng: np.random.Generator, h: int, w: int, scales: tuple[float, ...]) -> F32:
    """Band-limited texture: a sum of blurred white noise at a few scales, unit-ish variance."""
    out = np.zeros((h, w), np.float32)
    for s in scales:
        n = rng.standard_normal((h, w)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), s)
        out += n / (n.std() + 1e-6)
    return out / len(scales) ** 0.5


def _ellipse(mask: NDArray[np.uint8], c: tuple[int, int], axes: tuple[int, int]) -> None:
    cv2.ellipse(mask, c, axes, 0, 0, 360, 1, -1)


def _bounce_path(
    rng: np.random.Generator,
    n: int,
    start: tuple[float, float],
    speed: tuple[float, float],
    bounds: tuple[int, int, int, int],
    turn: float = 0.0,
) -> NDArray[np.int64]:
    """Whole-pixel positions moving at a random speed in `speed`, reflecting off `bounds`."""
    x0, y0, x1, y1 = bounds
    pos = np.array(start, float)
    ang = rng.uniform(-0.4, 0.4)
    out = np.empty((n, 2), np.int64)
    for t in range(n):
        out[t] = np.round(pos)
        v = rng.uniform(*speed)
        ang += turn * rng.standard_normal()
        nxt = pos + v * np.array([np.cos(ang), np.sin(ang)])
        if not x0 <= nxt[0] <= x1:
            ang = np.pi - ang
        if not y0 <= nxt[1] <= y1:
            ang = -ang
        pos = np.clip(pos + v * np.array([np.cos(ang), np.sin(ang)]), [x0, y0], [x1, y1])
    return out


class SyntheticScene:
    """A deterministic scene: `frames()` yields `Frame`s with flow, mask and boxes."""

    def __init__(
        self,
        kind: str = "vehicle",
        seed: int = 0,
        n_frames: int = 60,
        nuisance: Nuisance | None = None,
        objects: int = 1,
    ) -> None:
        if kind not in KINDS:
            raise ConfigError(f"unknown synthetic scene {kind!r}; known: {', '.join(KINDS)}")
        if n_frames < 1:
            raise ConfigError("a synthetic scene needs at least one frame")
        self.kind = kind
        self.seed = seed
        self.n_frames = n_frames
        self.nuisance = nuisance or Nuisance()
        self._rng = np.random.default_rng(np.random.SeedSequence([seed, KINDS.index(kind)]))
        build = getattr(self, f"_build_{kind}")
        self.background, sprites = build()
        self.height, self.width = self.background.shape
        if not 0 <= int(objects) <= MAX_OBJECTS:
            raise ConfigError(f"a synthetic scene holds 0..{MAX_OBJECTS} moving objects")
        self.sprites: list[Sprite] = [self._copy(sprites[0], k) for k in range(int(objects))]

    # ----- scenes -------------------------------------------------------------------------
    def _build_vehicle(self) -> tuple[F32, list[Sprite]]:
        rng, H, W = self._rng, 800, 800
        yy = np.arange(H, dtype=np.float32)[:, None]
        bg = np.where(yy < 300, 150 + 40 * (1 - yy / 300), 95.0).astype(np.float32)  # sky / road
        bg = np.broadcast_to(bg, (H, W)).copy()
        bg += 14 * _smooth_noise(rng, H, W, (1.5, 4.0, 12.0))
        for x in range(20, W, 160):  # lane markings
            bg[560:575, x : x + 80] = 200
        for k in range(5):  # parked blocks (buildings, cars) for structure
            x, w = int(rng.integers(0, W - 120)), int(rng.integers(60, 160))
            y, h = int(rng.integers(120, 260)), int(rng.integers(60, 180))
            bg[y : y + h, x : x + w] = 60 + 10 * k + 10 * _smooth_noise(rng, h, w, (2.0,))[: H - y, : W - x]
        # The pedestrian: head, torso, legs, arms; about 200 x 70 px.
        h, w = 200, 70
        m = np.zeros((h, w), np.uint8)
        _ellipse(m, (35, 18), (14, 17))
        cv2.rectangle(m, (12, 36), (58, 115), 1, -1)
        cv2.rectangle(m, (14, 110), (32, 199), 1, -1)
        cv2.rectangle(m, (38, 110), (56, 199), 1, -1)
        cv2.rectangle(m, (0, 45), (12, 100), 1, -1)
        cv2.rectangle(m, (58, 45), (69, 100), 1, -1)
        tex = np.full((h, w), 200.0, np.float32)
        tex[36:115] = 40.0  # dark jacket
        tex[110:] = 150.0
        tex += 18 * _smooth_noise(rng, h, w, (1.0, 3.0))
        n = self.n_frames
        path = np.empty((n, 2), np.int64)
        x, vx = 30.0, 1.0
        for t in range(n):
            path[t] = (round(x), 420 + round(3 * np.sin(t * 0.9)))
            step = rng.uniform(10, 20)
            if not 0 <= x + vx * step <= W - w:
                vx = -vx
            x += vx * step
        return bg, [Sprite(tex, m.astype(bool), path)]

    def _build_uav(self) -> tuple[F32, list[Sprite]]:
        rng, H, W = self._rng, 160, 160
        yy = np.arange(H, dtype=np.float32)[:, None]
        bg = np.broadcast_to(170 - 50 * yy / H, (H, W)).astype(np.float32).copy()
        bg += 12 * _smooth_noise(rng, H, W, (2.0, 6.0))
        m = np.zeros((12, 12), np.uint8)
        cv2.rectangle(m, (4, 0), (7, 11), 1, -1)
        cv2.rectangle(m, (0, 4), (11, 7), 1, -1)
        _ellipse(m, (6, 6), (3, 3))
        tex = 30 + 8 * _smooth_noise(rng, 12, 12, (1.0,))
        path = _bounce_path(rng, self.n_frames, (20, 70), (6, 10), (0, 0, W - 12, H - 12), 0.3)
        return bg, [Sprite(tex, m.astype(bool), path)]

    def _build_pingpong(self) -> tuple[F32, list[Sprite]]:
        rng, H, W = self._rng, 480, 640
        bg = np.full((H, W), 70.0, np.float32)
        bg[:200] = 120
        bg += 10 * _smooth_noise(rng, H, W, (1.5, 5.0))
        bg[330:336] = 220  # table edge
        bg[200:480, 317:323] = 200  # net post / centre line
        r = 9
        m = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
        cv2.circle(m, (r, r), r, 1, -1)
        tex = 235 + 6 * _smooth_noise(rng, 2 * r + 1, 2 * r + 1, (1.0,))
        n, path = self.n_frames, np.empty((self.n_frames, 2), np.int64)
        x, y, vx, vy = 30.0, 150.0, 12.0, 0.0
        for t in range(n):
            path[t] = (round(x), round(y))
            vy += 1.0
            x, y = x + vx, y + vy
            if y > 310:
                y, vy = 310.0, -abs(vy) * 0.92
            if not 0 <= x <= W - 2 * r - 1:
                vx = -vx
                x = float(np.clip(x, 0, W - 2 * r - 1))
        return bg, [Sprite(tex, m.astype(bool), path)]

    def _build_grasp(self) -> tuple[F32, list[Sprite]]:
        rng, H, W = self._rng, 480, 640
        bg = np.full((H, W), 110.0, np.float32)
        bg[360:] = 80  # bench top
        bg += 12 * _smooth_noise(rng, H, W, (1.5, 4.0, 10.0))
        # Arm link from above the frame, wrist, two fingers and the grasped box.
        h, w = 420, 110
        m = np.zeros((h, w), np.uint8)
        tex = np.zeros((h, w), np.float32)
        cv2.rectangle(m, (38, 0), (72, 300), 1, -1)
        tex[:300] = 185
        cv2.rectangle(m, (20, 300), (90, 325), 1, -1)
        tex[300:326] = 60
        cv2.rectangle(m, (15, 326), (28, 360), 1, -1)
        cv2.rectangle(m, (82, 326), (95, 360), 1, -1)
        tex[326:361] = 50
        cv2.rectangle(m, (28, 330), (82, 400), 1, -1)
        tex[330:401, 28:83] = 210  # the box
        tex += 10 * _smooth_noise(rng, h, w, (1.0, 3.0))
        # The arm sweeps the box to and fro at 6-10 px/frame, lifting it a little on the way.
        n, path = self.n_frames, np.empty((self.n_frames, 2), np.int64)
        x, vx = 80.0, 1.0
        for t in range(n):
            path[t] = (round(x), round(-230 + 30 * np.sin(0.15 * t)))
            step = rng.uniform(6, 10)
            if not 20 <= x + vx * step <= W - w - 20:
                vx = -vx
            x += vx * step
        return bg, [Sprite(tex, m.astype(bool), path)]

    def _copy(self, sp: Sprite, k: int) -> Sprite:
        """Object k: the scene's own for k = 0; further ones run the mirrored path, shifted
        up or down by a third of the frame (so ROIs of several objects can be shown)."""
        if k == 0:
            return sp
        h, w = sp.alpha.shape
        path = sp.path.copy()
        path[:, 0] = self.width - w - path[:, 0]
        shift = (-1) ** k * ((k + 1) // 2) * self.height // 3
        path[:, 1] = np.clip(path[:, 1] + shift, -h // 2, self.height - h // 2)
        return Sprite(sp.texture, sp.alpha, path)

    # ----- rendering ----------------------------------------------------------------------
    # A frame is rendered in 8 bits with OpenCV calls, so a scene stands in for a camera in
    # the live loop's capture thread (about 1 ms at 800 x 800): the background is kept in
    # 8 bits, the sensor noise comes from banks drawn once per scene (a frame takes a window
    # of one at an offset of its own), and the flow truth is built only when asked for.
    def _sway(self, t: int) -> tuple[float, float]:
        a = self.nuisance.sway_px
        return a * np.sin(0.7 * t + 0.3), a * np.cos(0.45 * t)

    def _place(self, sprite: Sprite, t: int) -> tuple[slice, slice, slice, slice] | None:
        """Frame and sprite slices of the visible part of `sprite` at frame t (None if hidden)."""
        x, y = (int(v) for v in sprite.path[min(t, len(sprite.path) - 1)])
        h, w = sprite.alpha.shape
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, self.width), min(y + h, self.height)
        if x0 >= x1 or y0 >= y1:
            return None
        return slice(y0, y1), slice(x0, x1), slice(y0 - y, y1 - y), slice(x0 - x, x1 - x)

    @cached_property
    def _background8(self) -> NDArray[np.uint8]:
        return np.clip(self.background + 0.5, 0, 255).astype(np.uint8)

    @cached_property
    def _textures8(self) -> list[NDArray[np.uint8]]:
        return [np.clip(sp.texture + 0.5, 0, 255).astype(np.uint8) for sp in self.sprites]

    @cached_property
    def _noise_banks(self) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]:
        """NOISE_BANKS frames of N(0, sigma) noise, NOISE_MARGIN px larger each way, rounded
        and split into their positive and negative parts (8-bit saturating adds)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 7919]))
        H, W = self.height + NOISE_MARGIN, self.width + NOISE_MARGIN
        banks = []
        for _ in range(NOISE_BANKS):
            n = np.rint(self.nuisance.noise_sigma * rng.standard_normal((H, W), np.float32))
            n = np.clip(n, -255, 255)
            banks.append((np.maximum(n, 0).astype(np.uint8), np.maximum(-n, 0).astype(np.uint8)))
        return banks

    def _noise(self, t: int) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """Frame t's noise: a window of one bank at an offset drawn for t."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 7919, t]))
        k = int(rng.integers(NOISE_BANKS))
        oy, ox = (int(v) for v in rng.integers(0, NOISE_MARGIN + 1, 2))
        pos, neg = self._noise_banks[k]
        window = (slice(oy, oy + self.height), slice(ox, ox + self.width))
        return pos[window], neg[window]

    def render(self, t: int) -> Frame:
        nz = self.nuisance
        H, W = self.height, self.width
        sx, sy = self._sway(t)
        shift = np.float32([[1, 0, sx], [0, 1, sy]])
        img = cv2.warpAffine(self._background8, shift, (W, H), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REFLECT)
        nx, ny = self._sway(t + 1)
        mask = np.zeros((H, W), bool)
        boxes: list[Box] = []
        moves: list[tuple[slice, slice, NDArray[np.bool_], NDArray[np.int64]]] = []
        for sp, tex in zip(self.sprites, self._textures8, strict=True):
            where = self._place(sp, t)
            if where is None:
                continue
            fy, fx, sy_, sx_ = where
            a = sp.alpha[sy_, sx_]
            img[fy, fx][a] = tex[sy_, sx_][a]
            mask[fy, fx] |= a
            d = sp.path[min(t + 1, len(sp.path) - 1)] - sp.path[min(t, len(sp.path) - 1)]
            moves.append((fy, fx, a, d))
            ys, xs = np.nonzero(a)
            boxes.append((fx.start + int(xs.min()), fy.start + int(ys.min()),
                          int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)))
        # lighting drift: gain and offset, rounded to the nearest grey level (saturating)
        cv2.convertScaleAbs(img, dst=img, alpha=1.0 + nz.gain_drift * t,
                            beta=nz.offset_drift * t)
        if nz.noise_sigma > 0:
            pos, neg = self._noise(t)
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
        gt = SyntheticTruth(flow=None, flow_valid=None, mask=mask, boxes=boxes)
        gt.flow_maker = _FlowTruth((H, W), (nx - sx, ny - sy), moves)
        return Frame(index=t, image=img, color=None, gt=gt, time_s=t / 30.0)

    def frames(self) -> Iterator[Frame]:
        for t in range(self.n_frames):
            yield self.render(t)


class _FlowTruth:
    """Frame t's true flow, built when first asked for: the background's sway everywhere and
    each sprite's whole-pixel step on its pixels."""

    def __init__(self, shape: tuple[int, int], background: tuple[float, float],
                 moves: list[tuple[slice, slice, NDArray[np.bool_], NDArray[np.int64]]]) -> None:
        self.shape, self.background, self.moves = shape, background, moves

    def __call__(self) -> F32:
        flow = np.empty((*self.shape, 2), np.float32)
        flow[..., 0], flow[..., 1] = self.background
        for fy, fx, a, d in self.moves:
            flow[fy, fx][a] = d.astype(np.float32)
        return flow


class SyntheticTruth(GroundTruth):
    """A synthetic frame's ground truth whose flow field (5 MB on 800 x 800) is built on first
    access: the live loop renders frames it may never score."""

    flow_maker: _FlowTruth | None = None

    @property  # type: ignore[override]
    def flow(self) -> F32 | None:
        if self._flow is None and self.flow_maker is not None:
            self._flow = self.flow_maker()
        return self._flow

    @flow.setter
    def flow(self, value: F32 | None) -> None:
        self._flow = value
