"""The streaming loop: capture thread → chip step, cues, ROI flow, task → overlay → recording.

Every frame gets per-stage times and its end-to-end latency (capture → task result); the run
ends cleanly on every stop it can see — end of source, frame limit, a failing source, a lost
chip connection, SIGINT, SIGTERM or SIGHUP — with the chip sent to its safe state and the recording,
the log and `summary.json` valid on disk.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.driver.errors import ChipConnectionError, ChipError
from neuroflow_hil.live.accounting import STAGES
from neuroflow_hil.live.capture import CapturedFrame, CaptureThread, DropOldestQueue, QueueClosedError
from neuroflow_hil.live.display import Display
from neuroflow_hil.live.output import Output, Processed
from neuroflow_hil.live.overlay import FlowColoriser
from neuroflow_hil.live.recorder import Recorder
from neuroflow_hil.live.step import Step
from neuroflow_hil.live.timed_chip import LINKLESS_SCHEMES
from neuroflow_hil.live.web import LiveView

# How often the loop wakes while waiting for a frame, to notice a stop request.
_POLL_S = 0.05


@dataclass
class LiveOptions:
    realtime: bool = False  # pace the source at `fps` (a camera paces itself)
    fps: float = 25.0  # source rate: the pacing in real time and the video's frame rate
    max_frames: int | None = None
    live_source: bool = False  # a camera: frames keep coming whether or not we keep up
    # Live: room for one late frame before the oldest is dropped. Offline: one frame read
    # ahead, so reading overlaps processing without frames ageing in the queue.
    queue_size: int | None = None
    show: bool = False
    progress: bool = True
    total_hint: int | None = None  # frames the source has, for the progress bar
    snapshot: int | None = None  # also save this processed frame as a PNG
    record_every: int = 1  # draw and record every N-th processed frame
    record_scale: float = 1.0  # ... at this share of the frame's size


@dataclass
class LiveReport:
    summary: dict[str, Any]
    # end-of-source | frame-limit | interrupted | terminated | stopped (from the live view) |
    # source-failed | chip-failed | error
    reason: str
    message: str  # one line for the user

    @property
    def failed(self) -> bool:
        return self.reason in ("source-failed", "chip-failed", "error")


class _StopFlag:
    """Set from signal handlers; the loop checks it between frames, never mid-chip-call."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.signal_name: str | None = None
        self.cleaning = False  # once the clean-up runs, nothing may break out of it

    def handler(self, signum: int, _frame: object) -> None:
        if self.reason is not None and signum == signal.SIGINT and not self.cleaning:
            # A second Ctrl-C: the loop is stuck in a call; break out of it (the cleanup
            # still runs).
            raise KeyboardInterrupt
        self.signal_name = signal.Signals(signum).name
        self.reason = "interrupted" if signum == signal.SIGINT else "terminated"


