"""Scores: endpoint error and KITTI Fl-all, SSIM, pixel accuracy, segmentation precision,
recall and F-measure, box IoU, and ROI recall and precision.

`valid` (a mask of the pixels evaluated, None = every pixel) is how ground truth that does not
cover the whole frame is honoured: CDnet's "outside the ROI" and "unknown" labels, KITTI's and
Middlebury's pixels of unknown flow. Every score is None where it is undefined (no pixel to
average over, no positive to divide by).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.frames import Box

#: The scores `Pipeline.scores` gives per frame (None where there is no ground truth for one).
FRAME_SCORES = ("epe_moving", "epe_all", "fl_all", "ssim", "pa", "pa_background",
                "seg_precision", "seg_recall", "f_measure", "iou", "iou_all_pixels", "recall",
                "roi_precision", "roi_moving_px", "roi_covered_px")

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


#: KITTI 2015's outlier rule: an endpoint error above 3 px and above 5% of the true motion.
FL_ABS_PX = 3.0
FL_REL = 0.05


def fl_all(flow: NDArray, gt: NDArray, valid: NDArray[np.bool_] | None = None) -> float | None:
    """KITTI Fl-all: the share of the valid pixels whose endpoint error exceeds both 3 px
    and 5% of the true flow's magnitude."""
    err = np.hypot(flow[..., 0] - gt[..., 0], flow[..., 1] - gt[..., 1])
    mag = np.hypot(gt[..., 0], gt[..., 1])
    bad = (err > FL_ABS_PX) & (err > FL_REL * mag)
    if valid is not None:
        if not valid.any():
            return None
        bad = bad[valid]
    return float(bad.mean())


def pixel_accuracy(pred: NDArray[np.bool_], gt: NDArray[np.bool_],
                   valid: NDArray[np.bool_] | None = None) -> float | None:
    """Fraction of the evaluated pixels where the predicted mask agrees with the ground truth."""
    agree = pred.astype(bool) == gt.astype(bool)
    if valid is not None:
        if not valid.any():
            return None
        agree = agree[valid]
    return float(agree.mean())


def pa_background(gt: NDArray[np.bool_], valid: NDArray[np.bool_] | None = None) -> float | None:
    """The pixel accuracy of the mask that says nothing moves, on the same pixels: the PA a
    segmentation has to beat, since where little moves PA is high for no work at all."""
    return pixel_accuracy(np.zeros(gt.shape, bool), gt, valid)


@dataclass(frozen=True)
class Confusion:
    """Pixel counts of a predicted mask against the truth over the evaluated pixels, with
    CDnet's precision, recall and F-measure."""

    tp: int
    fp: int
    fn: int
    tn: int

    @classmethod
    def of(cls, pred: NDArray[np.bool_], gt: NDArray[np.bool_],
           valid: NDArray[np.bool_] | None = None) -> Confusion:
        p, t = pred.astype(bool), gt.astype(bool)
        if valid is not None:
            p, t = p[valid], t[valid]
        tp = int(np.count_nonzero(p & t))
        fp = int(np.count_nonzero(p)) - tp
        fn = int(np.count_nonzero(t)) - tp
        return cls(tp, fp, fn, int(p.size) - tp - fp - fn)

    @classmethod
    def total(cls, parts: Sequence[Confusion | None]) -> Confusion | None:
        """The counts of a whole sequence (CDnet scores a video from these, not as a mean of
        per-frame scores); None without any frame."""
        got = [c for c in parts if c is not None]
        if not got:
            return None
        return cls(sum(c.tp for c in got), sum(c.fp for c in got), sum(c.fn for c in got),
                   sum(c.tn for c in got))

    @property
    def precision(self) -> float | None:
        """TP / (TP + FP); None when nothing is predicted."""
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else None

    @property
    def recall(self) -> float | None:
        """TP / (TP + FN); None when nothing truly moves."""
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else None

    @property
    def f_measure(self) -> float | None:
        """2PR / (P + R), written 2TP / (2TP + FP + FN): the same where P and R exist, and 0
        (not undefined) when one side has positives and none agree, so a frame whose objects
        were all missed counts as a failure in a mean. None when neither side has any."""
        den = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / den if den else None


def seg_precision(pred: NDArray[np.bool_], gt: NDArray[np.bool_],
                  valid: NDArray[np.bool_] | None = None) -> float | None:
    return Confusion.of(pred, gt, valid).precision


def seg_recall(pred: NDArray[np.bool_], gt: NDArray[np.bool_],
               valid: NDArray[np.bool_] | None = None) -> float | None:
    return Confusion.of(pred, gt, valid).recall


