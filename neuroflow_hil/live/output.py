"""The output stage of the live loop: overlay, recording, window and accounting per frame.

Headless runs do this in a thread of its own, so drawing and MP4 encoding (several ms per
800×800 frame) overlap the next frame's chip step and flow instead of adding to it. With a
window it runs inline, because GUI toolkits want to be driven from the main thread.

In real time the loop never waits for the recording: a frame the output thread has no room for
is counted (`recording_drops`, apart from the capture's `drops`) and left out of the video; it
still gets its line in the log, in order, and its place in the latency and rate figures.
`record_every` records every N-th frame only and `record_scale` draws and records at a reduced
size, for benches whose disk or CPU cannot keep up with full-size video.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.live.accounting import Accounting, RateMeter
from neuroflow_hil.live.capture import CapturedFrame, DropOldestQueue, QueueClosedError
from neuroflow_hil.live.display import Display
from neuroflow_hil.live.overlay import FlowColoriser, OverlayInputs, draw_overlay
from neuroflow_hil.live.recorder import Recorder
from neuroflow_hil.live.step import StepView
from neuroflow_hil.live.web import LiveView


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
    drawn: bool = True  # False: logged and counted, not drawn nor recorded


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
        never_wait: bool = False,
        record_every: int = 1,
        record_scale: float = 1.0,
        view: LiveView | None = None,
    ) -> None:
        self.recorder = recorder
        self.display = display
        self.coloriser = coloriser
        self.acc = Accounting()
        self._rate = RateMeter()
        self._acc_lock = threading.Lock()
        self.error: BaseException | None = None
        self.never_wait = never_wait
        self.record_every = max(int(record_every), 1)
        self.record_scale = float(record_scale)
        self.recording_drops = 0
        self._canvas: NDArray[np.uint8] | None = None
        self.view = view
        self._queue: DropOldestQueue[Processed] | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            # Offline every processed frame belongs in the recording: the queue blocks. In
            # real time (`never_wait`) a frame it has no room for is not recorded instead.
            self._queue = DropOldestQueue(depth, drop_oldest=False)
            self._thread = threading.Thread(target=self._run, name="output", daemon=True)
            self._thread.start()

    def submit(self, p: Processed) -> None:
        if p.number % self.record_every:
            p.drawn = False
        if self._queue is None:
            self._handle(p)
        elif not p.drawn:
            self._queue.put_anyway(p)  # a log line: cheap, and in its place
        elif not self.never_wait:
            self._queue.put(p)
        elif not self._queue.offer(p):
            self.recording_drops += 1
            p.drawn = False
            self._queue.put_anyway(p)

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

    @staticmethod
    def _record(p: Processed, stages: dict[str, float], latency_ms: float,
                fps_now: float | None) -> dict[str, Any]:
        """The frame's line in the log."""
        view, item = p.view, p.item
        return {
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

    def _account(self, p: Processed, stages: dict[str, float],
                 t_done_ns: int | None = None) -> None:
        """A frame in the latency, stage and rate figures (recorded or not)."""
        item = p.item
        done = time.perf_counter_ns() if t_done_ns is None else t_done_ns
        with self._acc_lock:
            self.acc.add(stages, (p.t_result_ns - item.t_capture_ns) / 1e6,
                         (done - item.t_capture_ns) / 1e6, p.view.roi_fraction, p.t_result_ns,
                         item.t_capture_ns, p.link_ms)

    def _handle(self, p: Processed) -> None:
        view, item = p.view, p.item
        latency_ms = (p.t_result_ns - item.t_capture_ns) / 1e6
        with self._acc_lock:
            fps_now = self._rate.tick(p.t_result_ns)
        if not p.drawn:
            stages = {"capture": item.capture_ms, **view.timings_ms}
            self.recorder.log(self._record(p, stages, latency_ms, fps_now))
            self._account(p, stages)
            self._publish(None, p, latency_ms, fps_now)
            return
        lines = [
            f"frame {p.number}  {fps_now:5.1f} fps" if fps_now else f"frame {p.number}",
            f"latency {latency_ms:5.1f} ms  drops {p.drops}",
            f"ROI {100 * view.roi_fraction:4.1f}%  chip {p.chip_label}"
            + (f"  link {p.link_ms:.1f} ms" if p.link_ms is not None else ""),
        ]
        t_draw = time.perf_counter_ns()
        inputs = OverlayInputs(frame=picture(item.frame), rois=view.rois,
                               array_state=view.array_state, flow=view.flow, mask=view.mask,
                               boxes=view.boxes, lines=lines)
        if self.record_scale < 1.0:
            inputs = scaled(inputs, self.record_scale)
        # one buffer, drawn again each frame: the recorder has encoded the last one by now
        annotated = self._canvas = draw_overlay(inputs, self.coloriser, self._canvas)
        draw_ms = (time.perf_counter_ns() - t_draw) / 1e6
        stages = {"capture": item.capture_ms, **view.timings_ms, "draw": draw_ms}
        record = self._record(p, stages, latency_ms, fps_now)
        t_rec = time.perf_counter_ns()
        self.recorder.write(annotated, record)
        if self.display is not None:
            self.display.show(annotated)
        t_done = time.perf_counter_ns()
        stages["record"] = (t_done - t_rec) / 1e6
        self._account(p, stages, t_done)
        self._publish(annotated, p, latency_ms, fps_now)

    def _publish(self, annotated: NDArray[np.uint8] | None, p: Processed, latency_ms: float,
                 fps_now: float | None) -> None:
        """The frame and its figures to the live view, if one is open (its cost is the view's:
        a JPEG only while a client watches)."""
        if self.view is None:
            return
        state = p.view.array_state
        self.view.publish(annotated, {
            "frame": p.number, "fps": fps_now, "latency_ms": latency_ms, "drops": p.drops,
            "recording_drops": self.recording_drops, "roi_fraction": p.view.roi_fraction,
            "chip": p.chip_label, "state": "running",
            "array": None if state is None else np.asarray(state).tolist()})


def scaled(inputs: OverlayInputs, scale: float) -> OverlayInputs:
    """The overlay's inputs at `scale` of their size: the picture, the flow and the mask
    resized, the rectangles scaled (drawing and encoding then cost about scale² as much)."""
    h, w = inputs.frame.shape[:2]
    size = (max(int(round(w * scale)), 1), max(int(round(h * scale)), 1))

    def rect(r: tuple[int, ...]) -> tuple[int, int, int, int]:
        x, y, rw, rh = (int(round(v * scale)) for v in r)
        return x, y, max(rw, 1), max(rh, 1)

    flow = None if inputs.flow is None else cv2.resize(
        inputs.flow, size, interpolation=cv2.INTER_NEAREST) * np.float32(scale)
    mask = None if inputs.mask is None else cv2.resize(
        inputs.mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    return OverlayInputs(frame=cv2.resize(inputs.frame, size, interpolation=cv2.INTER_AREA),
                         rois=[rect(r) for r in inputs.rois], array_state=inputs.array_state,
                         flow=flow, mask=mask, boxes=[rect(b) for b in inputs.boxes],
                         lines=inputs.lines)
