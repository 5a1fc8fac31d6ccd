"""The whole loop end to end, once per kind of frame source, through the CLI where it counts.

A camera is the one source that cannot exist on a CI machine: `camera:N` is exercised up to
OpenCV's VideoCapture (a clear error when there is no device); the code after the capture is
the same as for a video file, which runs here on the real traffic video.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from neuroflow_hil.cli import cli
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.bench import load_frames
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.pipeline import Pipeline
from neuroflow_hil.vision.sources import open_source
from neuroflow_hil.vision.synthetic import KINDS

MODE_KEYS = {"inference_ms", "processing_ms", "epe_moving", "epe_all", "fl_all", "ssim", "pa",
             "pa_background", "seg_precision", "seg_recall", "f_measure", "iou"}
ENGINE_KEYS = {"cue_ms", "roi_fraction", "recall", "recall_min", "roi_precision",
               "inference_ratio", "processing_ratio", "conventional", "neuromorphic"}


def _run(spec: str, engine: str = "dis-ultrafast", frames: int | None = None):
    out = []
    with open_chip("sim://?seed=2") as chip, open_source(spec, max_frames=frames) as src:
        pipe = Pipeline(make_engine(engine), chip=chip)
        for frame in src:
            out.append((frame, pipe.step(frame)))
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_synthetic_scene_recall_after_two_frames(kind):
    for frame, res in _run(f"synthetic:{kind}?frames=8&seed=4"):
        if frame.index < 2:
            continue
        assert res.rois, f"{kind} frame {frame.index}: no ROI"
        assert res.scores["recall"] >= 0.99, f"{kind} frame {frame.index}"
        assert res.roi_fraction < 0.7
        assert res.flow.shape == (*frame.shape, 2)


@pytest.mark.parametrize("kind", KINDS)
def test_drift_and_noise_alone_give_no_roi(kind):
    # objects=0: the same scene with only lighting drift, sensor noise and background sway.
    results = _run(f"synthetic:{kind}?frames=8&objects=0&seed=5&drift=0.004&noise=3")
    assert all(not res.rois for _, res in results)


@pytest.mark.parametrize("spec", ["synthetic:vehicle?objects=2&frames=24",
                                  "synthetic:pingpong?objects=3&frames=34"])
def test_several_objects_get_their_own_rois(spec):
    # Pingpong frame 31 puts a ball in the same component as the net post, whose swaying
    # edges change far more pixels per column than the ball: the ball must still count.
    apart = 0
    for frame, res in _run(spec, engine="dis-ultrafast"):
        if frame.index < 2:
            continue
        assert res.scores["recall"] >= 0.99, f"frame {frame.index}"
        apart += len(res.task_rois) >= 2
    assert apart >= 10


@pytest.mark.parametrize("rows,cols", [(8, 8), (3, 5)])
def test_any_array_size(rows, cols):
    with open_chip(f"sim://?rows={rows}&cols={cols}&seed=1") as chip, \
            open_source("synthetic:vehicle?frames=6&seed=2") as src:
        pipe = Pipeline(make_engine("dis-fast"), chip=chip, tasks=())
        results = [pipe.step(f) for f in src]
    for res in results[2:]:
        assert res.chip.active.shape == (rows, cols) and 0 < res.chip.active.sum() < rows * cols
        assert res.scores["recall"] >= 0.99 and res.roi_fraction < 0.2


def test_encoder_settings_from_the_command_line():
    res = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--frames", "4",
                                   "--flow", "dis-ultrafast", "--json",
                                   "--encoder", "vth=1.5,width_s=2e-4,row_step=1"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["encoder"] == "vth=1.5,width_s=2e-4,row_step=1"
    for bad in ("vth", "speed=3", "vth=fast"):
        r = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--encoder", bad])
        assert r.exit_code == 2 and r.output.startswith("error:"), r.output
    # Pulses beyond the board limit are clipped by the encoder and refused by the driver.
    # Checked against the chip before the first frame runs: no progress bar, one line.
    r = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--frames", "3",
                                 "--encoder", "width_s=5"])
    assert r.exit_code == 2 and r.output.startswith("error: pulse width") and "width" in r.output
    assert r.output.count("\n") == 1, r.output


def test_cue_settings_from_the_command_line():
    """`--cues` changes the cue parameters over the engine's defaults: a longer minimum crop
    side gives DIS a larger crop (more scales) and the engine a larger share of the frame."""
    args = ["bench", "--source", "synthetic:vehicle", "--frames", "5", "--flow", "dis-fast",
            "--json"]
    runs = {}
    for cues in ("", "min_long_side_px=384,tighten=true"):
        res = CliRunner().invoke(cli, [*args, "--cues", cues])
        assert res.exit_code == 0, res.output
        runs[cues] = json.loads(res.output)
    wide = runs["min_long_side_px=384,tighten=true"]
    assert wide["cues"] == "min_long_side_px=384,tighten=true" and "cues" not in runs[""]
    a, b = runs[""]["engines"]["dis-fast"], wide["engines"]["dis-fast"]
    assert b["processed_fraction"] > 1.3 * a["processed_fraction"]
    assert b["recall_min"] == a["recall_min"] == 1.0
    for bad, says in (("bogus=1", "KEY=VALUE"), ("pad_px=x", "integer"),
                      ("tighten=maybe", "true or false"), ("connectivity=5", "4 or 8"),
                      ("pad_px=-5", "non-negative")):
        r = CliRunner().invoke(cli, [*args, "--cues", bad])
        assert r.exit_code == 2 and r.output.startswith("error:") and says in r.output, r.output


def test_synthetic_is_deterministic():
    a = [f.image for f in open_source("synthetic:uav?frames=3&seed=9")]
    b = [f.image for f in open_source("synthetic:uav?frames=3&seed=9")]
    c = [f.image for f in open_source("synthetic:uav?frames=3&seed=10")]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[2], c[2])


def test_traffic_video_end_to_end(fixture_data, tmp_path):
    video = str(fixture_data / "videos" / "traffic_highway_cut.avi")
    results = _run(video, engine="farneback", frames=10)
    assert len(results) == 10 and results[0][0].shape == (240, 320)
    with_roi = [res for _, res in results[2:] if res.rois]
    assert with_roi, "moving cars must raise ROIs"
    # ROIs under the frame, or (Farneback's crops need 128 px sides on this 320 x 240 frame)
    # the one full-frame call the break-even rule makes when the crops would cost as much
    assert all(0 < r.roi_fraction < 1 or (r.full_frame and r.roi_fraction == 1) for r in with_roi)
    assert any(r.roi_fraction < 1 for r in with_roi)
    assert any(np.abs(r.flow).max() > 0.5 for r in with_roi)
    out = tmp_path / "demo"
    res = CliRunner().invoke(cli, ["demo", "--source", video, "--out", str(out), "--frames", "6"])
    assert res.exit_code == 0, res.output
    cap = cv2.VideoCapture(str(out / "demo.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 6
    assert len((out / "frames.jsonl").read_text().splitlines()) == 6
    assert json.loads((out / "summary.json").read_text())["frames"] == 6


def test_middlebury_folder_bench_with_flo_truth(fixture_data):
    _bench_middlebury(fixture_data / "middlebury" / "RubberWhale", explicit_gt=False)


@pytest.mark.parametrize("seq", ["Dimetrodon", "Grove2", "Grove3", "Hydrangea", "RubberWhale",
                                 "Urban2", "Urban3", "Venus"])
def test_middlebury_optional_sequences(optional_data, seq):
    _bench_middlebury(optional_data(f"middlebury/{seq}"), explicit_gt=True)


def _bench_middlebury(folder, explicit_gt):
    gt = ["--gt", str(folder / "flow10.flo")] if explicit_gt else []  # explicit or found
    res = CliRunner().invoke(cli, ["bench", "--source", str(folder), "--flow", "dis-fast",
                                   "--json", *gt])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["frames"] == 2
    e = data["engines"]["dis-fast"]
    assert set(e) >= ENGINE_KEYS and set(e["conventional"]) >= MODE_KEYS
    conv, neuro = e["conventional"]["epe_moving"], e["neuromorphic"]["epe_moving"]
    assert conv is not None and conv < 2.0  # DIS on real Middlebury motion
    assert neuro is not None and neuro >= 0
    assert e["conventional"]["pa"] is None  # no masks in a Middlebury folder


def test_image_folder_with_mask_truth(tmp_path):
    frames_dir, masks_dir = tmp_path / "frames", tmp_path / "masks"
    frames_dir.mkdir()
    masks_dir.mkdir()
    for f in open_source("synthetic:grasp?frames=6&seed=3"):
        cv2.imwrite(str(frames_dir / f"f{f.index:03d}.png"), f.image)
        cv2.imwrite(str(masks_dir / f"m{f.index:03d}.png"), f.gt.mask.astype(np.uint8) * 255)
    res = CliRunner().invoke(cli, ["bench", "--source", str(frames_dir), "--gt", str(masks_dir),
                                   "--flow", "dis-ultrafast", "--frames", "6", "--json"])
    assert res.exit_code == 0, res.output
    e = json.loads(res.output)["engines"]["dis-ultrafast"]
    assert e["recall"] >= 0.99
    for mode in ("conventional", "neuromorphic"):
        assert e[mode]["pa"] > 0.9 and e[mode]["iou"] is not None
        assert e[mode]["epe_moving"] is None  # masks only, no flow truth


def test_stride_takes_every_nth_frame_and_keeps_only_the_truth_that_still_holds():
    """`--stride 3`: frames 0, 3, 6, ... (the object moves three times as far between them);
    their masks still hold, the flow truth (frame to next frame) does not and is left out."""
    plain = load_frames("synthetic:vehicle", None, 7)
    strided = load_frames("synthetic:vehicle", None, 7, stride=3)
    assert [f.index for f in strided] == [0, 3, 6, 9, 12, 15, 18]
    assert all(f.gt.flow is None and f.gt.mask is not None for f in strided)
    assert np.array_equal(strided[1].gt.mask, load_frames("synthetic:vehicle", None, 4)[3].gt.mask)
    assert all(f.gt.flow is not None for f in plain)
    res = CliRunner().invoke(cli, ["bench", "--source", "synthetic:vehicle", "--frames", "6",
                                   "--stride", "3", "--flow", "dis-ultrafast", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    e = out["engines"]["dis-ultrafast"]
    assert out["stride"] == 3 and out["frames"] == 6
    assert e["recall"] >= 0.99 and e["neuromorphic"]["epe_moving"] is None
    assert e["neuromorphic"]["f_measure"] is not None
    short = CliRunner().invoke(cli, ["bench", "--source", "synthetic:vehicle?frames=5",
                                     "--stride", "5"])
    assert short.exit_code == 2 and "gave 1 frame" in short.output


def test_video_with_mask_truth(tmp_path):
    video, masks_dir = tmp_path / "clip.avi", tmp_path / "masks"
    masks_dir.mkdir()
    writer = None
    for f in open_source("synthetic:uav?frames=8&seed=6"):
        if writer is None:
            writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0,
                                     (f.shape[1], f.shape[0]), isColor=False)
        writer.write(f.image)
        cv2.imwrite(str(masks_dir / f"{f.index:04d}.png"), f.gt.mask.astype(np.uint8) * 255)
    writer.release()
    res = CliRunner().invoke(cli, ["bench", "--source", str(video), "--gt", str(masks_dir),
                                   "--flow", "farneback", "--frames", "8", "--json"])
    assert res.exit_code == 0, res.output
    e = json.loads(res.output)["engines"]["farneback"]
    assert e["recall"] >= 0.99 and e["conventional"]["pa"] > 0.9
    assert e["neuromorphic"]["iou"] is not None and e["conventional"]["epe_moving"] is None
    bad = CliRunner().invoke(cli, ["bench", "--source", str(video), "--gt", str(video)])
    assert bad.exit_code == 2 and bad.output.startswith("error:")


def test_contrib_engines_need_opencv_contrib():
    from neuroflow_hil.vision.flow import available_engines, contrib_available

    if contrib_available():
        assert {"tvl1", "deepflow"} <= set(available_engines())
        assert make_engine("tvl1").name == "tvl1"
    else:
        assert "tvl1" not in available_engines()
        res = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--flow", "tvl1"])
        assert res.exit_code == 2 and "opencv-contrib" in res.output


def test_bench_json_contract_on_synthetic():
    res = CliRunner().invoke(cli, ["bench", "--source", "synthetic:pingpong?seed=1",
                                   "--frames", "6", "--flow", "dis-ultrafast,farneback",
                                   "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["source"] == "synthetic:pingpong?seed=1" and data["frames"] == 6
    assert set(data["engines"]) == {"dis-ultrafast", "farneback"}
    # CI builds the compiled cue stage and simulator step: the benchmark says it used them
    assert data["kernels"] == {"cue_stage": "native", "simulator": "native"}
    for e in data["engines"].values():
        assert set(e) >= ENGINE_KEYS
        for mode in ("conventional", "neuromorphic"):
            assert set(e[mode]) >= MODE_KEYS
            assert all(e[mode][k] is not None for k in MODE_KEYS)
        assert 0 < e["roi_fraction"] < 0.5 and e["recall_min"] >= 0.99
        # The engine is given the ROI crops (DIS's grown by < 4 px to sides it scales
        # exactly); the cue boxes lie inside them.
        assert e["roi_fraction_median"] <= e["processed_fraction"]
        assert e["processed_fraction"] <= e["roi_fraction_median"] * 1.05
        assert 0 < e["cue_fraction"] <= e["processed_fraction"]
        # Times are reported, not asserted (scripts/bench_*.py measure them).
        assert all(e[k] > 0 for k in ("cue_ms", "cue_only_ms", "inference_ratio",
                                      "processing_ratio"))
    text = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--frames", "4",
                                    "--flow", "dis-ultrafast"])
    assert text.exit_code == 0 and "ratio neuromorphic/conventional" in text.output


@pytest.fixture
def opencv_threads_restored():
    """`bench --threads` sets OpenCV's thread count for the process: put it back after."""
    before = cv2.getNumThreads()
    yield
    cv2.setNumThreads(before)


