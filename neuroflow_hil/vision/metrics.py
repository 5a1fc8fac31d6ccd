"""Scores: endpoint error, SSIM, pixel accuracy, box IoU, and ROI recall."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.frames import Box


def epe(flow: NDArray, gt: NDArray, where: NDArray[np.bool_] | None = None) -> float | None:
    """Mean endpoint error |flow - gt| (px) over `where` (all pixels if None)."""
    err = np.hypot(flow[..., 0] - gt[..., 0], flow[..., 1] - gt[..., 1])
    if where is not None:
        if not where.any():
            return None
        err = err[where]
    return float(err.mean())


def ssim(a: NDArray, b: NDArray, data_range: float = 255.0) -> float:
    """Mean structural similarity (Wang et al. 2004; Gaussian window, sigma 1.5)."""
    x, y = a.astype(np.float32), b.astype(np.float32)
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2

    def blur(z: NDArray) -> NDArray:
        return cv2.GaussianBlur(z, (11, 11), 1.5)

    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return float(s.mean())


def pixel_accuracy(pred: NDArray[np.bool_], gt: NDArray[np.bool_]) -> float:
    """Fraction of pixels where the predicted mask agrees with the ground truth."""
    return float(np.mean(pred.astype(bool) == gt.astype(bool)))


def box_iou(a: Box, b: Box) -> float:
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = max(0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0, min(ay + ah, by + bh) - max(ay, by))
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return inter / union if union > 0 else 0.0


def boxes_iou(pred: Sequence[Box], gt: Sequence[Box]) -> float | None:
    """Greedy one-to-one matching by IoU, summed and divided by max(#pred, #gt): a missed
    object and a spurious box both cost. None when there is no ground-truth box."""
    if not gt:
        return None
    if not pred:
        return 0.0
    pairs = sorted(((box_iou(p, g), i, j) for i, p in enumerate(pred) for j, g in enumerate(gt)),
                   reverse=True)
    used_p, used_g, total = set(), set(), 0.0
    for v, i, j in pairs:
        if v <= 0 or i in used_p or j in used_g:
            continue
        used_p.add(i)
        used_g.add(j)
        total += v
    return total / max(len(pred), len(gt))


def roi_recall(mask: NDArray[np.bool_], rois: Sequence[Roi]) -> float | None:
    """Fraction of the true moving pixels that lie inside the ROIs (None if nothing moves)."""
    n = int(np.count_nonzero(mask))
    if n == 0:
        return None
    inside = 0
    for r in rois:
        ys, xs = r.slices()
        inside += int(np.count_nonzero(mask[ys, xs]))
    return inside / n