class _Signals:
    """Route SIGINT/SIGTERM/SIGHUP to a stop flag while the loop runs (main thread only)."""

    def __init__(self, flag: _StopFlag) -> None:
        self.flag = flag
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            # SIGHUP: the terminal running the demo went away
            for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", signal.SIGTERM)):
                self._old[sig] = signal.signal(sig, self.flag.handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _link_ms(chip: Chip, timings: dict[str, float]) -> float | None:
    """Time the chip step spent on the link of a hardware backend; the simulator has none."""
    if chip.scheme in LINKLESS_SCHEMES:
        return None
    parts = [timings[k] for k in ("pulses", "read", "chip") if k in timings]
    return float(sum(parts)) if parts else None


def run_live(
    frames: Iterable[Any],
    step: Step,
    chip: Chip,
    out_dir: str | Path,
    options: LiveOptions | None = None,
    coloriser: FlowColoriser | None = None,
    say: Callable[[str], None] = print,
    run_info: Callable[[], dict[str, Any]] | None = None,
    live_view: LiveView | None = None,
) -> LiveReport:
    """Stream `frames` through `step` and record the result in `out_dir`.

    The chip is not closed here (its owner does that) but always left in its safe state.
    `run_info()` is merged into the summary at the end (what the caller knows: source,
    engine, its own statistics). `live_view` (a started `LiveView`) gets every frame and its
    figures, and its page's pause and stop act on the loop.
    """
    opts = options or LiveOptions()
    dropping = opts.realtime or opts.live_source
    size = opts.queue_size or (2 if dropping else 1)
    queue: DropOldestQueue[CapturedFrame] = DropOldestQueue(size, drop_oldest=dropping)
    pace = opts.fps if opts.realtime and not opts.live_source else None
    capture = CaptureThread(frames, queue, fps=pace, max_frames=opts.max_frames)
    recorder = Recorder(out_dir, opts.fps, snapshot=opts.snapshot)
    display = Display(opts.show, say) if opts.show else None
    shown = display is not None and display.enabled
    output = Output(recorder, display if shown else None, coloriser, threaded=not shown,
                    never_wait=dropping, record_every=opts.record_every,
                    record_scale=opts.record_scale, view=live_view)
    flag = _StopFlag()
    reason, detail = "end-of-source", ""
    total = opts.max_frames if opts.max_frames is not None else opts.total_hint
    bar = tqdm(total=total, unit="frame", disable=None if opts.progress else True, leave=False)
    chip_label = f"{chip.scheme}://"
    processed = 0
    t_start = time.perf_counter_ns()
    if live_view is not None:
        live_view.publish(None, {"chip": chip_label, "frame": 0, "drops": 0, "state": "running"})
    with _Signals(flag):
        try:
            capture.start()
            while True:
                if flag.reason:
                    reason = flag.reason
                    break
                if live_view is not None and live_view.control.stop.is_set():
                    reason = "stopped"
                    break
                if live_view is not None and live_view.control.paused.is_set():
                    _hold(capture, live_view, flag)
                    continue
                if output.error is not None:
                    reason = "error"
                    detail = f"recording failed: {output.error}"
                    break
                try:
                    item = queue.get(timeout=_POLL_S)
                except TimeoutError:
                    continue
                except QueueClosedError:
                    reason, detail = _why_capture_ended(capture, opts)
                    break
                t_begin = time.perf_counter_ns()
                try:
                    view = step(item.frame)
                except ChipConnectionError as exc:
                    reason, detail = "chip-failed", f"chip connection lost: {exc}"
                    break
                t_result = time.perf_counter_ns()
                output.submit(
                    Processed(item, view, processed, t_begin, t_result, queue.drops,
                              _link_ms(chip, view.timings_ms), chip_label)
                )
                processed += 1
                bar.update(1)
        except KeyboardInterrupt:
            # the second Ctrl-C (or one before the handlers were in place)
            reason, detail = "interrupted", "interrupted twice: the current frame was abandoned"
            flag.signal_name = flag.signal_name or "SIGINT"
        except BaseException as exc:
            # Anything unexpected still ends with a safe chip and valid files, then propagates.
            reason, detail = "error", f"{type(exc).__name__}: {exc}"
            raise
        finally:
            flag.cleaning = True
            summary = _finish(chip, capture, output, queue, recorder, display, bar, opts)
            if output.error is not None and reason not in ("source-failed", "chip-failed"):
                reason, detail = "error", f"recording failed: {output.error}"
            summary.update(
                {
                    "stop_reason": reason,
                    "stop_detail": detail,
                    "signal": flag.signal_name,
                    "wall_s": (time.perf_counter_ns() - t_start) / 1e9,
                    **(run_info() if run_info else {}),
                }
            )
            recorder.close(summary)
            if live_view is not None:
                live_view.set_state(f"ended ({reason}); chip {summary['chip_state']}")
    message = _message(reason, detail, flag, summary, recorder.out_dir)
    return LiveReport(summary, reason, message)


def _finish(
    chip: Chip,
    capture: CaptureThread,
    output: Output,
    queue: DropOldestQueue[CapturedFrame],
    recorder: Recorder,
    display: Display | None,
    bar: tqdm,
    opts: LiveOptions,
) -> dict[str, Any]:
    """Stop everything in the order that keeps the hardware and the files safe; the summary."""
    capture.stop()
    chip_state = _make_safe(chip)  # gates first: the files can wait a moment, the chip not
    output.finish()
    capture.join(timeout=2.0)
    bar.close()
    if display is not None:
        display.close()
    summary = output.acc.summary(queue.drops)
    summary.update(
        {
            "chip_url": chip.url,
            "chip_backend": chip.scheme,
            "chip_state": chip_state,
            "realtime": opts.realtime,
            "source_fps": opts.fps,
            "captured": capture.captured,
            "video": str(recorder.video_path),
            "video_frames": recorder.frames_written,
            # frames the recording had no room for (real time), apart from capture `drops`
            "recording_drops": output.recording_drops,
            "record_every": opts.record_every,
            "record_scale": opts.record_scale,
            "stages": list(STAGES),
        }
    )
    if output.error is not None:
        summary["output_error"] = str(output.error)
    return summary


def _hold(capture: CaptureThread, view: LiveView, flag: _StopFlag) -> None:
    """Paused from the live view: read and process nothing until resumed or stopped."""
    capture.pause()
    view.set_state("paused")
    while view.control.paused.is_set() and not view.control.stop.is_set() and not flag.reason:
        time.sleep(_POLL_S)
    view.set_state("running")
    capture.resume()


def _why_capture_ended(capture: CaptureThread, opts: LiveOptions) -> tuple[str, str]:
    if capture.error is not None:
        exc = capture.error
        return "source-failed", f"frame source failed: {exc or type(exc).__name__}"
    if opts.max_frames is not None and capture.captured >= opts.max_frames:
        return "frame-limit", ""
    if opts.live_source:
        return "source-failed", "camera stopped delivering frames (disconnected?)"
    return "end-of-source", ""


def _make_safe(chip: Chip) -> str:
    """Gates to 0 V, whatever happened before; say whether the chip confirmed it."""
    if chip.closed:
        return "closed"
    try:
        chip.safe()
    except ChipError as exc:
        return f"unreachable ({exc})"
    return "safe"


def _message(
    reason: str, detail: str, flag: _StopFlag, summary: dict[str, Any], out_dir: Path
) -> str:
    what = {
        "end-of-source": "source finished",
        "frame-limit": "frame limit reached",
        "interrupted": f"interrupted by {flag.signal_name}",
        "stopped": "stopped from the live view",
        "terminated": f"terminated by {flag.signal_name}",
    }.get(reason, detail)
    fps = summary.get("fps")
    med, p99 = summary.get("latency_ms_median"), summary.get("latency_ms_p99")
    stats = f"{summary['frames']} frames"
    if fps:
        stats += f", {fps:.1f} fps"
    if med is not None and p99 is not None:
        stats += f", latency {med:.1f} ms median / {p99:.1f} ms p99"
    if summary.get("link_ms_median") is not None:
        stats += f" (link {summary['link_ms_median']:.1f} ms)"
    stats += f", {summary['drops']} dropped"
    return f"{what}: {stats}; chip {summary['chip_state']}; recording in {out_dir}"