def test_bench_judges_each_engine_against_the_targets_that_apply_to_its_source(
        opencv_threads_restored: None) -> None:
    """The verdicts follow the values and the issue's limits; which targets apply depends on
    the frame, the array, the scene and the thread count."""
    def bench(*args: str) -> dict:
        res = CliRunner().invoke(cli, ["bench", "--frames", "5", "--json", *args])
        assert res.exit_code == 0, res.output
        return json.loads(res.output)

    vehicle = bench("--source", "synthetic:vehicle", "--flow", "farneback,dis-ultrafast")
    assert vehicle["frame"] == [800, 800] and vehicle["array"] == [4, 4]
    for name, t in vehicle["targets"].items():
        e = vehicle["engines"][name]
        assert t["cue_ms"] == {"value": e["cue_ms"], "limit": 0.2, "met": e["cue_ms"] <= 0.2}
        if name == "farneback":  # against the ROI area
            above = t["inference_ratio_above_roi_fraction"]
            want, limit = e["inference_ratio"] - e["roi_fraction_median"], 0.02
        else:  # DIS: against the share of the frame in its crops
            above = t["inference_ratio_above_processed"]
            want, limit = e["inference_ratio"] - e["processed_fraction"], 0.05
        assert above["value"] == pytest.approx(want)
        assert above["limit"] == limit and above["met"] == (above["value"] <= limit)
        assert t["recall_min"]["met"] is True  # recall does not depend on timing
    fb = vehicle["targets"]["farneback"]
    assert fb["vehicle_epe_ratio"]["limit"] == 1.05 and fb["vehicle_epe_ratio"]["met"] is True
    assert fb["vehicle_inference_ratio"]["value"] == vehicle["engines"]["farneback"][
        "inference_ratio"]
    assert "vehicle_epe_ratio" not in vehicle["targets"]["dis-ultrafast"]

    # 160 x 160: no cue-stage target; two threads: DIS reported against the area, not bound.
    uav = bench("--source", "synthetic:uav", "--flow", "farneback,dis-ultrafast",
                "--threads", "2")
    assert uav["frame"] == [160, 160]
    assert all("cue_ms" not in t and "vehicle_epe_ratio" not in t
               for t in uav["targets"].values())
    # on 160 x 160 the per-call cost sets the intercept: reported, for every engine, unbound
    assert uav["targets"]["dis-ultrafast"]["inference_ratio_above_processed"]["met"] is None
    assert uav["targets"]["farneback"]["inference_ratio_above_roi_fraction"]["limit"] is None

    text = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--frames", "4",
                                    "--flow", "dis-ultrafast", "--threads", "2"]).output
    assert "targets: inference ratio - crop share: " in text and "(no bound)" in text
    assert "recall >= 0.99: 1.000 met" in text


