"""`scripts/bench_real.py` and `scripts/bench_arrays.py` run end to end as subprocesses, on a
data folder laid out from the committed real cuts (tests/data) and on a synthetic scene; the
JSON and tables they promise are checked, not the measured numbers."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CUTS = ROOT / "tests" / "data"
MIDDLEBURY = "middlebury/RubberWhale"
CDNET = "real/cdnet_highway_train"


def _run(script: str, *args: str, env: dict[str, str] | None = None,
         check: bool = True) -> subprocess.CompletedProcess[str]:
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args],
                         capture_output=True, text=True, timeout=120, check=False,
                         env={**os.environ, **(env or {})})
    if check and out.returncode != 0:
        raise AssertionError(f"{script} exited {out.returncode}:\n{out.stderr[-3000:]}")
    return out


@pytest.fixture(scope="module")
def data_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder as bench_real.py expects it, from the committed cuts."""
    root = tmp_path_factory.mktemp("data")
    shutil.copytree(CUTS / "middlebury" / "RubberWhale", root / MIDDLEBURY)
    for part in ("input", "groundtruth"):
        shutil.copytree(CUTS / "cdnet_highway" / part, root / CDNET / part)
    return root


def test_bench_real_runs_every_sequence_of_the_data_folder(data_folder: Path, tmp_path: Path):
    whole = tmp_path / "deep" / "real.json"
    out = _run("bench_real.py", "--data", str(data_folder), "--frames", "4", "--out", str(whole))
    summary = json.loads(out.stdout)
    seqs = summary["sequences"]
    assert set(seqs) == {MIDDLEBURY, CDNET} and summary["data"] == str(data_folder)
    for per_engine in seqs.values():
        assert set(per_engine) == {"farneback", "dis-fast"}
    for e in seqs[MIDDLEBURY].values():  # a pair with its flow: EPE, no masks
        assert e["frames"] == 2 and e["frame"] == [388, 584]
        assert all(v is not None for v in e["epe_moving"].values())
        assert e["pa"] == {"conventional": None, "neuromorphic": None}
        assert e["pa_background"] is None and 0 <= e["recall"] <= 1
    for e in seqs[CDNET].values():  # CDnet labels: masks, no flow
        assert e["frames"] == 4 and e["frame"] == [240, 320]
        assert e["epe_moving"] == {"conventional": None, "neuromorphic": None}
        assert all(0 <= e[k][m] <= 1 for k in ("f_measure", "pa", "iou")
                   for m in ("conventional", "neuromorphic"))
        assert 0 <= e["pa_background"] <= 1 and 0 < e["roi_fraction"] <= 1
        assert e["inference_ratio"] > 0 and e["processing_ratio"] > 0
    # The table: a row per sequence and engine, unknown scores as "-".
    table = [line for line in out.stderr.splitlines()
             if line.startswith(("sequence ", "middlebury/", "real/"))]
    head = table[0].split()
    for col in ("cue", "ROI", "recall", "rec", "px", "prec", "inf", "proc", "EPE", "F", "PA", "bg",
                "IoU", "peer"):
        assert col in head
    rows = [line.split() for line in table[1:]]
    assert sorted((r[0], r[1]) for r in rows) == sorted(
        (s, e) for s in (MIDDLEBURY, CDNET) for e in ("farneback", "dis-fast"))
    assert all(len(r) == 2 + 20 for r in rows)  # sequence, engine and a value per column
    for e in seqs[CDNET].values():  # the pixels' recall is in the summary as in the table
        assert e["recall_min"] <= e["recall_pixels"] <= 1
    peer = [e.get("peer") for per_engine in seqs.values() for e in per_engine.values()]
    if any(peer):  # the software peer's row, where the bench runs one
        assert all(0 < p["roi_fraction"] <= 1 and p["processing_ratio"] > 0 for p in peer)
    # --out: the summary and every full result.
    doc = json.loads(whole.read_text())
    assert doc["summary"] == summary
    assert doc["sequences"][CDNET]["gt"].endswith("groundtruth")
    assert doc["sequences"][MIDDLEBURY]["engines"]["dis-fast"]["neuromorphic"]["epe_moving"] > 0


