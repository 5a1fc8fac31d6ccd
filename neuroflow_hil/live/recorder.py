"""Recording of a live run: annotated MP4 (`demo.mp4`), a JSON-lines log per frame, and `summary.json`.

The log is flushed line by line, so whatever happens to the process every processed frame is on
disk. The MP4 container is finalised by `close()`, which the loop runs on every stop it can see
(end of source, errors, Ctrl-C, SIGTERM); `summary.json` is written atomically.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError

VIDEO_NAME = "demo.mp4"
LOG_NAME = "frames.jsonl"
SUMMARY_NAME = "summary.json"

# The pip OpenCV wheels ship FFmpeg without an H.264 encoder; MPEG-4 Part 2 is always there.
FOURCC = "mp4v"


def _json_default(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _clean(value: Any) -> Any:
    """NaN and infinities are not JSON; write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def dumps(record: dict[str, Any]) -> str:
    return json.dumps(_clean(record), default=_json_default, separators=(",", ":"))


class Recorder:
    """Writes `demo.mp4`, `frames.jsonl` and `summary.json` into `out_dir`."""

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        fps: float,
        video: bool = True,
        snapshot: int | None = None,
    ) -> None:
        self.out_dir = Path(out_dir)
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create output folder {self.out_dir}: {exc}") from None
        self.fps = float(fps) if fps and fps > 0 else 25.0
        self.video_path = self.out_dir / VIDEO_NAME
        self.log_path = self.out_dir / LOG_NAME
        self.summary_path = self.out_dir / SUMMARY_NAME
        self.record_video = video
        # Frame number to also save losslessly as `frame_NNNNN.png` (a still for docs).
        self.snapshot = snapshot
        self.frames_logged = 0
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self.frames_written = 0
        self._log: IO[str] | None = open(self.log_path, "w", encoding="utf-8", buffering=1)  # noqa: SIM115
        for stale in (self.summary_path, self.video_path):
            stale.unlink(missing_ok=True)

    def _open_writer(self, width: int, height: int) -> cv2.VideoWriter:
        writer = cv2.VideoWriter(
            str(self.video_path), cv2.VideoWriter_fourcc(*FOURCC), self.fps, (width, height)
        )
        if not writer.isOpened():
            raise ConfigError(f"cannot write an MP4 video to {self.video_path}")
        return writer

    def write(self, image_bgr: NDArray[np.uint8], record: dict[str, Any]) -> None:
        """Append one annotated frame to the video and its record to the log."""
        if self._log is None:
            raise RuntimeError("recorder is closed")
        if self.record_video:
            h, w = image_bgr.shape[:2]
            if self._writer is None:
                self._writer = self._open_writer(w, h)
                self._size = (w, h)
            elif (w, h) != self._size:
                # A source that changes resolution mid-run keeps the first size in the video.
                image_bgr = cv2.resize(image_bgr, self._size, interpolation=cv2.INTER_AREA)
            if image_bgr.ndim == 2:
                image_bgr = cv2.cvtColor(image_bgr, cv2.COLOR_GRAY2BGR)
            self._writer.write(np.ascontiguousarray(image_bgr))
            self.frames_written += 1
        if self.snapshot is not None and self.frames_logged == self.snapshot:
            cv2.imwrite(str(self.out_dir / f"frame_{self.snapshot:05d}.png"), image_bgr)
        self.log(record)

    def log(self, record: dict[str, Any]) -> None:
        """Append a frame's record to the log (a frame that was not recorded has one too)."""
        if self._log is None:
            raise RuntimeError("recorder is closed")
        self._log.write(dumps(record) + "\n")
        self._log.flush()
        self.frames_logged += 1

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Finalise the video, close the log and write the summary. Safe to call twice."""
        try:
            if self._writer is not None:
                self._writer.release()
                self._writer = None
        finally:
            if self._log is not None:
                self._log.close()
                self._log = None
            if summary is not None:
                self.write_summary(summary)

    def write_summary(self, summary: dict[str, Any]) -> None:
        tmp = self.summary_path.with_suffix(".json.tmp")
        tmp.write_text(
            json.dumps(_clean(summary), default=_json_default, indent=2, sort_keys=True) + "\n",
            encoding="utf-8",
        )
        os.replace(tmp, self.summary_path)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