def test_bench_pass_kinds_change_timing_only():
    """Each mode in its own loop (or in blocks of frames) computes exactly what the
    interleaved run computes: the same ROIs and scores, only the times differ."""
    args = ["bench", "--source", "synthetic:uav?seed=2", "--frames", "6", "--flow",
            "farneback", "--json"]
    runs = {}
    for passes in ("interleaved", "blocks", "separate"):
        res = CliRunner().invoke(cli, [*args, "--passes", passes])
        assert res.exit_code == 0, res.output
        runs[passes] = json.loads(res.output)
        assert runs[passes]["passes"] == passes
    a = runs["interleaved"]["engines"]["farneback"]
    for other in ("blocks", "separate"):
        b = runs[other]["engines"]["farneback"]
        for key in ("roi_fraction", "recall", "processed_fraction", "cue_fraction"):
            assert a[key] == b[key]
        for mode in ("conventional", "neuromorphic"):
            for key in ("epe_moving", "ssim", "pa", "iou"):
                assert a[mode][key] == b[mode][key]


def test_bench_overlap_keeps_every_key_and_adds_the_overlapped_loop():
    """`--overlap` runs the neuromorphic mode a second time through the overlapped loop: the
    same ROIs and scores, the in-line cue time kept beside the worker's."""
    args = ["bench", "--source", "synthetic:grasp?seed=3", "--frames", "6", "--flow",
            "dis-ultrafast", "--json"]
    runs = {}
    for extra in ([], ["--overlap"]):
        res = CliRunner().invoke(cli, [*args, *extra])
        assert res.exit_code == 0, res.output
        runs[bool(extra)] = json.loads(res.output)
    plain, ovl = (runs[k]["engines"]["dis-ultrafast"] for k in (False, True))
    assert runs[True]["overlap"] is True and ovl["overlap"] is True
    assert set(ovl) >= set(plain) | {"cue_ms_overlapped", "cue_wait_ms", "cue_wait_ms_p90",
                                     "cue_wait_ms_max", "processing_ratio_overlapped",
                                     "overlap_wall_saved_ms", "overlap_main_slowdown_ms",
                                     "cue_cpu_ms_overlapped"}
    assert "cue_ms_overlapped" not in plain and plain["overlap"] is False
    assert set(ovl["wall_ms"]) == {"conventional", "neuromorphic", "neuromorphic_overlapped"}
    assert set(plain["wall_ms"]) == {"conventional", "neuromorphic"}
    assert ovl["overlapped_same_results"] is True
    for key in ("roi_fraction", "recall", "processed_fraction", "cue_fraction"):
        assert ovl[key] == plain[key]
    for key in ("epe_moving", "ssim", "pa", "iou"):
        assert ovl["neuromorphic_overlapped"][key] == ovl["neuromorphic"][key] \
            == plain["neuromorphic"][key]
    assert set(ovl["cue_stages_ms_overlapped"]) == {"grid_encode", "chip", "cues"}
    assert ovl["cue_ms"] > 0 and ovl["cue_ms_overlapped"] > 0
    assert 0 <= ovl["cue_wait_ms"] <= ovl["cue_wait_ms_max"]
    text = CliRunner().invoke(cli, [*args[:-1], "--overlap"])
    assert text.exit_code == 0, text.output
    assert "overlap on" in text.output and "Python worker thread" in text.output
    assert "wall ms per frame: conventional" in text.output


