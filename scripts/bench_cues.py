"""Median cost of cue detection (frame -> grid -> Eq. 1-3 -> chip step -> Eq. 4 -> ROIs).

Frames are pre-rendered and cycled so every step reads frames that are not hot in the cache,
as a camera's would be. Prints JSON: per-stage and total medians in microseconds, back to back
("isolated") and, with `--in-loop N`, for N steps that each follow a full-frame Farneback call
on the same pair as in `neuroflow-hil bench` ("in_loop"), and N steps of the neuromorphic loop
alone (`Pipeline.step` without scoring: the previous frame's ROI flow and tasks ran in
between, no full-frame work; "in_neuromorphic_loop", engine `--loop-flow`). With `--overlap`,
also N steps of the same loop overlapped ("in_overlapped_loop": `vision.overlap`, the next
frame's cue stage on one Python worker thread beside this frame's flow and tasks; the stage as
timed in the worker, the main thread's wait for it and the wall time per frame), the two loops
alternating cycle by cycle over the frames in one run so load hits them alike. `--idle-ms`
adds the stage back to back with an idle gap (a sleep) before each step ("after_idle_gap_us").

    .venv/bin/python scripts/bench_cues.py [--source synthetic:vehicle] [--chip sim://] [--threads 1]
        [--overlap]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Iterable
from time import perf_counter

import cv2

from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.bench import kernels
from neuroflow_hil.vision.cues import CueDetector, CueParams
from neuroflow_hil.vision.encoder import Encoder
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.overlap import OverlappedPipeline
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.readout import TemporalArray
from neuroflow_hil.vision.sources import open_source


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default="synthetic:vehicle")
    ap.add_argument("--chip", default="sim://")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--reps", type=int, default=1000)
    ap.add_argument("--in-loop", type=int, default=100, metavar="N",
                    help="steps measured after a full-frame Farneback call each (0: none)")
    ap.add_argument("--loop-flow", default="dis-fast",
                    help="flow engine of the neuromorphic-loop measurement")
    ap.add_argument("--threads", type=int, default=1,
                    help="OpenCV threads (as neuroflow-hil bench; waking a second one costs "
                         "more than these small calls on a busy machine)")
    ap.add_argument("--overlap", action="store_true",
                    help="also the neuromorphic loop overlapped (cue stage on a worker thread)")
    ap.add_argument("--idle-ms", type=lambda v: [float(x) for x in v.split(",") if x],
                    default=[], metavar="G1,G2,...",
                    help="also the stage back to back after an idle gap (sleep) of each length")
    ap.add_argument("--idle-steps", type=int, default=60, help="steps per idle gap")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    sources = list(open_source(args.source, max_frames=args.frames))
    frames = [f.image for f in sources]
    with open_chip(args.chip) as chip:
        enc = Encoder(frames[0].shape, chip.shape, vmax_abs=chip.limits.vgs_max_abs_v)
        arr = TemporalArray(chip, enc)
        arr.calibrate()
        det = CueDetector(enc.grid, CueParams(pad_px=16, min_side_px=256))
        flow = make_engine("farneback")

        def run(reps: int, between: bool, idle_s: float = 0.0) -> tuple[list[float], ...]:
            t_enc, t_chip, t_cue, total, n_rois = [], [], [], [], []
            for k in range(reps):
                i = 1 + k % (len(frames) - 1)
                a, b = frames[i - 1], frames[i]
                if between:
                    flow.calc(a, b)
                if idle_s:
                    time.sleep(idle_s)
                t0 = perf_counter()
                e = enc.encode(a, b)
                t1 = perf_counter()
                currents = arr.read(e.pulses)
                t2 = perf_counter()
                _, rois, _ = det.detect_currents(currents, arr.threshold_a, e.absdiff, e.row_step,
                                                 e.common_mode, e.speck_boxes)
                t3 = perf_counter()
                t_enc.append(t1 - t0)
                t_chip.append(t2 - t1)
                t_cue.append(t3 - t2)
                total.append(t3 - t0)
                n_rois.append(len(rois))
            return t_enc, t_chip, t_cue, total, n_rois

        t_enc, t_chip, t_cue, total, n_rois = run(args.reps, False)
        loop = run(args.in_loop, True) if args.in_loop > 0 else None
        # Nothing of ours runs in the gap, yet the stage slows down with its length: what
        # the machine does meanwhile (other jobs, other guests) replaces the caches.
        after_idle = {f"{g:g}": round(statistics.median(run(args.idle_steps, False, g / 1e3)[3])
                                      * 1e6, 1) for g in args.idle_ms}
    keys = ("grid_encode", "chip", "cues", "cue", "cpu", "wait", "wall")
    loops = {"inline": {k: [] for k in keys}, "overlapped": {k: [] for k in keys}}
    if args.in_loop > 0:
        with open_chip(args.chip) as chip2, open_chip(args.chip) as chip3:
            inline = Pipeline(make_engine(args.loop_flow), chip=chip2, score=False)
            ovl = Pipeline(make_engine(args.loop_flow), chip=chip3, score=False)

            def cycle(name: str) -> None:
                pipe = inline if name == "inline" else ovl
                pipe.reset()  # a new cycle: do not pair the last frame with the first
                results: Iterable[FrameResult] = (
                    OverlappedPipeline(pipe).run(sources) if name == "overlapped"
                    else (pipe.step(f) for f in sources))
                for f, res in zip(sources, results, strict=True):
                    if res.primed and f.index >= 2:
                        rec = loops[name]
                        for key in ("grid_encode", "chip", "cues"):
                            rec[key].append(res.timings_ms[key] / 1e3)
                        rec["cue"].append(res.cue_ms / 1e3)
                        rec["wait"].append(res.cue_wait_ms / 1e3)
                        rec["cpu"].append(res.timings_ms.get("cue_cpu", 0.0) / 1e3)
                        rec["wall"].append(res.wall_ms / 1e3)

            names = ("inline", "overlapped") if args.overlap else ("inline",)
            while min(len(loops[n]["cue"]) for n in names) < args.in_loop:
                for name in names:
                    cycle(name)
    neuro_loop = {k: v[: args.in_loop] for k, v in loops["inline"].items()}
    ovl_loop = {k: v[: args.in_loop] for k, v in loops["overlapped"].items()}

    def us(xs: list[float]) -> float:
        return round(statistics.median(xs) * 1e6, 1)

    # On a shared machine other jobs only ever add time: the lowest median of blocks of 100
    # steps is the stage's own cost more closely than the overall median.
    blocks = [total[i : i + 100] for i in range(0, len(total) - 99, 100)]

    in_loop = None
    if loop is not None:
        in_loop = {"steps": args.in_loop, "grid_encode_us": us(loop[0]),
                   "chip_step_us": us(loop[1]), "cues_us": us(loop[2]),
                   "cue_detection_us": us(loop[3])}
    in_neuro = None
    if neuro_loop["cue"]:
        in_neuro = {"steps": len(neuro_loop["cue"]), "flow": args.loop_flow,
                    "grid_encode_us": us(neuro_loop["grid_encode"]),
                    "chip_step_us": us(neuro_loop["chip"]), "cues_us": us(neuro_loop["cues"]),
                    "cue_detection_us": us(neuro_loop["cue"]), "wall_us": us(neuro_loop["wall"])}
    in_ovl = None
    if ovl_loop["cue"]:
        in_ovl = {"steps": len(ovl_loop["cue"]), "flow": args.loop_flow,
                  "worker": "one Python thread",
                  "grid_encode_us": us(ovl_loop["grid_encode"]),
                  "chip_step_us": us(ovl_loop["chip"]), "cues_us": us(ovl_loop["cues"]),
                  "cue_detection_us": us(ovl_loop["cue"]), "cue_cpu_us": us(ovl_loop["cpu"]),
                  "main_thread_wait_us": us(ovl_loop["wait"]),
                  "main_thread_wait_us_max": round(max(ovl_loop["wait"]) * 1e6, 1),
                  "wall_us": us(ovl_loop["wall"])}
    print(json.dumps({
        "source": args.source, "chip": args.chip, "frame": list(frames[0].shape),
        "threads": cv2.getNumThreads(),
        "array": list(chip.shape), "reps": args.reps,
        "kernels": kernels(),
        "grid_encode_us": us(t_enc), "chip_step_us": us(t_chip), "cues_us": us(t_cue),
        "cue_detection_us": us(total),
        "cue_detection_us_best_block_of_100": min(us(b) for b in blocks) if blocks else None,
        "mean_rois": sum(n_rois) / len(n_rois),
        "in_loop": in_loop,
        "in_neuromorphic_loop": in_neuro,
        "in_overlapped_loop": in_ovl,
        "after_idle_gap_us": after_idle or None,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }, indent=2))


if __name__ == "__main__":
    main()
