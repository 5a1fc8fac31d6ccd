"""The demo loop: a source through the chip and the ROI pipeline into an annotated video.

`run_demo` writes `demo.mp4` (left: the frame with ROIs, cue boxes, segmentation mask, tracked
boxes and the Eq. 4 temporal image inset; right: the flow in the Middlebury colour coding),
`frames.jsonl` (one line per frame, flushed as it goes, so a crash keeps what was done) and
`summary.json`. `annotate` draws one `FrameResult` and is reusable by other loops.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.colorwheel import flow_to_color
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.sources import open_source
from neuroflow_hil.vision.tasks import TASKS

ROI_BGR = (0, 200, 0)
CUE_BGR = (0, 220, 255)
BOX_BGR = (255, 120, 0)
MASK_BGR = np.array([0, 0, 255], np.float32)


def annotate(frame: Frame, res: FrameResult, max_flow: float = 20.0) -> NDArray[np.uint8]:
    """Frame with ROIs, cue boxes, mask, boxes and temporal inset | colour-coded flow."""
    left = frame.bgr()
    if res.mask is not None and res.mask.any():
        sel = res.mask
        left[sel] = (0.5 * left[sel] + 0.5 * MASK_BGR).astype(np.uint8)
    for r in res.rois:
        cv2.rectangle(left, (r.x0, r.y0), (r.x1 - 1, r.y1 - 1), ROI_BGR, 2)
    for r in res.task_rois:
        cv2.rectangle(left, (r.x0, r.y0), (r.x1 - 1, r.y1 - 1), CUE_BGR, 1)
    for x, y, w, h in res.boxes:
        cv2.rectangle(left, (x, y), (x + w - 1, y + h - 1), BOX_BGR, 2)
    H, W = left.shape[:2]
    if res.chip is not None:
        side = max(min(H, W) // 5, 8)
        temporal = cv2.resize(res.chip.temporal, (side, side), interpolation=cv2.INTER_NEAREST)
        left[:side, W - side :] = cv2.applyColorMap(temporal, cv2.COLORMAP_INFERNO)
    flow = res.flow if res.flow is not None else np.zeros((H, W, 2), np.float32)
    right = flow_to_color(flow, max_flow=max_flow)
    scale = max(H / 480.0, 0.4)
    text = f"#{res.index} {res.mode} ROI {100 * res.roi_fraction:.1f}%"
    if res.primed:
        text += f"  cue {res.cue_ms:.2f} ms  flow {res.inference_ms:.1f} ms"
    cv2.putText(left, text, (8, int(24 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale,
                (255, 255, 255), max(int(2 * scale), 1), cv2.LINE_AA)
    return np.hstack([left, right])


def _frame_record(res: FrameResult) -> dict[str, Any]:
    return {
        "index": res.index,
        "rois": [[r.x0, r.y0, r.x1, r.y1] for r in res.rois],
        "roi_fraction": res.roi_fraction,
        "boxes": [list(b) for b in res.boxes],
        "timings_ms": res.timings_ms,
        "scores": res.scores,
        "temporal": res.chip.temporal.tolist() if res.chip is not None else None,
    }


def run_demo(
    source: str = "synthetic:vehicle",
    chip_url: str = "sim://",
    out_dir: str | Path = "out/demo",
    frames: int | None = 20,
    engine: str = "farneback",
    tasks: tuple[str, ...] = TASKS,
    fps: float = 10.0,
    on_frame: Callable[[FrameResult], None] | None = None,
) -> dict[str, Any]:
    """Run the loop and write the video, the per-frame JSONL and the summary; return it."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create output folder {out}: {exc}") from None
    flow_engine = make_engine(engine)
    writer: cv2.VideoWriter | None = None
    results: list[FrameResult] = []
    video = out / "demo.mp4"
    with open_chip(chip_url) as chip, open_source(source, max_frames=frames) as src, \
            open(out / "frames.jsonl", "w") as log:
        pipe = Pipeline(flow_engine, chip=chip, tasks=tasks)
        for frame in src:
            res = pipe.step(frame)
            img = annotate(frame, res)
            if writer is None:
                writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                         (img.shape[1], img.shape[0]))
                if not writer.isOpened():
                    raise ConfigError(f"cannot write video {video}")
            writer.write(img)
            if res.primed:
                results.append(res)
            log.write(json.dumps(_frame_record(res)) + "\n")
            log.flush()
            if on_frame:
                on_frame(res)
    if writer is not None:
        writer.release()
    summary = summarize(source, chip_url, engine, results)
    summary["video"] = str(video)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def summarize(source: str, chip_url: str, engine: str, results: list[FrameResult]) -> dict:
    def med(xs: list[float]) -> float | None:
        return float(statistics.median(xs)) if xs else None

    def mean(key: str) -> float | None:
        vals = [r.scores.get(key) for r in results]
        vals = [v for v in vals if v is not None]
        return float(np.mean(vals)) if vals else None

    return {
        "source": source,
        "chip": chip_url,
        "engine": engine,
        "frames": len(results) + (1 if results else 0),
        "cue_ms": med([r.cue_ms for r in results]),
        "inference_ms": med([r.inference_ms for r in results]),
        "processing_ms": med([r.processing_ms for r in results]),
        "roi_fraction": float(np.mean([r.roi_fraction for r in results])) if results else None,
        "frames_with_roi": sum(1 for r in results if r.rois),
        **{k: mean(k) for k in ("recall", "epe_moving", "ssim", "pa", "iou")},
    }
