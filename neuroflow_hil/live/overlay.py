"""The annotated frame of the live loop: flow inside the ROIs, masks, boxes, the array state as
an inset, a flow colour-wheel legend and the fps / latency line."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

# (x, y, w, h) in pixels
Rect = tuple[int, int, int, int]
FlowColoriser = Callable[[NDArray[np.float32]], NDArray[np.uint8]]

ROI_COLOUR = (0, 255, 0)
BOX_COLOUR = (0, 255, 255)
MASK_COLOUR = (255, 0, 255)
TEXT_COLOUR = (255, 255, 255)
# Light enough that the flow colours inside a segmented object stay readable.
MASK_ALPHA = 0.3


@dataclass
class OverlayInputs:
    """Everything one annotated frame shows; all optional except the frame itself."""

    frame: NDArray[np.uint8]
    rois: Sequence[Rect] = ()
    array_state: NDArray[np.generic] | None = None  # rows x cols, uint8 temporal image
    flow: NDArray[np.float32] | None = None  # H x W x 2, zero outside the ROIs
    mask: NDArray[np.bool_] | None = None  # H x W segmentation
    boxes: Sequence[Rect] = ()
    lines: Sequence[str] = ()  # text lines, top left


def _to_bgr(frame: NDArray[np.uint8], out: NDArray[np.uint8] | None = None
            ) -> NDArray[np.uint8]:
    """The frame as BGR, into `out` when it has the frame's size (a buffer drawn on again)."""
    h, w = frame.shape[:2]
    if out is None or out.shape != (h, w, 3) or out.dtype != np.uint8:
        out = np.empty((h, w, 3), np.uint8)
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR, dst=out)
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR, dst=out)
    np.copyto(out, frame)
    return out


def _clip_rect(rect: Rect, shape: tuple[int, ...]) -> Rect | None:
    x, y, w, h = (int(v) for v in rect)
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + w, shape[1]), min(y + h, shape[0])
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1 - x0, y1 - y0


@lru_cache(maxsize=8)
def colour_wheel(diameter: int, coloriser: FlowColoriser) -> NDArray[np.uint8]:
    """The legend: the colour of every flow direction and speed, as a disc on black.

    The rim is the speed the coloriser saturates at: its `max_flow` attribute if it has one.
    """
    r = diameter / 2.0
    yy, xx = np.mgrid[0:diameter, 0:diameter].astype(np.float32)
    u, v = (xx - r + 0.5) / r, (yy - r + 0.5) / r
    rim = float(getattr(coloriser, "max_flow", 1.0))
    flow = (np.dstack([u, v]) * rim).astype(np.float32)
    wheel = coloriser(flow).copy()
    wheel[u * u + v * v > 1.0] = 0
    return wheel


def _scale(frame_shape: tuple[int, ...]) -> float:
    return max(min(frame_shape[0], frame_shape[1]) / 480.0, 0.4)


