"""The output stage of the live loop: overlay, recording, window and accounting per frame.

Headless runs do this in a thread of its own, so drawing and MP4 encoding (several ms per
800×800 frame) overlap the next frame's chip step and flow instead of adding to it. With a
window it runs inline, because GUI toolkits want to be driven from the main thread.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.live.accounting import Accounting, RateMeter
from neuroflow_hil.live.capture import CapturedFrame, DropOldestQueue, QueueClosedError
from neuroflow_hil.live.display import Display
from neuroflow_hil.live.overlay import FlowColoriser, OverlayInputs, draw_overlay
from neuroflow_hil.live.recorder import Recorder
from neuroflow_hil.live.step import StepView


@dataclass
class Processed:
    """A frame after the pipeline step, waiting to be drawn and recorded."""

    item: CapturedFrame
    view: StepView
    number: int  # processed-frame counter (the log's `frame`)
    t_begin_ns: int  # when the loop took it from the capture queue
    t_result_ns: int  # when the task result was ready
    drops: int  # capture drops so far
    link_ms: float | None
    chip_label: str


def picture(frame: Any) -> NDArray[np.uint8]:
    """The image to draw on: a source `Frame`'s colour picture if it has one, else its grey
    image (the overlay makes its own BGR copy), else the array itself."""
    colour = getattr(frame, "color", None)
    if colour is not None:
        return colour
    grey = getattr(frame, "image", None)
    return grey if grey is not None else np.asarray(frame)


class Output:
    """Draws, records and accounts each processed frame, in order."""

    def __init__(
        self,
        recorder: Recorder,
        display: Display | None,
        coloriser: FlowColoriser | None,
        threaded: bool,
        depth: int = 4,
    ) -> None:
        self.recorder = recorder
        self.display = display
        self.coloriser = coloriser
        self.acc = Accounting()
        self._rate = RateMeter()
        self.error: BaseException | None = None
        self._queue: DropOldestQueue[Processed] | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            # Never drop here: every processed frame belongs in the recording.
            self._queue = DropOldestQueue(depth, drop_oldest=False)
            self._thread = threading.Thread(target=self._run, name="output", daemon=True)
            self._thread.start()

    def submit(self, p: Processed) -> None:
        if self._queue is None:
            self._handle(p)
        else:
            self._queue.put(p)

    def finish(self) -> None:
        """Write out everything submitted so far and stop the worker."""
        if self._queue is not None and self._thread is not None:
            self._queue.close()
            self._thread.join()

    def _run(self) -> None:
        assert self._queue is not None
        while True:
            try:
                p = self._queue.get()
            except QueueClosedError:
                return
            if self.error is not None:
                continue  # keep draining so the producer never blocks
            try:
                self._handle(p)
            except BaseException as exc:  # noqa: BLE001 - the loop reports it and stops
                self.error = exc

    def _handle(self, p: Processed) -> None:
        view, item = p.view, p.item
        latency_ms = (p.t_result_ns - item.t_capture_ns) / 1e6
        fps_now = self._rate.tick(p.t_result_ns)
        lines = [
            f"frame {p.number}  {fps_now:5.1f} fps" if fps_now else f"frame {p.number}",
            f"latency {latency_ms:5.1f} ms  drops {p.drops}",
            f"ROI {100 * view.roi_fraction:4.1f}%  chip {p.chip_label}"
            + (f"  link {p.link_ms:.1f} ms" if p.link_ms is not None else ""),
        ]
        t_draw = time.perf_counter_ns()
        annotated = draw_overlay(
            OverlayInputs(
                frame=picture(item.frame),
                rois=view.rois,
                array_state=view.array_state,
                flow=view.flow,
                mask=view.mask,
                boxes=view.boxes,
                lines=lines,
            ),
            self.coloriser,
        )
        draw_ms = (time.perf_counter_ns() - t_draw) / 1e6
        stages = {"capture": item.capture_ms, **view.timings_ms, "draw": draw_ms}
        record = {
            "frame": p.number,
            "source_index": item.index,
            # perf_counter clock: capture done, taken by the loop, task result ready
            "t_capture_s": item.t_capture_ns / 1e9,
            "t_begin_s": p.t_begin_ns / 1e9,
            "t_result_s": p.t_result_ns / 1e9,
            "queue_ms": (p.t_begin_ns - item.t_capture_ns) / 1e6,
            "stages_ms": stages,
            "latency_ms": latency_ms,
            "rois": [[int(v) for v in r] for r in view.rois],
            "roi_fraction": view.roi_fraction,
            "boxes": [[int(v) for v in b] for b in view.boxes],
            "drops": p.drops,
            "fps": fps_now,
            **({"link_ms": p.link_ms} if p.link_ms is not None else {}),
            **view.extra,
        }
        t_rec = time.perf_counter_ns()
        self.recorder.write(annotated, record)
        if self.display is not None:
            self.display.show(annotated)
        t_done = time.perf_counter_ns()
        stages["record"] = (t_done - t_rec) / 1e6
        self.acc.add(
            stages,
            latency_ms,
            (t_done - item.t_capture_ns) / 1e6,
            view.roi_fraction,
            p.t_result_ns,
            item.t_capture_ns,
            p.link_ms,
        )
