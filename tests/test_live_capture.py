"""The capture thread and its bounded queue: drop-oldest when live, back-pressure offline."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from neuroflow_hil.live.capture import CaptureThread, DropOldestQueue, QueueClosedError


def test_full_queue_drops_the_oldest_and_counts_it() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(2)
    assert q.put(0) is False
    assert q.put(1) is False
    assert q.put(2) is True
    assert q.put(3) is True
    assert q.drops == 2
    assert [q.get(), q.get()] == [2, 3]


def test_blocking_queue_keeps_every_item_and_waits_for_the_consumer() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(1, drop_oldest=False)
    got: list[int] = []
    q.put(0)
    producer = threading.Thread(target=lambda: [q.put(i) for i in range(1, 50)] and q.close())
    producer.start()
    while True:
        try:
            got.append(q.get(timeout=5))
        except QueueClosedError:
            break
    producer.join()
    assert got == list(range(50))
    assert q.drops == 0


def test_closed_empty_queue_ends_the_stream_and_timeout_is_distinct() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(1)
    with pytest.raises(TimeoutError):
        q.get(timeout=0.01)
    q.put(7)
    q.close()
    assert q.get() == 7
    with pytest.raises(QueueClosedError):
        q.get()
    assert q.put(8) is False and len(q) == 0


def test_close_wakes_a_producer_blocked_on_a_full_queue() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(1, drop_oldest=False)
    q.put(0)
    t = threading.Thread(target=q.put, args=(1,))
    t.start()
    q.close()
    t.join(timeout=5)
    assert not t.is_alive()


def _frames(n: int):
    for i in range(n):
        yield np.full((4, 4), i, np.uint8)


def test_capture_thread_delivers_frames_in_order_with_timestamps() -> None:
    q = DropOldestQueue(4, drop_oldest=False)
    cap = CaptureThread(_frames(10), q)
    cap.start()
    items = []
    while True:
        try:
            items.append(q.get(timeout=5))
        except QueueClosedError:
            break
    cap.join()
    assert [int(it.frame[0, 0]) for it in items] == list(range(10))
    assert [it.index for it in items] == list(range(10))
    stamps = [it.t_capture_ns for it in items]
    assert stamps == sorted(stamps)
    assert cap.exhausted and cap.error is None and cap.captured == 10


def test_capture_thread_stops_at_the_frame_limit() -> None:
    q = DropOldestQueue(20, drop_oldest=False)
    cap = CaptureThread(_frames(100), q, max_frames=5)
    cap.start()
    cap.join(timeout=5)
    assert cap.captured == 5 and not cap.exhausted and len(q) == 5


def test_source_exception_is_kept_for_the_loop() -> None:
    def failing():
        yield np.zeros((2, 2), np.uint8)
        raise OSError("camera unplugged")

    q = DropOldestQueue(4)
    cap = CaptureThread(failing(), q)
    cap.start()
    cap.join(timeout=5)
    assert isinstance(cap.error, OSError) and "unplugged" in str(cap.error)
    assert q.get().index == 0
    with pytest.raises(QueueClosedError):
        q.get()


def test_paced_capture_against_a_stalled_consumer_drops_oldest() -> None:
    # Nobody reads: a paced live source must keep only the newest frames.
    q = DropOldestQueue(2)
    cap = CaptureThread(_frames(12), q, fps=2000.0)
    cap.start()
    cap.join(timeout=10)
    assert cap.captured == 12
    assert q.drops == 10
    assert [q.get().index, q.get().index] == [10, 11]