def f_measure(pred: NDArray[np.bool_], gt: NDArray[np.bool_],
              valid: NDArray[np.bool_] | None = None) -> float | None:
    return Confusion.of(pred, gt, valid).f_measure


def box_iou(a: Box, b: Box, area: Callable[[int, int, int, int], int] | None = None) -> float:
    """IoU of two boxes (x, y, w, h); `area(x0, y0, x1, y1)` counts the pixels of a rectangle
    that are evaluated (all of them if None)."""
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    x0, y0 = max(ax, bx), max(ay, by)
    x1, y1 = min(ax + aw, bx + bw), min(ay + ah, by + bh)
    if area is None:
        inter = max(0, x1 - x0) * max(0, y1 - y0)
        union = aw * ah + bw * bh - inter
    else:
        inter = area(x0, y0, x1, y1) if x1 > x0 and y1 > y0 else 0
        union = area(ax, ay, ax + aw, ay + ah) + area(bx, by, bx + bw, by + bh) - inter
    return inter / union if union > 0 else 0.0


def evaluated_area(valid: NDArray[np.bool_]) -> Callable[[int, int, int, int], int]:
    """`area(x0, y0, x1, y1)`: the count of `valid` pixels in that rectangle (clipped to the
    frame), from one integral image."""
    H, W = valid.shape
    table = cv2.integral(valid.astype(np.uint8))

    def area(x0: int, y0: int, x1: int, y1: int) -> int:
        x0, x1 = min(max(x0, 0), W), min(max(x1, 0), W)
        y0, y1 = min(max(y0, 0), H), min(max(y1, 0), H)
        return int(table[y1, x1] - table[y0, x1] - table[y1, x0] + table[y0, x0])

    return area


def boxes_iou(pred: Sequence[Box], gt: Sequence[Box],
              valid: NDArray[np.bool_] | None = None) -> float | None:
    """Greedy one-to-one matching by IoU, summed and divided by max(#pred, #gt): a missed
    object and a spurious box both cost. With `valid`, the IoUs count only the evaluated
    pixels, as every other score does (CDnet's unknown band round each object, 170, and the
    pixels outside its ROI, 85): a box edge inside the band is neither right nor wrong. None
    when there is no ground-truth box."""
    if not gt:
        return None
    if not pred:
        return 0.0
    area = None if valid is None or valid.all() else evaluated_area(valid)
    pairs = sorted(((box_iou(p, g, area), i, j) for i, p in enumerate(pred)
                    for j, g in enumerate(gt)), reverse=True)
    used_p, used_g, total = set(), set(), 0.0
    for v, i, j in pairs:
        if v <= 0 or i in used_p or j in used_g:
            continue
        used_p.add(i)
        used_g.add(j)
        total += v
    return total / max(len(pred), len(gt))


def roi_cover(shape: tuple[int, ...], rois: Sequence[Roi]) -> NDArray[np.bool_]:
    """The pixels inside any ROI (overlapping ROIs count once)."""
    cover = np.zeros(shape[:2], bool)
    for r in rois:
        cover[r.slices()] = True
    return cover


def roi_scores(mask: NDArray[np.bool_], rois: Sequence[Roi],
               valid: NDArray[np.bool_] | None = None) -> dict[str, float | None]:
    """A frame's ROI scores over the evaluated pixels (`valid`, all if None): `recall`, the
    share of the true moving pixels inside the ROIs (None if nothing moves); `roi_precision`,
    the share of the ROI pixels that truly move (None without any); and the counts behind
    the recall, `roi_moving_px` and `roi_covered_px` (a sequence's sums give its recall over
    pixels, as CDnet counts)."""
    cover = roi_cover(mask.shape, rois)
    if valid is not None:
        mask, cover = mask & valid, cover & valid
    moving = int(np.count_nonzero(mask))
    covered = int(np.count_nonzero(mask & cover)) if moving else 0
    inside = int(np.count_nonzero(cover))
    return {"recall": covered / moving if moving else None,
            "roi_precision": covered / inside if inside else None,
            "roi_moving_px": float(moving), "roi_covered_px": float(covered)}


def roi_recall(mask: NDArray[np.bool_], rois: Sequence[Roi],
               valid: NDArray[np.bool_] | None = None) -> float | None:
    """`roi_scores`' recall."""
    return roi_scores(mask, rois, valid)["recall"]


def roi_precision(mask: NDArray[np.bool_], rois: Sequence[Roi],
                  valid: NDArray[np.bool_] | None = None) -> float | None:
    """`roi_scores`' precision."""
    return roi_scores(mask, rois, valid)["roi_precision"]
