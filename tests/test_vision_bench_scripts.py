"""The benchmark scripts run end to end as subprocesses and print the JSON they promise (the
numbers themselves are measurements, not asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> dict:
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args],
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout)


def test_bench_cues_reports_each_stage_back_to_back_and_in_both_loops():
    data = _run("bench_cues.py", "--frames", "6", "--reps", "100", "--in-loop", "4")
    assert data["frame"] == [800, 800] and data["array"] == [4, 4] and data["mean_rois"] >= 1
    for part in (data, data["in_loop"], data["in_neuromorphic_loop"]):
        stages = [part[k] for k in ("grid_encode_us", "chip_step_us", "cues_us")]
        assert all(v > 0 for v in stages)
        assert part["cue_detection_us"] >= max(stages)
    assert data["in_loop"]["steps"] == data["in_neuromorphic_loop"]["steps"] == 4
    assert data["in_overlapped_loop"] is None and data["after_idle_gap_us"] is None


def test_bench_cues_overlap_reports_the_worker_stage_the_wait_and_wall_times():
    data = _run("bench_cues.py", "--frames", "6", "--reps", "20", "--in-loop", "4",
                "--overlap", "--idle-ms", "0.5,2", "--idle-steps", "3")
    assert set(data["after_idle_gap_us"]) == {"0.5", "2"}
    assert all(v > 0 for v in data["after_idle_gap_us"].values())
    inline, ovl = data["in_neuromorphic_loop"], data["in_overlapped_loop"]
    assert ovl["steps"] == inline["steps"] == 4 and ovl["worker"] == "one Python thread"
    stages = [ovl[k] for k in ("grid_encode_us", "chip_step_us", "cues_us")]
    assert all(v > 0 for v in stages) and ovl["cue_detection_us"] >= max(stages)
    assert 0 <= ovl["main_thread_wait_us"] <= ovl["main_thread_wait_us_max"]
    assert ovl["wall_us"] > ovl["main_thread_wait_us"] and inline["wall_us"] > 0


def test_bench_scenes_summarises_the_four_scenes():
    data = _run("bench_scenes.py", "--frames", "5", "--flow", "dis-ultrafast",
                "--passes", "separate")
    summary = data["summary"]
    assert set(data["scenes"]) == {"vehicle", "uav", "pingpong", "grasp"}
    assert summary["passes"] == "separate"
    assert summary["min_recall_after_two_frames"] >= 0.99
    assert summary["false_roi_frames_without_object"] == {k: 0 for k in data["scenes"]}
    assert 0 < summary["mean_processing_ratio"] < 1
    assert "overlap" not in summary


def test_bench_scenes_overlap_summary():
    data = _run("bench_scenes.py", "--frames", "5", "--flow", "dis-ultrafast", "--overlap")
    summary = data["summary"]
    assert summary["overlapped_same_results"] is True
    assert set(summary["overlap"]) == {f"{k}/dis-ultrafast" for k in data["scenes"]}
    for row in summary["overlap"].values():
        assert set(row["wall_ms"]) == {"conventional", "neuromorphic", "neuromorphic_overlapped"}
        assert row["cue_ms"] > 0 and row["cue_ms_overlapped"] > 0
        assert 0 <= row["cue_wait_ms"] <= row["cue_wait_ms_max"]
    assert 0 < summary["mean_processing_ratio_overlapped"] < 1


def test_bench_scenes_repeats_give_medians_ranges_and_a_verdict_per_target():
    data = _run("bench_scenes.py", "--frames", "5", "--flow", "farneback", "--repeat", "2")
    summary, runs = data["summary"], data["runs"]
    assert summary["repeats"] == len(runs) == 2 and len(summary["load_average_at_start"]) == 2
    for case, (low, high) in summary["inference_ratio_minus_roi_fraction_range"].items():
        each = [r["inference_ratio_minus_roi_fraction"][case] for r in runs]
        assert (low, high) == (min(each), max(each))
        assert summary["inference_ratio_minus_roi_fraction"][case] == sum(each) / 2
    assert summary["mean_processing_ratio"] == (
        runs[0]["mean_processing_ratio"] + runs[1]["mean_processing_ratio"]) / 2
    targets = summary["targets"]
    # Accuracy and recall do not depend on timing: the same in both runs, and met.
    assert targets["recall_after_two_frames"] == {"value": 1.0, "limit": 0.99, "met": True}
    assert targets["no_false_rois"]["met"] is True
    assert targets["vehicle_farneback_epe_ratio"]["value"] == runs[0]["vehicle_farneback_epe_ratio"]
    above = targets["inference_ratio_above_roi_fraction"]
    # uav (160 x 160) reported without a bound; Farneback against the ROI area (0.02), DIS
    # against its crops (0.05)
    assert set(above["met"]) == {c for c in summary["inference_ratio_minus_roi_fraction"]
                                 if not c.startswith("uav/")}
    assert above["all_met"] == all(above["met"].values())
    for case, met in above["met"].items():
        if case.endswith("/farneback"):
            assert met == (summary["inference_ratio_minus_roi_fraction"][case] <= 0.02)
        else:
            assert met == (summary["inference_ratio_minus_processed_fraction"][case] <= 0.05)


def test_bench_scenes_multithreaded_dis_is_reported_but_not_bound():
    data = _run("bench_scenes.py", "--frames", "4", "--flow", "farneback,dis-ultrafast",
                "--threads", "2")
    above = data["summary"]["targets"]["inference_ratio_above_roi_fraction"]
    assert sorted(above["not_bound"]) == sorted(
        [f"{k}/dis-ultrafast" for k in data["scenes"]] + ["uav/farneback"])
    assert set(above["met"]) == {f"{k}/farneback" for k in data["scenes"] if k != "uav"}


def test_bench_scenes_out_writes_the_whole_document_and_prints_the_summary(tmp_path: Path):
    target = tmp_path / "deep" / "scenes.json"
    summary = _run("bench_scenes.py", "--frames", "4", "--flow", "dis-ultrafast",
                   "--out", str(target))
    whole = json.loads(target.read_text())
    assert whole["summary"] == summary and set(whole["scenes"]) == {
        "vehicle", "uav", "pingpong", "grasp"}
    assert "targets" in summary
