"""The conventional-vs-neuromorphic benchmark over the four synthetic scenes, with the targets.

Runs `neuroflow-hil bench` (the same code) on synthetic:vehicle, uav, pingpong and grasp for
each flow engine, plus each scene without its moving object (lighting drift, noise and sway
only) to count false ROIs, and prints one JSON document: the per-scene results and a summary
of the numbers the targets are about; each scene's text table (as `neuroflow-hil bench` prints
it) goes to stderr.

    .venv/bin/python scripts/bench_scenes.py [--frames 30] [--flow farneback,dis-fast,...]
        [--passes interleaved|blocks|separate] [--overlap] [--repeat N] [--out FILE]

The summary ends with `targets`: each of the benchmark targets with the measured value, its
limit and whether it is met. `--repeat N` runs the whole set N times in a row; the summary then
holds the median over the runs of every number and of every table of numbers per case (and
the lowest and highest of each case's ratios), the worst run's recall and false ROIs, the first
run's deeper tables (the overlap summary), `runs` each run's own summary, and `scenes` the last
run's per-scene results. `--out FILE` writes that whole document to FILE and prints only the
summary (`make bench` does this).

`--overlap` adds the overlapped neuromorphic loop (as `neuroflow-hil bench --overlap`: the
next frame's cue stage on one Python worker thread beside this frame's flow) and a summary of
the cue stage in-line and overlapped, the main thread's wait and the per-frame wall times.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.bench import PASSES, format_table, kernels, run_bench
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.pipeline import Pipeline
from neuroflow_hil.vision.sources import open_source
from neuroflow_hil.vision.synthetic import KINDS
from neuroflow_hil.vision.targets import suite_targets


def false_roi_frames(kind: str, frames: int, chip_url: str) -> int:
    """Frames (after the first two) with any ROI in the scene without its moving object."""
    n = 0
    with open_chip(chip_url) as chip, \
            open_source(f"synthetic:{kind}?objects=0&frames={frames}") as src:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip, tasks=(), score=False)
        for frame in src:
            res = pipe.step(frame)
            n += bool(frame.index >= 2 and res.rois)
    return n


def overlap_summary(rows: list[tuple[str, str, dict]]) -> dict:
    """The cue stage in-line and overlapped, the wait, wall times and both wall ratios."""

    def r3(x: float | None) -> float | None:
        return None if x is None else round(x, 3)

    per = {f"{k}/{n}": {
        "cue_ms": r3(e["cue_ms"]), "cue_ms_overlapped": r3(e["cue_ms_overlapped"]),
        "cue_wait_ms": r3(e["cue_wait_ms"]), "cue_wait_ms_p90": r3(e["cue_wait_ms_p90"]),
        "cue_wait_ms_max": r3(e["cue_wait_ms_max"]),
        "wall_ms": {m: r3(v) for m, v in e["wall_ms"].items()},
        "processing_ratio_wall": r3(e["processing_ratio_wall"]),
        "processing_ratio_overlapped": r3(e["processing_ratio_overlapped"]),
        "overlap_wall_saved_ms": r3(e["overlap_wall_saved_ms"]),
        "overlap_main_slowdown_ms": r3(e["overlap_main_slowdown_ms"]),
        "same_results": e["overlapped_same_results"]} for k, n, e in rows}
    vehicle = [e for k, _, e in rows if k == "vehicle"]
    return {
        "overlap_worker": rows[0][2]["overlap_worker"],
        "cue_ms_median_vehicle_overlapped": r3(statistics.median(
            e["cue_ms_overlapped"] for e in vehicle)) if vehicle else None,
        "cue_wait_ms_median_vehicle": r3(statistics.median(
            e["cue_wait_ms"] for e in vehicle)) if vehicle else None,
        "mean_processing_ratio_wall": r3(statistics.fmean(
            e["processing_ratio_wall"] for _, _, e in rows)),
        "mean_processing_ratio_overlapped": r3(statistics.fmean(
            e["processing_ratio_overlapped"] for _, _, e in rows)),
        "overlapped_same_results": all(e["overlapped_same_results"] for _, _, e in rows),
        "overlap": per,
    }


def _spread(values: list) -> object:
    """The median over runs of one summary entry (per key for a table of cases)."""
    first = values[0]
    if isinstance(first, bool):
        return all(values)
    if isinstance(first, (int, float)):
        return statistics.median(values)
    if isinstance(first, dict) and all(isinstance(v, (int, float)) for v in first.values()):
        return {k: statistics.median(v[k] for v in values) for k in first}
    return first


def combine(runs: list[dict]) -> dict:
    """Medians over repeated runs (recall and false ROIs: the worst run); each case's ratios
    also with their lowest and highest."""
    worst = ("min_recall_after_two_frames", "false_roi_frames_without_object")
    out = {k: _spread([r[k] for r in runs]) for k in runs[0]
           if not k.startswith("load_average") and k not in worst}
    # Recall and false ROIs: the worst run, not a median.
    out["min_recall_after_two_frames"] = min(r["min_recall_after_two_frames"] for r in runs)
    out["false_roi_frames_without_object"] = {
        k: max(r["false_roi_frames_without_object"][k] for r in runs)
        for k in runs[0]["false_roi_frames_without_object"]}
    out["load_average_at_start"] = [r["load_average_at_start"] for r in runs]
    out["repeats"] = len(runs)
    for key in ("inference_ratio_minus_roi_fraction", "inference_ratio_minus_processed_fraction"):
        out[f"{key}_range"] = {case: [min(r[key][case] for r in runs),
                                      max(r[key][case] for r in runs)] for case in runs[0][key]}
    return out


def run_once(args: argparse.Namespace, engines: list[str]) -> tuple[dict, dict]:
    """One pass over the four scenes: the summary and the per-scene results."""
    load_at_start = os.getloadavg()
    scenes = {}
    for kind in KINDS:
        scenes[kind] = run_bench(f"synthetic:{kind}", engines, chip_url=args.chip,
                                 frames=args.frames, threads=args.threads, progress=True,
                                 passes=args.passes, overlap=args.overlap)
        scenes[kind]["false_roi_frames_without_object"] = false_roi_frames(
            kind, args.frames, args.chip)
        # The table `neuroflow-hil bench` prints for the same run, on stderr.
        print(format_table(scenes[kind]), file=sys.stderr, flush=True)
    rows = [(k, name, e) for k, r in scenes.items() for name, e in r["engines"].items()]

    def mean(xs: list[float]) -> float:
        return float(statistics.fmean(xs))

    veh_fb = scenes["vehicle"]["engines"].get("farneback")
    summary = {
        # 1, 5 and 15 min load averages when the run started and ended (2 cores here).
        "load_average_at_start": [round(x, 2) for x in load_at_start],
        "load_average_at_end": [round(x, 2) for x in os.getloadavg()],
        "passes": args.passes,
        "threads": args.threads,
        "kernels": kernels(),
        "cue_ms_median_vehicle": veh_fb["cue_ms"] if veh_fb else None,
        "cue_only_ms_median_vehicle": veh_fb["cue_only_ms"] if veh_fb else None,
        "vehicle_farneback_inference_ratio": veh_fb["inference_ratio"] if veh_fb else None,
        "vehicle_farneback_epe_ratio": veh_fb["epe_ratio"] if veh_fb else None,
        "cue_stages_ms_vehicle": veh_fb["cue_stages_ms"] if veh_fb else None,
        "mean_processing_ratio": mean([e["processing_ratio"] for _, _, e in rows]),
        "mean_inference_ratio": mean([e["inference_ratio"] for _, _, e in rows]),
        "inference_ratio_minus_roi_fraction": {
            f"{k}/{n}": round(e["inference_ratio_minus_roi_fraction"], 3)
            for k, n, e in rows},
        "inference_ratio_minus_processed_fraction": {
            f"{k}/{n}": round(e["inference_ratio_minus_processed"], 3) for k, n, e in rows},
        "inference_ratio_minus_cue_fraction": {
            f"{k}/{n}": round(e["inference_ratio_minus_cue"], 3) for k, n, e in rows},
        "min_recall_after_two_frames": min(e["recall_min"] for _, _, e in rows),
        "false_roi_frames_without_object": {
            k: r["false_roi_frames_without_object"] for k, r in scenes.items()},
    }
    for mode in ("conventional", "neuromorphic"):
        for key in ("pa", "iou", "ssim", "epe_moving"):
            summary[f"mean_{key}_{mode}"] = mean([e[mode][key] for _, _, e in rows])
    if args.overlap:
        summary.update(overlap_summary(rows))
    return summary, scenes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--flow", default="farneback,dis-ultrafast,dis-fast,dis-medium")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--chip", default="sim://")
    ap.add_argument("--passes", choices=PASSES, default="interleaved",
                    help="as neuroflow-hil bench --passes")
    ap.add_argument("--overlap", action="store_true", help="as neuroflow-hil bench --overlap")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run the whole set this many times; the summary gives the medians")
    ap.add_argument("--out", type=Path, default=None,
                    help="write the whole JSON document here and print only the summary")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    engines = args.flow.split(",")
    runs = [run_once(args, engines) for _ in range(args.repeat)]
    summaries = [s for s, _ in runs]
    summary = summaries[0] if len(runs) == 1 else combine(summaries)
    summary["targets"] = suite_targets(summary)
    doc: dict = {"summary": summary}
    if len(runs) > 1:
        doc["runs"] = summaries
    doc["scenes"] = runs[-1][1]
    if args.out is None:
        print(json.dumps(doc, indent=2))
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"whole document in {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
