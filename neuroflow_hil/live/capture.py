"""Frame capture in its own thread, feeding a bounded queue.

A live source (a camera, or any source paced in real time) must never wait for the processing:
when the queue is full the *oldest* frame is dropped, so the loop always works on the newest
picture and the lag cannot grow. Offline sources run as fast as possible and block instead, so
every frame is processed.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class CapturedFrame:
    """One frame as it left the source."""

    index: int  # position in the source, counting dropped frames too
    frame: Any  # what the source yielded (a vision `Frame`, or an image array)
    t_capture_ns: int  # time.perf_counter_ns() right after the read returned
    capture_ms: float  # how long the read itself took


class QueueClosedError(Exception):
    """The producer finished and every queued item has been taken."""


class DropOldestQueue(Generic[T]):
    """A bounded FIFO whose `put` either drops the oldest item or blocks when full."""

    def __init__(self, maxsize: int, drop_oldest: bool = True) -> None:
        if maxsize < 1:
            raise ValueError("queue size must be at least 1")
        self.maxsize = maxsize
        self.drop_oldest = drop_oldest
        self._items: collections.deque[T] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self.drops = 0

    def put(self, item: T) -> bool:
        """Queue `item`; True if an older item had to be dropped for it. No-op once closed."""
        with self._cond:
            while not self.drop_oldest and len(self._items) >= self.maxsize and not self._closed:
                self._cond.wait()
            if self._closed:
                return False
            dropped = False
            if len(self._items) >= self.maxsize:
                self._items.popleft()
                self.drops += 1
                dropped = True
            self._items.append(item)
            self._cond.notify_all()
            return dropped

    def offer(self, item: T) -> bool:
        """Queue `item` if there is room, never waiting and never dropping another; False
        when full (or closed)."""
        with self._cond:
            if self._closed or len(self._items) >= self.maxsize:
                return False
            self._items.append(item)
            self._cond.notify_all()
            return True

    def put_anyway(self, item: T) -> None:
        """Queue `item` past the bound, never waiting (small items that must keep their
        place in the order); no-op once closed."""
        with self._cond:
            if not self._closed:
                self._items.append(item)
                self._cond.notify_all()

    def wait_for_space(self) -> bool:
        """Block until a `put` would not wait (or drop); False once the queue is closed."""
        with self._cond:
            while len(self._items) >= self.maxsize and not self._closed:
                self._cond.wait()
            return not self._closed

    def get(self, timeout: float | None = None) -> T:
        """Take the oldest item; raises `QueueClosedError` at the end, `TimeoutError` on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._items:
                if self._closed:
                    raise QueueClosedError
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    raise TimeoutError("no frame within the timeout")
                self._cond.wait(remaining)
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def close(self) -> None:
        """No more items will come; wakes every waiting producer and consumer."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class CaptureThread(threading.Thread):
    """Reads frames from an iterable into a `DropOldestQueue`, optionally paced at `fps`.

    Pacing follows a fixed schedule (frame n is due at t0 + n/fps), so a slow read does not
    make the source drift; frames whose time has passed are read at once. An exception from
    the source ends the capture and is kept in `error` for the loop to report.
    """

    def __init__(
        self,
        frames: Iterable[Any],
        queue: DropOldestQueue[CapturedFrame],
        fps: float | None = None,
        max_frames: int | None = None,
    ) -> None:
        super().__init__(name="capture", daemon=True)
        self._frames = frames
        self.queue = queue
        self.fps = fps
        self.max_frames = max_frames
        self.error: BaseException | None = None
        self.captured = 0
        self.exhausted = False
        self._stop_event = threading.Event()
        self._running = threading.Event()  # cleared while paused
        self._running.set()

    def pause(self) -> None:
        """Read no more frames until `resume` (a paced source resumes its schedule from there,
        with no burst of the frames that were due meanwhile)."""
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    def stop(self) -> None:
        self._stop_event.set()
        self._running.set()
        self.queue.close()

    def run(self) -> None:
        try:
            self._capture(iter(self._frames))
        except BaseException as exc:  # noqa: BLE001 - reported by the loop, not lost
            self.error = exc
        finally:
            self.queue.close()

    def _capture(self, frames: Iterator[Any]) -> None:
        period = 1.0 / self.fps if self.fps else 0.0
        t0 = time.perf_counter()
        n = 0
        while not self._stop_event.is_set():
            if self.max_frames is not None and n >= self.max_frames:
                return
            if not self._running.is_set():
                held = time.perf_counter()
                while not self._running.wait(0.05):
                    if self._stop_event.is_set():
                        return
                t0 += time.perf_counter() - held  # the schedule moves on by the pause
            if period:
                delay = t0 + n * period - time.perf_counter()
                if delay > 0 and self._stop_event.wait(delay):
                    return
            # Offline, read a frame only when there is room for it: a frame read early would
            # wait in the queue, and that wait is latency the result did not need.
            if not self.queue.drop_oldest and not self.queue.wait_for_space():
                return
            t_read = time.perf_counter_ns()
            try:
                frame = next(frames)
            except StopIteration:
                self.exhausted = True
                return
            t_done = time.perf_counter_ns()
            self.queue.put(CapturedFrame(n, frame, t_done, (t_done - t_read) / 1e6))
            self.captured += 1
            n += 1
