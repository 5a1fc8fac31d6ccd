"""Scores of a real-time run, off the loop's path.

Scoring a frame (SSIM of the prediction, EPE, masks and boxes against the ground truth) costs
tens of milliseconds on an 800×800 frame, more than the loop's own work. The live loop never
waits for it: each result is offered to one worker thread, which takes it when it is idle and
is otherwise skipped, so the frames that are scored are a sample spread over the run (`scored`
and `offered` in the summary say how large). The worker runs at the lowest CPU priority the
system allows for a thread, so on a busy machine the loop's threads come first. `neuroflow-hil
bench` scores every frame (after the timed ones, `vision/parked.py`).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from typing import Any

from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline

Scored = Callable[[FrameResult], None]


class ScoreWorker:
    """Scores the results it is offered when idle (`Pipeline.scores`), hands each scored
    result to `on_scored`, and skips the rest."""

    def __init__(self, pipeline: Pipeline, on_scored: Scored) -> None:
        self._pipeline = pipeline
        self._on_scored = on_scored
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._job: tuple[Frame, Frame, FrameResult] | None = None
        self._busy = False
        self._closed = False
        self.offered = 0
        self.scored = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="scoring", daemon=True)
        self._thread.start()

    def offer(self, prev: Frame, frame: Frame, result: FrameResult) -> bool:
        """Hand over a result to score; False when the worker is busy (the result is
        skipped). Never blocks."""
        with self._lock:
            self.offered += 1
            if self._busy or self._job is not None or self._closed:
                return False
            self._job = (prev, frame, result)
            self._wake.notify()
            return True

    def close(self, timeout: float = 5.0) -> None:
        """Let the frame being scored finish, then stop."""
        with self._lock:
            self._closed = True
            self._wake.notify()
        self._thread.join(timeout)

    def summary(self) -> dict[str, Any]:
        return {"scored": self.scored, "offered": self.offered,
                **({"scoring_error": str(self.error)} if self.error is not None else {})}

    def _run(self) -> None:
        with contextlib.suppress(AttributeError, OSError):  # Linux: a thread has its own nice
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        while True:
            with self._lock:
                while self._job is None and not self._closed:
                    self._wake.wait()
                if self._job is None:
                    return
                prev, frame, result = self._job
                self._job = None
                self._busy = True
            try:
                result.scores = self._pipeline.scores(prev, frame, result)
                self._on_scored(result)
                self.scored += 1
            except Exception as exc:  # noqa: BLE001 - a scoring bug must not stop the run
                self.error = exc
            finally:
                with self._lock:
                    self._busy = False