def test_bench_overlap_on_a_chip_that_opens_once_is_a_one_line_error(monkeypatch):
    """A real board can be opened only once; none is attached here, so the registry's opener
    stands in for one (a simulator that refuses a second open while the first is held)."""
    import neuroflow_hil.vision.bench as bench_mod
    from neuroflow_hil.driver.errors import ChipConnectionError

    held = []

    def open_once(url):
        chip = open_chip(url)
        if any(not c.closed for c in held):
            chip.close()
            raise ChipConnectionError(f"{url}: device busy")
        held.append(chip)
        return chip

    monkeypatch.setattr(bench_mod, "open_chip", open_once)
    res = CliRunner().invoke(cli, ["bench", "--source", "synthetic:uav", "--frames", "4",
                                   "--flow", "dis-ultrafast", "--overlap"])
    assert res.exit_code == 2
    # Found before any frame is read (no progress bar yet), as one line.
    assert res.output.startswith("error: the overlapped loop needs a second chip of sim://")
    assert len(res.output.strip().splitlines()) == 1
    assert held and all(c.closed for c in held)


def test_demo_default_scene(tmp_path):
    res = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path), "--frames", "5"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["source"] == "synthetic:vehicle" and summary["frames_with_roi"] >= 3
    assert summary["recall"] >= 0.99


