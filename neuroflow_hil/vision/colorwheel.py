"""The Middlebury flow colour coding (Baker et al., "A Database and Evaluation Methodology for
Optical Flow", IJCV 2011): hue = direction on a 55-colour wheel, saturation = speed."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# Number of wheel steps between the primary/secondary colours, as in the reference code.
RY, YG, GC, CB, BM, MR = 15, 6, 4, 11, 13, 6


def make_colorwheel() -> NDArray[np.float64]:
    """The 55 x 3 RGB wheel (0..255)."""
    n = RY + YG + GC + CB + BM + MR
    wheel = np.zeros((n, 3))
    col = 0
    for count, ramp_ch, fixed_ch, rising in (
        (RY, 1, 0, True), (YG, 0, 1, False), (GC, 2, 1, True),
        (CB, 1, 2, False), (BM, 0, 2, True), (MR, 2, 0, False),
    ):
        ramp = np.floor(255 * np.arange(count) / count)
        wheel[col : col + count, fixed_ch] = 255
        wheel[col : col + count, ramp_ch] = ramp if rising else 255 - ramp
        col += count
    return wheel


_WHEEL = make_colorwheel()


def flow_to_color(flow: NDArray, max_flow: float | None = None, bgr: bool = True) -> NDArray[np.uint8]:
    """Colour-code an H x W x 2 flow field; speeds are normalised by `max_flow` (default: the
    largest speed in the field). Pixels at rest are white."""
    u, v = flow[..., 0].astype(np.float64), flow[..., 1].astype(np.float64)
    rad = np.hypot(u, v)
    scale = max_flow if max_flow is not None else float(rad.max())
    if scale > 0:
        u, v, rad = u / scale, v / scale, rad / scale
    n = _WHEEL.shape[0]
    a = np.arctan2(-v, -u) / np.pi
    fk = (a + 1) / 2 * (n - 1)
    k0 = np.floor(fk).astype(np.int64)
    k1 = (k0 + 1) % n
    f = (fk - k0)[..., None]
    col = (1 - f) * _WHEEL[k0] / 255 + f * _WHEEL[k1] / 255
    r = np.minimum(rad, 1.0)[..., None]
    col = 1 - r * (1 - col)
    col = np.where(rad[..., None] <= 1.0, col, col * 0.75)
    img = np.floor(255 * col).astype(np.uint8)
    return img[..., ::-1].copy() if bgr else img
