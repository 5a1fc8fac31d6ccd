"""The benchmark's targets: their limits, and a verdict (value, limit, met) for each.

`engine_targets` judges one `neuroflow-hil bench` result engine by engine: the cue stage on an
800 x 800 frame and a 4 x 4 array, the inference ratio against the share of the frame the
engine was given (Farneback: the ROI area; DIS: its crops, which it grows to its scales), recall
where there is ground truth, and on `synthetic:vehicle` Farneback's inference and EPE ratios.
On a 160 x 160 frame (`synthetic:uav`) OpenCV's cost per call sets the intercept: the ratio is
reported there without a bound.
`suite_targets` judges a run over the four synthetic scenes (`scripts/bench_scenes.py`): the
targets that are means over scenes and engines, and the scenes without their moving object.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: Cue detection, median ms per frame, on an 800 x 800 frame and a 4 x 4 array.
CUE_MS_MAX = 0.2
CUE_FRAME, CUE_ARRAY = (800, 800), (4, 4)
#: Farneback on `synthetic:vehicle` (4 x 4): inference ratio, and EPE on moving pixels
#: against the full-frame EPE.
VEHICLE_RATIO_MAX, EPE_RATIO_MAX = 0.13, 1.05
#: Whole-processing ratio, averaged over the four scenes and the engines.
PROCESSING_RATIO_MAX = 0.20
#: Share of the ground truth's moving pixels inside the ROIs, in every frame after the first two.
RECALL_MIN = 0.99
#: How far the inference ratio may lie above the ROI area fraction (Farneback at any thread
#: count), and above the share of the frame in DIS's crops (DIS on one thread; on more threads
#: it is to get as close as it can).
ABOVE_AREA_MAX = 0.02
ABOVE_PROCESSED_MAX = 0.05
#: Frames on which the per-call cost sets the ratio's intercept: reported without a bound.
UNBOUND_FRAMES = {(160, 160)}


def verdict(value: Any, limit: float, at_most: bool = True) -> dict[str, Any]:
    """`met` is None when the value was not measured."""
    met = None if value is None else bool(value <= limit if at_most else value >= limit)
    return {"value": value, "limit": limit, "met": met}


def ratio_bound(engine: str, threads: int, frame: tuple[int, ...]) -> tuple[str, float | None]:
    """The inference-ratio target of an engine: (the verdict's key, its limit or None)."""
    if engine == "farneback":
        key, limit = "inference_ratio_above_roi_fraction", ABOVE_AREA_MAX
    else:
        key, limit = "inference_ratio_above_processed", ABOVE_PROCESSED_MAX if threads == 1 \
            else None
    return key, None if tuple(frame) in UNBOUND_FRAMES else limit


def engine_targets(result: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Per engine of a `run_bench` result, the targets that one source can show."""
    out: dict[str, dict[str, Any]] = {}
    frame, array = tuple(result.get("frame", ())), tuple(result.get("array", ()))
    vehicle = str(result["source"]).split("?")[0] == "synthetic:vehicle" and array == CUE_ARRAY
    for name, e in result["engines"].items():
        t: dict[str, Any] = {}
        if frame == CUE_FRAME and array == CUE_ARRAY:
            t["cue_ms"] = verdict(e["cue_ms"], CUE_MS_MAX)
        key, limit = ratio_bound(name, int(result["threads"]), frame)
        above = e["inference_ratio_minus_roi_fraction" if key.endswith("roi_fraction")
                  else "inference_ratio_minus_processed"]
        t[key] = {"value": above, "limit": None, "met": None} if limit is None \
            else verdict(above, limit)
        if e.get("recall_min") is not None:
            t["recall_min"] = verdict(e["recall_min"], RECALL_MIN, at_most=False)
        if vehicle and name == "farneback":
            t["vehicle_inference_ratio"] = verdict(e["inference_ratio"], VEHICLE_RATIO_MAX)
            t["vehicle_epe_ratio"] = verdict(e["epe_ratio"], EPE_RATIO_MAX)
        out[name] = t
    return out


def suite_targets(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The targets over the four synthetic scenes, from `scripts/bench_scenes.py`'s summary."""
    frames = {"uav": (160, 160)}  # the suite's one small scene
    bound_met, cases = {}, summary["inference_ratio_minus_roi_fraction"]
    for case in cases:
        scene, engine = case.split("/")
        key, limit = ratio_bound(engine, int(summary["threads"]), frames.get(scene, ()))
        values = summary["inference_ratio_minus_roi_fraction" if key.endswith("roi_fraction")
                         else "inference_ratio_minus_processed_fraction"]
        if limit is not None:
            bound_met[case] = verdict(values[case], limit)["met"]
    false_rois = summary["false_roi_frames_without_object"]
    return {
        "cue_ms_vehicle": verdict(summary["cue_ms_median_vehicle"], CUE_MS_MAX),
        "vehicle_farneback_inference_ratio": verdict(
            summary["vehicle_farneback_inference_ratio"], VEHICLE_RATIO_MAX),
        "vehicle_farneback_epe_ratio": verdict(summary["vehicle_farneback_epe_ratio"],
                                               EPE_RATIO_MAX),
        "mean_processing_ratio": verdict(summary["mean_processing_ratio"],
                                         PROCESSING_RATIO_MAX),
        "pa_at_least_conventional": verdict(summary["mean_pa_neuromorphic"],
                                            summary["mean_pa_conventional"], at_most=False),
        "iou_at_least_conventional": verdict(summary["mean_iou_neuromorphic"],
                                             summary["mean_iou_conventional"], at_most=False),
        "recall_after_two_frames": verdict(summary["min_recall_after_two_frames"], RECALL_MIN,
                                           at_most=False),
        "no_false_rois": {"value": false_rois, "limit": 0, "met": not any(false_rois.values())},
        "inference_ratio_above_roi_fraction": {
            "limit": ABOVE_AREA_MAX,
            "limit_dis_processed": ABOVE_PROCESSED_MAX,
            "met": bound_met,
            "all_met": all(bound_met.values()),
            "not_bound": sorted(set(cases) - set(bound_met)),
        },
    }


#: What each verdict measures, its comparison and unit (the limit comes from the verdict).
_LABELS = {
    "cue_ms": ("cue", "<=", " ms"),
    "inference_ratio_above_roi_fraction": ("inference ratio - ROI share", "<=", ""),
    "inference_ratio_above_processed": ("inference ratio - crop share", "<=", ""),
    "recall_min": ("recall", ">=", ""),
    "vehicle_inference_ratio": ("inference ratio", "<=", ""),
    "vehicle_epe_ratio": ("EPE ratio", "<=", ""),
}


def describe(targets: Mapping[str, Any]) -> str:
    """One engine's verdicts as one line of text."""
    parts = []
    for key, t in targets.items():
        name, op, unit = _LABELS[key]
        value, limit = t["value"], t["limit"]
        if limit is None:  # reported, with no limit to meet
            label, state = name, "(no bound)"
        else:
            label = f"{name} {op} {limit:g}{unit}"
            state = {True: "met", False: "NOT met", None: "not measured"}[t["met"]]
        signed = key.startswith("inference_ratio_above")
        shown = "-" if value is None else f"{value:+.3f}" if signed else f"{value:.3f}"
        parts.append(f"{label}: {shown} {state}")
    return "; ".join(parts)
