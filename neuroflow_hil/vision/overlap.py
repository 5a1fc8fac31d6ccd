"""The neuromorphic loop as a two-stage pipeline: frame t+1's cue stage on a worker thread
while the main thread computes frame t's flow and tasks.

The cue stage of frame t+1 (frame -> grid -> Eq. 1-3 -> chip step -> Eq. 4 -> ROIs) needs only
frames t and t+1 and the chip, not frame t's flow, so it can run beside it, as the chip itself
would on the hardware. OpenCV's flow calls release the GIL, so a Python worker thread can run
the cue stage on the other core meanwhile. Measured (README, `neuroflow-hil bench --overlap`):
the main thread hardly ever waits for the worker, but the stage is mostly numpy and Python on
16 cells and holds the GIL, so beside a short flow call it makes the main thread wait for the
GIL instead, and it runs no faster in the worker (its caches are no warmer there).

    with open_chip("sim://") as chip, open_source("synthetic:vehicle") as src:
        pipe = Pipeline(make_engine("farneback"), chip=chip)
        for res in OverlappedPipeline(pipe).run(src):   # the results `pipe.step` would give
            ...

- The results are those of calling `pipe.step` frame by frame (same ROIs, flows, masks, boxes,
  scores): the worker makes every chip call, in frame order, and nothing else; the main thread
  makes every flow, task and scoring call, in frame order. The first frame (setup and the
  chip's calibration) is handled before the worker starts, so the chip never sees two threads.
- One frame ahead, no more: the next frame is taken from `frames` before this frame's flow
  starts (a live source's result comes one frame later than with `step`), and the worker holds
  at most one job.
- Timings per result: the cue stages as measured in the worker (its wall time, so time spent
  waiting there for the GIL counts; `cue_cpu` is the worker's CPU time in it), `cue_wait` (how
  long the main thread then waited for the next frame's cue stage) and `wall` (main thread:
  hand-off, flow, tasks and that wait; scoring and the consumer's time are outside it, and the
  worker does not run during them, so they hide none of its cost). Time the main thread loses
  to the GIL while the worker runs shows in its own stages (`inference`, the tasks) and in
  `wall`, not in `cue_wait`.
- Leaving early (an exception, `close()` on the generator, a consumer that stops) waits for
  the job in flight: no thread is left behind or still using the chip, and the chip has seen
  exactly the frames the pipeline took (`step` can carry on from there).
"""

from __future__ import annotations

from collections.abc import Generator, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from time import perf_counter, thread_time

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.pipeline import CueResult, FrameResult, Pipeline

#: Name prefix of the worker thread (visible in `threading.enumerate()` and profilers).
WORKER_NAME = "nf-cue-stage"


class OverlappedPipeline:
    """Runs a neuromorphic `Pipeline` with its cue stage one frame ahead on a worker thread."""

    def __init__(self, pipe: Pipeline) -> None:
        if pipe.mode != "neuromorphic":
            raise ConfigError("only the neuromorphic mode has a cue stage to overlap")
        self.pipe = pipe

    def run(self, frames: Iterable[Frame]) -> Generator[FrameResult, None, None]:
        """One `FrameResult` per frame, equal to `pipe.step(frame)`'s (timings aside)."""
        pipe = self.pipe
        it = iter(frames)
        first = next(it, None)
        if first is None:
            return
        prev = pipe.advance(first)  # the first frame sets up and calibrates, on this thread
        cur = first
        if prev is None:
            yield FrameResult(index=first.index, mode=pipe.mode)
            nxt = next(it, None)
            if nxt is None:
                return
            prev, cur = pipe.advance(nxt), nxt
        assert prev is not None
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix=WORKER_NAME) as worker:
            # Leaving the block waits for the job in flight, which is not cancelled even when
            # it has not started: the chip has then seen every frame `advance` accepted, so
            # the pipeline can go on with `step` in the state the sequential loop leaves.
            yield from self._overlapped(worker, it, prev, cur)

    def _cue_stage(self, prev: Frame, cur: Frame) -> tuple[CueResult, float]:
        """The cue stage, on the worker, with the CPU time the worker spent in it (ms): beside
        its wall time it tells a slow stage from one that waited for the GIL."""
        c0 = thread_time()
        cue = self.pipe.cues(prev.image, cur.image)
        return cue, (thread_time() - c0) * 1e3

    def _overlapped(self, worker: ThreadPoolExecutor, it: Iterator[Frame], prev: Frame,
                    cur: Frame) -> Iterator[FrameResult]:
        pipe = self.pipe
        t0 = perf_counter()
        cue, cpu_ms = worker.submit(self._cue_stage, prev, cur).result()
        unhidden_ms = (perf_counter() - t0) * 1e3  # the first cue stage has nothing beside it
        while True:
            nxt = next(it, None)
            failure: Exception | None = None
            pending: Future[tuple[CueResult, float]] | None = None
            t0 = perf_counter()
            if nxt is not None:
                try:
                    pipe.advance(nxt)
                    pending = worker.submit(self._cue_stage, cur, nxt)
                except ConfigError as e:  # raised after this frame's result, as `step` would
                    failure = e
            res = FrameResult(index=cur.index, mode=pipe.mode)
            pipe.flow_and_tasks(prev, cur, res, cue)
            t1 = perf_counter()
            next_cue: tuple[CueResult, float] | None = None
            if pending is not None:
                try:
                    next_cue = pending.result()
                except Exception as e:  # the next frame's error, after this frame's result
                    failure = e
            t2 = perf_counter()
            res.timings_ms["cue_cpu"] = cpu_ms
            res.timings_ms["cue_wait"] = (t2 - t1) * 1e3 + unhidden_ms
            res.timings_ms["wall"] = (t2 - t0) * 1e3 + unhidden_ms
            unhidden_ms = 0.0
            if pipe.score:
                res.scores = pipe.scores(prev, cur, res)
            yield res
            if failure is not None:
                raise failure
            if nxt is None or next_cue is None:
                return
            prev, cur = cur, nxt
            cue, cpu_ms = next_cue