def test_demo_takes_the_encoder_and_cue_settings(tmp_path):
    fractions = {}
    for cues in ("", "min_long_side_px=384"):
        out = tmp_path / (cues or "default")
        res = CliRunner().invoke(cli, ["demo", "--out", str(out), "--frames", "6", "--flow",
                                       "dis-fast", "--encoder", "vth=1.0", "--cues", cues])
        assert res.exit_code == 0, res.output
        fractions[cues] = json.loads((out / "summary.json").read_text())["roi_fraction_median"]
    assert fractions["min_long_side_px=384"] > 1.3 * fractions[""]


@pytest.mark.parametrize(
    "args",
    [
        ["bench", "--source", "camera:7", "--frames", "3"],
        ["bench", "--source", "synthetic:boat"],
        ["bench", "--source", "no/such/file.avi"],
        ["bench", "--source", "synthetic:uav?speed=3"],
        ["bench", "--source", "synthetic:uav", "--flow", "farneback,warp9"],
        ["bench", "--source", "synthetic:uav", "--chip", "nope://"],
        ["demo", "--source", "synthetic:uav", "--flow", "tvl1x"],
        ["demo", "--source", "synthetic:uav", "--cues", "pad_px=wide"],
        ["demo", "--source", "synthetic:uav", "--encoder", "vth"],
    ],
)
def test_user_mistakes_are_one_line_errors(args):
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:")