def test_bench_real_only_and_command_line_sequences(data_folder: Path):
    clip = CUTS / "videos" / "traffic_highway_cut.avi"
    out = _run("bench_real.py", "--data", str(data_folder), "--frames", "3", "--flow",
               "dis-ultrafast", "--only", "RubberWhale", str(clip),
               str(CUTS / "cdnet_highway" / "input"))
    seqs = json.loads(out.stdout)["sequences"]
    # --only keeps one sequence of the folder; the given ones always run, named by their
    # layout (a CDnet input folder by its sequence folder, its labels found beside it).
    assert set(seqs) == {MIDDLEBURY, "traffic_highway_cut", "cdnet_highway"}
    assert seqs["cdnet_highway"]["dis-ultrafast"]["pa_background"] is not None
    video = seqs["traffic_highway_cut"]["dis-ultrafast"]
    assert video["frames"] == 3 and video["recall"] is None and video["pa"]["neuromorphic"] is None


def test_bench_real_given_paths_without_a_data_folder():
    out = _run("bench_real.py", "--frames", "3", "--flow", "dis-ultrafast",
               str(CUTS / "middlebury" / "RubberWhale"), env={"NEUROFLOW_DATA": ""})
    summary = json.loads(out.stdout)
    assert summary["data"] is None and set(summary["sequences"]) == {"RubberWhale"}
    # A Middlebury folder brings its flow10.flo.
    assert summary["sequences"]["RubberWhale"]["dis-ultrafast"]["epe_all"]["neuromorphic"] > 0


def test_bench_real_with_nothing_to_run_is_a_one_line_error(tmp_path: Path):
    out = _run("bench_real.py", env={"NEUROFLOW_DATA": ""}, check=False)
    assert out.returncode == 2 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "error" in out.stderr
    out = _run("bench_real.py", "--data", str(tmp_path), "--only", "nothing", check=False)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1


def test_bench_arrays_reports_each_size_both_cue_stages_and_plots(tmp_path: Path):
    plot, whole = tmp_path / "fig" / "arrays.png", tmp_path / "arrays.json"
    out = _run("bench_arrays.py", "--sizes", "4,8", "--frames", "4", "--no-real", "--scenes",
               "uav", "--plot", str(plot), "--out", str(whole))
    summary = json.loads(out.stdout)
    assert summary["sizes"] == [4, 8] and summary["engine"] == "dis-fast"
    assert set(summary["scenes"]) == {"uav"} and "errors" not in summary
    uav = summary["scenes"]["uav"]
    assert set(uav) == {"chip_alone", "tightened"}
    for variant in uav.values():
        assert set(variant) == {"4x4", "8x8"}
        for case in variant.values():
            assert case["frames"] == 4 and 0 < case["roi_fraction"] <= 1
            assert 0 <= case["recall_min"] <= case["recall"] <= 1
            assert case["inference_ratio"] > 0 and case["cue_ms"] > 0
    runs = json.loads(whole.read_text())["runs"]["uav"]
    assert runs["chip_alone"]["8x8"]["array"] == [8, 8]
    assert runs["chip_alone"]["8x8"]["chip"] == "sim://?rows=8&cols=8"
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = [line.split() for line in out.stderr.splitlines() if line.startswith("uav")]
    assert [r[:2] for r in rows] == [["uav", "4x4"], ["uav", "8x8"]]
    assert all(len(r) == 12 for r in rows)  # scene, array, five numbers per cue stage


def test_bench_arrays_reports_an_array_larger_than_the_frame(tmp_path: Path):
    out = _run("bench_arrays.py", "--sizes", "4,200", "--frames", "3", "--no-real", "--scenes",
               "uav", check=False)
    assert out.returncode == 1
    summary = json.loads(out.stdout)
    assert set(summary["scenes"]["uav"]["tightened"]) == {"4x4"}
    assert set(summary["errors"]) == {"uav 200x200 chip_alone", "uav 200x200 tightened"}
    assert "smaller than the 200x200 array" in summary["errors"]["uav 200x200 tightened"]