def draw_overlay(inputs: OverlayInputs, coloriser: FlowColoriser | None = None,
                 out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
    """A BGR image with every annotation drawn on `inputs.frame`: drawn into `out` when it is
    a buffer of the frame's size (the live loop's, reused frame after frame), else new."""
    out = _to_bgr(inputs.frame, out)
    h, w = out.shape[:2]
    s = _scale(out.shape)
    thick = max(1, round(2 * s))

    if inputs.flow is not None and coloriser is not None:
        for rect in inputs.rois:
            r = _clip_rect(rect, out.shape)
            if r is not None:
                _blend_flow(out, inputs.flow, r, coloriser, s)

    if inputs.mask is not None and inputs.mask.shape[:2] == (h, w):
        _blend_mask(out, inputs.mask, thick)

    for rect in inputs.rois:
        r = _clip_rect(rect, out.shape)
        if r is not None:
            x, y, rw, rh = r
            cv2.rectangle(out, (x, y), (x + rw - 1, y + rh - 1), ROI_COLOUR, thick)
    for rect in inputs.boxes:
        r = _clip_rect(rect, out.shape)
        if r is not None:
            # inset by the ROI line width, so a box that fills its ROI leaves the ROI visible
            x, y, rw, rh = r
            cv2.rectangle(out, (x + thick, y + thick), (x + rw - 1 - thick, y + rh - 1 - thick),
                          BOX_COLOUR, thick)

    inset = max(24, round(min(h, w) * 0.2))
    margin = max(4, round(6 * s))
    if inputs.array_state is not None and inset + 2 * margin < min(h, w):
        _draw_array_inset(out, np.asarray(inputs.array_state), inset, margin)
    if coloriser is not None and inset + 2 * margin < min(h, w):
        d = max(16, round(inset * 0.75))
        wheel = colour_wheel(d, coloriser)
        y0, x0 = h - d - margin, w - d - margin
        region = out[y0 : y0 + d, x0 : x0 + d]
        disc = wheel.any(axis=2)
        region[disc] = wheel[disc]
        _caption(out, "flow", x0, y0, s)

    _draw_text(out, inputs.lines, s)
    return out


# Flow is colour-coded on a grid this many pixels apart and enlarged: the colour code costs
# ~0.2 us per pixel, too much for whole ROIs at 60 fps, and the eye cannot tell the difference.
FLOW_COLOUR_STEP = 4
# Slower than this (px/frame) counts as still and keeps the camera picture.
STILL_PX = 0.5


def _blend_flow(
    out: NDArray[np.uint8], flow: NDArray[np.float32], r: Rect, coloriser: FlowColoriser, s: float
) -> None:
    x, y, rw, rh = r
    step = FLOW_COLOUR_STEP
    sub = np.ascontiguousarray(flow[y : y + rh : step, x : x + rw : step])
    if sub.size == 0:
        return
    moving = np.hypot(sub[..., 0], sub[..., 1]) > STILL_PX
    if not moving.any():
        return
    colours = cv2.resize(coloriser(sub), (rw, rh), interpolation=cv2.INTER_NEAREST)
    sel = cv2.resize(moving.astype(np.uint8), (rw, rh), interpolation=cv2.INTER_NEAREST) > 0
    region = out[y : y + rh, x : x + rw]
    mixed = cv2.addWeighted(region, 0.45, colours, 0.55, 0)
    np.copyto(region, mixed, where=sel[..., None])


def _blend_mask(out: NDArray[np.uint8], mask: NDArray[np.bool_], thick: int) -> None:
    m8 = mask.astype(np.uint8)
    x, y, bw, bh = cv2.boundingRect(m8)
    if bw == 0 or bh == 0:
        return
    region = out[y : y + bh, x : x + bw]
    sel = mask[y : y + bh, x : x + bw].astype(bool)
    tint = np.empty_like(region)
    tint[:] = MASK_COLOUR
    mixed = cv2.addWeighted(region, 1.0 - MASK_ALPHA, tint, MASK_ALPHA, 0)
    np.copyto(region, mixed, where=sel[..., None])
    contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, MASK_COLOUR, max(1, thick // 2))


def _draw_array_inset(out: NDArray[np.uint8], state: NDArray[np.generic], size: int, margin: int) -> None:
    rows, cols = state.shape[:2]
    img = np.clip(state.astype(np.float64), 0, 255).astype(np.uint8)
    coloured = cv2.applyColorMap(img, cv2.COLORMAP_INFERNO)
    cell = max(1, size // max(rows, cols))
    tile = cv2.resize(coloured, (cell * cols, cell * rows), interpolation=cv2.INTER_NEAREST)
    for i in range(1, rows):
        tile[i * cell, :] = 128
    for j in range(1, cols):
        tile[:, j * cell] = 128
    th, tw = tile.shape[:2]
    x0, y0 = out.shape[1] - tw - margin, margin
    cv2.rectangle(out, (x0 - 1, y0 - 1), (x0 + tw, y0 + th), (255, 255, 255), 1)
    out[y0 : y0 + th, x0 : x0 + tw] = tile
    _caption(out, "array", x0, y0 + th + max(12, th // 4), max(out.shape[0] / 480.0, 0.4))


def _caption(out: NDArray[np.uint8], text: str, x: int, y_base: int, s: float) -> None:
    """Small white-on-black label with its baseline at `y_base` (above a legend, below the
    inset)."""
    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.4 * s, max(1, round(s))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    y = y_base - base - 2 if y_base - th - base > 0 else th + 2
    cv2.rectangle(out, (x, y - th - 2), (x + tw + 4, y + base), (0, 0, 0), -1)
    cv2.putText(out, text, (x + 2, y), font, scale, TEXT_COLOUR, thick, cv2.LINE_AA)


def _draw_text(out: NDArray[np.uint8], lines: Sequence[str], s: float) -> None:
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = 0.5 * s
    thick = max(1, round(s))
    y = 0
    for line in lines:
        (tw, th), base = cv2.getTextSize(line, font, scale, thick)
        pad = max(2, round(3 * s))
        y_top = y
        y += th + base + 2 * pad
        cv2.rectangle(out, (0, y_top), (tw + 2 * pad, y), (0, 0, 0), -1)
        cv2.putText(out, line, (pad, y - base - pad), font, scale, TEXT_COLOUR, thick, cv2.LINE_AA)
