"""The conventional-vs-neuromorphic benchmark behind `neuroflow-hil bench`.

Both modes see the same frames, one after the other per frame (so load on the machine hits them
alike), with the same engine, settings and OpenCV thread count; the conventional mode is the
plain full-frame call. `passes="separate"` runs every frame through the neuromorphic loop
first and then through the conventional one instead, so neither mode starts a frame right after
the other's work (the same ROIs and scores, other times). `stride=N` takes every N-th frame
of the source, as a camera at 1/N of its frame rate would see it (flow truth, which holds from
one frame to the next, is left out). `cue_ms` is the cue stage inside the
loop (after the flow engine and the tasks of the previous frame have had the caches);
`cue_only_ms` the same stage run frame after frame on its own. Times are medians in ms over the
frames after the warm-up; the ratios are medians of per-frame ratios (flow cost is linear in
area, so the inference ratio should equal the median ROI area fraction; ratios of summed times
are reported too); accuracies are means over the frames that have the ground truth for them,
None (null) where none has. Segmentation precision, recall and F-measure over a sequence are
those of its summed pixel counts (CDnet's definitions); PA and IoU are means of the per-frame
values. CDnet's excluded labels and unknown flow count in none of them (`vision.metrics`):
the tracking IoU counts only the evaluated pixels of each box, `iou_all_pixels` all of them.
Each mode carries `epe_moving`, `epe_all`, `fl_all` (KITTI: share of pixels with an endpoint
error above 3 px and 5% of the true motion), `ssim`, `pa`, `pa_background` (the PA of a mask
saying nothing moves, on the same frames and pixels), `seg_precision`, `seg_recall`,
`f_measure`, `iou` and `iou_all_pixels`; each engine the neuromorphic ROIs' `recall` (mean
over frames), `recall_min`, `recall_pixels` (over the sequence's moving pixels, as CDnet
counts) and `roi_precision` (mean share of ROI pixels that truly move). Scores are taken
after the timed frames, a batch at a time (`vision.parked`): scoring between two frames would
evict the caches and charge the next frame's flow call for it, which a deployed loop does not
pay.

`overlap=True` also runs the neuromorphic mode through `vision.overlap.OverlappedPipeline`
(the next frame's cue stage on one Python worker thread while the main thread computes this
frame's flow), on its own chip of the same URL, in a pass of its own after the two modes'
frames of each scoring batch (as the peer below): the
in-line `cue_ms` stays, `cue_ms_overlapped` is the same stage timed inside the worker,
`cue_wait_ms` how long the main thread waited for it, `wall_ms` the per-frame wall time of the
conventional, in-line and overlapped loops, `processing_ratio_overlapped` the median
per-frame ratio of the overlapped wall time to the conventional one (`processing_ratio_wall`
the in-line one's), and, paired per frame with the in-line loop, `overlap_wall_saved_ms` and
`overlap_main_slowdown_ms` (how much slower the main thread's flow and tasks ran beside the
worker: GIL contention, which `cue_wait_ms` cannot see).

`peer=True` (the default) also runs a software peer of the chip's cue stage
(`vision.peer.PeerPipeline`: host-only frame differencing, the chip's ROI rules, its own
engine of the same name, the same tasks and scores), in a pass of its own after the two
modes' frames of each scoring batch (so neither mode's call follows the peer's work); each
engine's `peer` holds its `cue_ms` (median detection time),
`roi_fraction` (mean share of the frame in its flow ROIs), `recall` (mean ROI recall of the
moving pixels, the chip's truth), `recall_min`, `recall_pixels`, `roi_precision`,
`inference_ratio` and `processing_ratio` (medians of per-frame peer / conventional times, as
the chip's), and its loop's summary shaped like `neuromorphic`; `peer=False` leaves it
null.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Generator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import replace
from typing import Any

import cv2
from tqdm import tqdm

from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.driver.errors import ChipConnectionError, ChipError, ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.physics import fgt_native
from neuroflow_hil.vision import cue_kernel
from neuroflow_hil.vision.cues import roi_fraction
from neuroflow_hil.vision.encoder import EncoderParams
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.frames import Frame
from neuroflow_hil.vision.metrics import Confusion
from neuroflow_hil.vision.overlap import OverlappedPipeline
from neuroflow_hil.vision.parked import ScoreQueue, batch_frames
from neuroflow_hil.vision.peer import METHOD as PEER_METHOD
from neuroflow_hil.vision.peer import PeerPipeline
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.sources import open_source
from neuroflow_hil.vision.targets import describe, engine_targets

#: The accuracies each mode's summary carries (means over frames, None where unknown).
SCORE_KEYS = ("epe_moving", "epe_all", "fl_all", "ssim", "pa", "pa_background", "seg_precision",
              "seg_recall", "f_measure", "iou", "iou_all_pixels")
PASSES = ("interleaved", "blocks", "separate")
#: Frames per block with `passes="blocks"`: each mode runs this many frames in a row.
BLOCK_FRAMES = 5
#: Frames that only prime the loop (the array starts from rest, the first flow needs two).
WARMUP = 2


def _median(xs: Sequence[float]) -> float | None:
    return float(statistics.median(xs)) if xs else None


def _mean(xs: Sequence[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return float(sum(vals) / len(vals)) if vals else None


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def _per_frame_ratio(num: Sequence[float], den: Sequence[float]) -> float | None:
    return _median([n / d for n, d in zip(num, den, strict=True) if d > 0])


def _quantile(xs: Sequence[float], q: float) -> float | None:
    if not xs:
        return None
    ordered = sorted(xs)
    return float(ordered[min(int(q * len(ordered)), len(ordered) - 1)])


def load_frames(source: str, gt: str | None, frames: int | None,
                stride: int = 1) -> list[Frame]:
    """`frames` frames of `source` (all if None), every `stride`-th one: a lower frame
    rate, things moving `stride` times as far between frames. Flow truth, which holds from a
    frame to the next, is dropped from strided frames; masks and boxes stay."""
    if stride < 1:
        raise ConfigError(f"the stride must be at least 1, got {stride}")
    read = None if frames is None else (frames - 1) * stride + 1
    with open_source(source, gt=gt, max_frames=read) as src:
        out = list(src)[::stride]
    if stride > 1:
        for f in out:
            if f.gt is not None and f.gt.flow is not None:
                f.gt = replace(f.gt, flow=None, flow_valid=None)
                if f.gt.mask is None and not f.gt.boxes:
                    f.gt = None
    if len(out) < 2:
        raise ConfigError(f"{source!r} gave {len(out)} frame(s); the benchmark needs at least 2")
    return out


def _pixel_recall(results: Sequence[FrameResult]) -> float | None:
    """The ROIs' recall over the sequence's moving pixels (CDnet's way of counting: every
    moving pixel weighs the same, where `recall` weighs every frame the same)."""
    moving = sum(r.scores.get("roi_moving_px") or 0.0 for r in results)
    covered = sum(r.scores.get("roi_covered_px") or 0.0 for r in results)
    return covered / moving if moving > 0 else None


def _mode_summary(results: list[FrameResult]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "inference_ms": _median([r.inference_ms for r in results]),
        "processing_ms": _median([r.processing_ms for r in results]),
        "wall_ms": _median([r.wall_ms for r in results]),
    }
    for key in SCORE_KEYS:
        out[key] = _mean([r.scores.get(key) for r in results])
    seg = Confusion.total([r.confusion for r in results])
    if seg is not None:  # CDnet's definitions: from the sequence's counts
        out["seg_precision"], out["seg_recall"] = seg.precision, seg.recall
        out["f_measure"] = seg.f_measure
    stages = sorted({k for r in results for k in r.timings_ms})
    out["stages_ms"] = {k: _median([r.timings_ms.get(k, 0.0) for r in results]) for k in stages}
    return out


def _open_second_chip(chip_url: str) -> Chip:
    """Another chip of `chip_url` while one is open, for the overlapped loop."""
    try:
        return open_chip(chip_url)
    except ChipError as e:
        raise ChipConnectionError(
            f"the overlapped loop needs a second chip of {chip_url} (each sim:// open is one; "
            f"a board can be opened only once): {e}") from e


def _cue_only_ms(frames: list[Frame], engine_name: str, chip_url: str,
                 encoder_params: EncoderParams | None = None, reps: int = 3,
                 cue_settings: Mapping[str, Any] | None = None) -> float:
    """Median cue-stage time with nothing else running between frames (no flow engine
    evicting the caches): the cost of the front end itself."""
    times = []
    with open_chip(chip_url) as chip:
        pipe = Pipeline(make_engine(engine_name), chip=chip, encoder_params=encoder_params,
                        cue_settings=cue_settings)
        for _ in range(reps):
            for prev, cur in zip(frames[:-1], frames[1:], strict=True):
                times.append(pipe.cues(prev.image, cur.image).cue_ms)
    return float(statistics.median(times))


def bench_engine(
    frames: list[Frame],
    engine_name: str,
    chip_url: str = "sim://",
    roi_workers: int = 1,
    on_frame: Callable[[], None] | None = None,
    encoder_params: EncoderParams | None = None,
    passes: str = "interleaved",
    overlap: bool = False,
    cue_settings: Mapping[str, Any] | None = None,
    peer: bool = True,
) -> dict[str, Any]:
    """Run both modes of one engine over `frames`; the summary for the JSON `engines` table.

    `passes="interleaved"`: per frame the neuromorphic step, then the conventional one.
    `"separate"`: every frame through the neuromorphic loop, then every frame through the
    conventional one, so each mode runs after its own previous frame as when deployed (and
    not right after the other mode's full-frame work). `"blocks"`: `BLOCK_FRAMES` frames of
    one mode, then the same frames of the other, in turn (each mode mostly follows its own
    previous frame, and the two see the machine's load within a second). `overlap`: the
    overlapped neuromorphic loop as a third (its worker runs only beside its own flow and
    tasks), and `peer`: the software peer (`vision.peer`), each in a pass of its own after the
    two modes' frames of each scoring batch, so that neither mode's call follows their
    work."""
    if passes not in PASSES:
        raise ConfigError(f"passes must be one of {', '.join(PASSES)}, got {passes!r}")
    neuro_engine = make_engine(engine_name, workers=roi_workers)
    conv_engine = make_engine(engine_name)
    warm = WARMUP if len(frames) > WARMUP + 1 else 1
    # One untimed full-frame call of each engine first: the process's first call of an
    # OpenCV method pays its lazy set-up, which a short sequence (a Middlebury pair: one
    # measured frame) would charge to whichever mode ran first.
    for engine in (neuro_engine, conv_engine):
        engine.calc(frames[0].image, frames[1].image)
    neuro_all: list[FrameResult | None] = []
    conv_all: list[FrameResult | None] = []
    ovl_all: list[FrameResult | None] = []
    peer_all: list[FrameResult | None] = []
    given_all: list[float] = []  # share of the frame the engine was given, per frame

    ovl_engine = make_engine(engine_name, workers=roi_workers) if overlap else None
    peer_engine = make_engine(engine_name, workers=roi_workers) if peer else None
    with ExitStack() as stack:
        chip = stack.enter_context(open_chip(chip_url))
        # Scored after the timed frames, a batch at a time (see `vision.parked`).
        neuro = Pipeline(neuro_engine, chip=chip, mode="neuromorphic",
                         encoder_params=encoder_params, cue_settings=cue_settings, score=False)
        conv = Pipeline(conv_engine, mode="conventional", score=False)
        queues = [ScoreQueue(neuro), ScoreQueue(conv)]
        ovl_results: Generator[FrameResult, None, None] | None = None
        if ovl_engine is not None:
            # Its own chip of the same URL (a simulator of the same seed: the same chip).
            ovl_chip = stack.enter_context(_open_second_chip(chip_url))
            ovl = Pipeline(ovl_engine, chip=ovl_chip, encoder_params=encoder_params,
                           cue_settings=cue_settings, score=False)
            queues.append(ScoreQueue(ovl))
            ovl_results = OverlappedPipeline(ovl).run(frames)
            stack.callback(ovl_results.close)  # stops the worker thread if a step fails
        peer_pipe = peer_queue = None
        if peer_engine is not None:
            peer_pipe = PeerPipeline(peer_engine, cue_settings=cue_settings, score=False)
            peer_queue = ScoreQueue(peer_pipe)  # type: ignore[arg-type]  # it has `scores`
            queues.append(peer_queue)

        def kept(res: FrameResult, i: int, queue: ScoreQueue) -> FrameResult | None:
            if not res.primed or frames[i].index < warm:
                return None
            queue.park(frames[i - 1], frames[i], res)  # keeps copies of its images
            res.chip = None  # the summary needs timings, scores and ROIs only
            return res

        def neuro_step(i: int) -> None:
            neuro_all.append(kept(neuro.step(frames[i]), i, queues[0]))
            given_all.append(neuro_engine.last_processed_px / float(frames[i].image.size))

        def ovl_step(i: int) -> None:
            if ovl_results is not None:
                res = next(ovl_results)
                assert res.index == frames[i].index
                ovl_all.append(kept(res, i, queues[2]))

        def peer_step(i: int) -> None:
            if peer_pipe is not None and peer_queue is not None:
                peer_all.append(kept(peer_pipe.step(frames[i]), i, peer_queue))

        def conv_step(i: int) -> None:
            conv_all.append(kept(conv.step(frames[i]), i, queues[1]))
            if on_frame:
                on_frame()

        batch = batch_frames(frames[0].image.shape[:2])
        for start in range(0, len(frames), batch):
            chunk = range(start, min(start + batch, len(frames)))
            run = {"interleaved": 1, "blocks": BLOCK_FRAMES}.get(passes, len(chunk))
            for first in range(chunk.start, chunk.stop, run):
                block = range(first, min(first + run, chunk.stop))
                for step in (neuro_step, conv_step):
                    for i in block:
                        step(i)
            # The overlapped loop and the peer in passes of their own after the two modes':
            # right before the conventional step, the peer's flow and tasks slowed that
            # step's call (Middlebury Grove2, DIS-fast: inference ratio 0.87 with it there,
            # 1.00 without it), and the overlapped loop's work is of the same kind.
            for extra in (ovl_step, peer_step):
                for i in chunk:
                    extra(i)
            for queue in queues:
                queue.flush()
    neuro_engine.close()
    for engine in (ovl_engine, peer_engine):
        if engine is not None:
            engine.close()
    keep = [i for i, (n, c) in enumerate(zip(neuro_all, conv_all, strict=True))
            if n is not None and c is not None]
    neuro_res = [r for r in (neuro_all[i] for i in keep) if r is not None]
    conv_res = [r for r in (conv_all[i] for i in keep) if r is not None]
    processed = [given_all[i] for i in keep]
    cue_fractions = [roi_fraction(n.task_rois, frames[i].image.shape[:2])
                     for i, n in zip(keep, neuro_res, strict=True)]
    hot = _cue_only_ms(frames, engine_name, chip_url, encoder_params,
                       cue_settings=cue_settings)
    if not neuro_res:
        raise ConfigError("no frames left to measure after the warm-up")
    sn, sc = _mode_summary(neuro_res), _mode_summary(conv_res)
    # Interleaved, the two modes of a frame run back to back, so a per-frame ratio sees the
    # same machine load on both sides; its median is robust to the load spikes of a shared
    # machine (separate passes are seconds apart: load changes weigh more).
    inf_ratios = [n.inference_ms / c.inference_ms for n, c in zip(neuro_res, conv_res, strict=True)
                  if c.inference_ms > 0]
    proc_ratios = [n.processing_ms / c.processing_ms
                   for n, c in zip(neuro_res, conv_res, strict=True) if c.processing_ms > 0]
    inf_n = sum(r.inference_ms for r in neuro_res)
    inf_c = sum(r.inference_ms for r in conv_res)
    proc_n = sum(r.processing_ms for r in neuro_res)
    proc_c = sum(r.processing_ms for r in conv_res)
    recalls = [r.scores.get("recall") for r in neuro_res]
    known = [x for x in recalls if x is not None]
    fractions = [r.roi_fraction for r in neuro_res]
    epe_ratio = None
    if sn["epe_moving"] is not None and sc["epe_moving"]:
        epe_ratio = sn["epe_moving"] / sc["epe_moving"]
    conv_wall = [r.wall_ms for r in conv_res]
    extra: dict[str, Any] = {
        "wall_ms": {"conventional": sc["wall_ms"], "neuromorphic": sn["wall_ms"]},
        "processing_ratio_wall": _per_frame_ratio([r.wall_ms for r in neuro_res], conv_wall),
    }
    if overlap:
        ovl_res = [r for r in (ovl_all[i] for i in keep) if r is not None]
        so = _mode_summary(ovl_res)
        waits = [r.cue_wait_ms for r in ovl_res]
        extra.update({
            "cue_ms_overlapped": _median([r.cue_ms for r in ovl_res]),
            # The worker's CPU time in the stage: near its wall time, the stage itself is slow
            # (cold caches); well below, it waited for the GIL or for a core.
            "cue_cpu_ms_overlapped": _median([r.timings_ms.get("cue_cpu", 0.0) for r in ovl_res]),
            "cue_stages_ms_overlapped": {k: so["stages_ms"].get(k)
                                         for k in ("grid_encode", "chip", "cues")},
            "cue_wait_ms": _median(waits),
            "cue_wait_ms_p90": _quantile(waits, 0.9),
            "cue_wait_ms_max": max(waits),
            "processing_ratio_overlapped": _per_frame_ratio([r.wall_ms for r in ovl_res],
                                                            conv_wall),
            # Paired per frame with the in-line loop: the wall time the overlap saved, and how
            # much slower the main thread's own flow and tasks ran beside the worker. The
            # worker holds the GIL for most of the cue stage, so where the flow call is short
            # the main thread waits for the GIL on its way out of it: the cue stage then sits
            # on the critical path inside `inference`, not in `cue_wait_ms`.
            "overlap_wall_saved_ms": _median([a.wall_ms - b.wall_ms
                                              for a, b in zip(neuro_res, ovl_res, strict=True)]),
            "overlap_main_slowdown_ms": _median([
                (b.inference_ms + b.tasks_ms) - (a.inference_ms + a.tasks_ms)
                for a, b in zip(neuro_res, ovl_res, strict=True)]),
            "overlap_worker": "one Python thread (cue stage); flow and tasks on the main thread",
            # The same ROIs and scores as the in-line loop, frame by frame (the timings aside).
            "overlapped_same_results": all(
                a.rois == b.rois and a.boxes == b.boxes and a.scores == b.scores
                for a, b in zip(neuro_res, ovl_res, strict=True)),
            "neuromorphic_overlapped": so,
        })
        extra["wall_ms"]["neuromorphic_overlapped"] = so["wall_ms"]
    extra["peer"] = (_peer_summary([peer_all[i] for i in keep], conv_res) if peer_engine
                     else None)
    return {
        "camera_motion": camera_summary(neuro_res),
        "full_frame_share": sum(r.full_frame for r in neuro_res) / len(neuro_res),
        "cue_ms": _median([r.cue_ms for r in neuro_res]),
        "cue_stages_ms": {k: sn["stages_ms"].get(k) for k in ("grid_encode", "chip", "cues")},
        "cue_only_ms": hot,
        "roi_fraction": float(sum(fractions) / len(fractions)),
        "roi_fraction_median": _median(fractions),
        # What the flow engine was actually given (the ROI crops, grown to the engine's
        # minimum size), and the cue boxes themselves (tight box + task margin): the
        # inference ratio minus each says how much is crop growth and how much per-call cost.
        "processed_fraction": _median(processed),
        "cue_fraction": _median(cue_fractions),
        "inference_ratio_minus_roi_fraction": _diff(_median(inf_ratios), _median(fractions)),
        "inference_ratio_minus_processed": _diff(_median(inf_ratios), _median(processed)),
        "inference_ratio_minus_cue": _diff(_median(inf_ratios), _median(cue_fractions)),
        "recall": _mean(recalls),
        "recall_min": min(known) if known else None,
        "recall_pixels": _pixel_recall(neuro_res),
        "roi_precision": _mean([r.scores.get("roi_precision") for r in neuro_res]),
        "inference_ratio": _median(inf_ratios),
        "processing_ratio": _median(proc_ratios),
        "inference_ratio_of_sums": _ratio(inf_n, inf_c),
        "processing_ratio_of_sums": _ratio(proc_n, proc_c),
        "epe_ratio": epe_ratio,
        "frames_measured": len(neuro_res),
        "threads": cv2.getNumThreads(),
        "roi_workers": roi_workers,
        "passes": passes,
        "overlap": overlap,
        "conventional": sc,
        "neuromorphic": sn,
        **extra,
    }


def _peer_summary(results: list[FrameResult | None],
                  conv_res: list[FrameResult]) -> dict[str, Any]:
    """The software peer's row, on the frames the two modes kept (`conv_res`, same order)."""
    pairs = [(p, c) for p, c in zip(results, conv_res, strict=True) if p is not None]
    res = [p for p, _ in pairs]
    conv = [c for _, c in pairs]
    recalls = [r.scores.get("recall") for r in res]
    known = [x for x in recalls if x is not None]
    return {
        "method": PEER_METHOD,
        "cue_ms": _median([r.cue_ms for r in res]),
        "roi_fraction": _mean([r.roi_fraction for r in res]),
        "recall": _mean(recalls),
        "recall_min": min(known) if known else None,
        "recall_pixels": _pixel_recall(res),
        "roi_precision": _mean([r.scores.get("roi_precision") for r in res]),
        "inference_ratio": _per_frame_ratio([r.inference_ms for r in res],
                                            [c.inference_ms for c in conv]),
        "processing_ratio": _per_frame_ratio([r.processing_ms for r in res],
                                             [c.processing_ms for c in conv]),
        "frames_measured": len(res),
        "loop": _mode_summary(res) if res else None,
    }


def camera_summary(results: Sequence[FrameResult]) -> dict[str, Any]:
    """The camera's motion over the measured frames as the cue stage estimated it: the model
    most frames had ("static" when none moved), the median over frames of its median
    displacement (px; 0 for a still frame), and the share of frames it moved in."""
    models = [r.camera.model if r.camera is not None else "static" for r in results]
    moving = [m for m in models if m != "static"]
    model = max(set(moving), key=moving.count) if len(moving) * 2 > len(models) else "static"
    return {
        "model": model,
        "median_px": _median([r.camera.median_px() if r.camera is not None else 0.0
                              for r in results]),
        "moving_share": len(moving) / len(models) if models else None,
    }


def kernels() -> dict[str, str]:
    """Which parts of the cue stage ran compiled ("native") or in Python (and why)."""
    return {"cue_stage": cue_kernel.status(), "simulator": fgt_native.status()}


def run_bench(
    source: str,
    engines: Sequence[str],
    gt: str | None = None,
    chip_url: str = "sim://",
    frames: int | None = 30,
    threads: int | None = 1,
    roi_workers: int = 1,
    progress: bool = True,
    encoder_params: EncoderParams | None = None,
    passes: str = "interleaved",
    overlap: bool = False,
    cue_settings: Mapping[str, Any] | None = None,
    peer: bool = True,
    stride: int = 1,
) -> dict[str, Any]:
    """The whole benchmark as the JSON contract of `neuroflow-hil bench --json`; `peer=False`
    leaves out the software peer (each engine's `peer` is then null); `stride`: every
    stride-th frame of the source (`load_frames`)."""
    if not engines:
        raise ConfigError("name at least one flow engine")
    if passes not in PASSES:
        raise ConfigError(f"passes must be one of {', '.join(PASSES)}, got {passes!r}")
    # Fail on a bad engine name, chip or setting before any long work.
    probes = [make_engine(name) for name in engines]
    try:
        with open_chip(chip_url) as chip:
            array = list(chip.shape)
            if overlap:
                _open_second_chip(chip_url).close()
            data = load_frames(source, gt, frames, stride)
            # The settings against this chip and frame size (its pulse limits, the
            # calibration's pulse signs, the array against the frame).
            Pipeline(probes[0], chip=chip, encoder_params=encoder_params,
                     cue_settings=cue_settings, score=False).prepare(data[0].image.shape[:2])
    finally:
        for engine in probes:
            engine.close()
    if threads is not None:
        cv2.setNumThreads(int(threads))
    out: dict[str, Any] = {"source": source, "frames": len(data), "stride": stride,
                           "chip": chip_url,
                           "frame": list(data[0].image.shape[:2]),
                           "array": array, "threads": cv2.getNumThreads(), "passes": passes,
                           "overlap": overlap, "peer": peer, "kernels": kernels(),
                           "engines": {}}
    with tqdm(total=len(data) * len(engines), desc="bench", unit="frame", disable=not progress,
              leave=False, delay=1.0) as bar:
        for name in engines:
            bar.set_postfix_str(name)
            out["engines"][name] = bench_engine(data, name, chip_url, roi_workers, bar.update,
                                                encoder_params, passes, overlap,
                                                cue_settings, peer=peer)
    out["targets"] = engine_targets(out)
    return out


def _pct(v: float | None) -> float | None:
    return None if v is None else 100.0 * v


def _fmt(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def format_table(result: dict[str, Any]) -> str:
    """The benchmark as a text table like the paper's STable 2/3."""
    lines = [f"source {result['source']}  frames {result['frames']}"
             + (f" (every {result['stride']}th)" if result.get("stride", 1) > 1 else "")
             + f"  chip {result['chip']}  OpenCV threads {result['threads']}"
             + (f"  passes {result['passes']}" if result.get("passes", "interleaved") != "interleaved"
                else "")
             + ("  overlap on" if result.get("overlap") else "")]
    slow = {k: v for k, v in result.get("kernels", {}).items() if v != "native"}
    if slow:  # times from the Python code are not comparable with the compiled ones
        lines.append("not compiled here: " + "; ".join(f"{k} {v}" for k, v in slow.items()))
    head = (f"{'engine':<14}{'mode':<13}{'cue ms':>8}{'flow ms':>9}{'proc ms':>9}"
            f"{'ROI %':>7}{'recall':>8}{'EPE mov':>9}{'SSIM':>7}{'PA':>7}{'F':>7}{'IoU':>7}")
    lines += [head, "-" * len(head)]
    for name, e in result["engines"].items():
        for mode in ("conventional", "neuromorphic"):
            m = e[mode]
            neuro = mode == "neuromorphic"
            lines.append(
                f"{name:<14}{mode:<13}{_fmt(e['cue_ms'] if neuro else None):>8}"
                f"{_fmt(m['inference_ms'], '.2f'):>9}{_fmt(m['processing_ms'], '.2f'):>9}"
                f"{_fmt(100 * e['roi_fraction'] if neuro else 100.0, '.1f'):>7}"
                f"{_fmt(e['recall'] if neuro else None):>8}{_fmt(m['epe_moving']):>9}"
                f"{_fmt(m['ssim']):>7}{_fmt(m['pa']):>7}{_fmt(m.get('f_measure')):>7}"
                f"{_fmt(m['iou']):>7}"
            )
        lines.append(f"{'':<14}ratio neuromorphic/conventional: inference "
                     f"{_fmt(e['inference_ratio'])}, processing {_fmt(e['processing_ratio'])}; "
                     f"cue stage alone {_fmt(e['cue_only_ms'])} ms")
        lines.append(f"{'':<14}frame share given to the engine "
                     f"{_fmt(_pct(e.get('processed_fraction')), '.1f')}%, cue boxes "
                     f"{_fmt(_pct(e.get('cue_fraction')), '.1f')}%")
        p = e.get("peer")
        if p:
            lines.append(f"{'':<14}software peer ({p.get('method', PEER_METHOD)}): cue "
                         f"{_fmt(p['cue_ms'])} ms, ROI {_fmt(_pct(p['roi_fraction']), '.1f')} %, "
                         f"recall {_fmt(p['recall'])}, inference ratio "
                         f"{_fmt(p['inference_ratio'])}, processing ratio "
                         f"{_fmt(p['processing_ratio'])}")
        verdicts = result.get("targets", {}).get(name)
        if verdicts:
            lines.append(f"{'':<14}targets: {describe(verdicts)}")
        if e.get("overlap"):
            w = e["wall_ms"]
            lines.append(f"{'':<14}overlapped (cue stage on a Python worker thread): cue "
                         f"{_fmt(e['cue_ms_overlapped'])} ms in the worker (CPU "
                         f"{_fmt(e.get('cue_cpu_ms_overlapped'))}; in-line "
                         f"{_fmt(e['cue_ms'])}), main thread waited {_fmt(e['cue_wait_ms'])} "
                         f"ms (p90 {_fmt(e['cue_wait_ms_p90'])}, max {_fmt(e['cue_wait_ms_max'])})")
            lines.append(f"{'':<14}wall ms per frame: conventional "
                         f"{_fmt(w['conventional'], '.2f')}, neuromorphic in-line "
                         f"{_fmt(w['neuromorphic'], '.2f')}, overlapped "
                         f"{_fmt(w['neuromorphic_overlapped'], '.2f')}; processing ratio (wall) "
                         f"in-line {_fmt(e['processing_ratio_wall'])}, overlapped "
                         f"{_fmt(e['processing_ratio_overlapped'])}")
            lines.append(f"{'':<14}overlap saved {_fmt(e['overlap_wall_saved_ms'])} ms per frame; "
                         f"flow + tasks {_fmt(e['overlap_main_slowdown_ms'])} ms slower beside "
                         f"the worker (the GIL)")
    return "\n".join(lines)
