"""The software peer (`vision.peer`): host-only frame differencing with the chip's ROI rules,
and its row in `neuroflow-hil bench`."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from neuroflow_hil.cli import cli
from neuroflow_hil.vision import metrics
from neuroflow_hil.vision.cues import CueParams, Roi
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.frames import Frame, GroundTruth
from neuroflow_hil.vision.peer import FrameDifferencePeer, PeerPipeline, join_close

H, W = 240, 320
SQUARE = 30  # px
PEER_KEYS = {"cue_ms", "roi_fraction", "recall", "inference_ratio", "processing_ratio"}


def _background(seed: int = 0) -> np.ndarray:
    """A textured grey background (band-limited noise around mid grey)."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0), 3.0)
    return 110 + 20 * tex / tex.std()


def _noisy(img: np.ndarray, rng: np.random.Generator, sigma: float = 2.0) -> np.ndarray:
    return np.clip(img + sigma * rng.standard_normal(img.shape), 0, 255).astype(np.uint8)


def _square_pair(x0: int = 120, y0: int = 100, dx: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Two frames: a bright square at x0 and at x0 + dx over the same background, each with
    its own sensor noise."""
    rng = np.random.default_rng(1)
    bg = _background()
    frames = []
    for x in (x0, x0 + dx):
        img = bg.copy()
        img[y0 : y0 + SQUARE, x : x + SQUARE] = 200.0
        frames.append(_noisy(img, rng))
    return frames[0], frames[1]


def _covers(rois: list[Roi], box: Roi) -> bool:
    return any(r.x0 <= box.x0 and r.y0 <= box.y0 and box.x1 <= r.x1 and box.y1 <= r.y1
               for r in rois)


@pytest.mark.parametrize("engine", ["farneback", "dis-fast"])
def test_peer_finds_a_moving_square_and_applies_the_chips_roi_rules(engine):
    a, b = _square_pair()
    eng = make_engine(engine)
    peer = FrameDifferencePeer.for_engine(eng, (H, W))
    got = peer.detect(a, b)
    both = Roi(120, 100, 126 + SQUARE, 100 + SQUARE)  # the square at t-1 and at t
    assert got.cue_ms > 0 and got.threshold >= peer.params.min_level
    # One object, one box: it spans what changed (the square's leading and trailing bands,
    # joined), within a pixel of where the square was and went.
    assert len(got.boxes) == 1
    box = got.boxes[0]
    assert abs(box.x0 - both.x0) <= 1 and abs(box.x1 - both.x1) <= 1
    assert abs(box.y0 - both.y0) <= 1 and abs(box.y1 - both.y1) <= 1
    # The chip's rules from box to ROI: the tasks' box is the box plus task_pad_px, the flow
    # ROI the box plus the engine's padding, grown to the engine's minimum sides.
    cp = peer.cue_params
    assert cp.pad_px == eng.min_pad_px and cp.task_pad_px == CueParams().task_pad_px
    assert cp.min_side_px == eng.min_side_for((H, W))
    assert cp.min_long_side_px == eng.min_long_side_for((H, W))
    assert got.task_rois == [box.padded(cp.task_pad_px, W, H)]
    assert len(got.rois) == 1 and _covers(got.rois, box.padded(cp.pad_px, W, H))
    roi = got.rois[0]
    assert min(roi.width, roi.height) >= cp.min_side_px
    assert max(roi.width, roi.height) >= cp.min_long_side_px
    # The moving pixels of both frames lie in the ROI (the recall the bench reports).
    truth = np.zeros((H, W), bool)
    truth[both.slices()] = True
    assert metrics.roi_recall(truth, got.rois) == 1.0


def test_peer_finds_nothing_where_only_sensor_noise_differs():
    rng = np.random.default_rng(2)
    bg = _background(3)
    peer = FrameDifferencePeer.for_engine(make_engine("dis-fast"), (H, W))
    for sigma in (1.0, 2.0, 4.0):
        got = peer.detect(_noisy(bg, rng, sigma), _noisy(bg, rng, sigma))
        assert got.rois == [] and got.task_rois == [] and got.boxes == []
    # A global brightness step (lighting) with noise moves the threshold along.
    got = peer.detect(_noisy(bg, rng), _noisy(bg + 6.0, rng))
    assert got.rois == [] and got.threshold > 6.0 + peer.params.min_level


def test_peer_follows_the_cue_settings_and_joins_fragments_as_the_chip_does():
    a, b = _square_pair()
    eng = make_engine("dis-fast")
    wide = FrameDifferencePeer.for_engine(eng, (H, W), cue_settings={"pad_px": 48,
                                                                     "task_pad_px": 0})
    assert wide.cue_params.pad_px == 48
    got = wide.detect(a, b)
    assert got.task_rois == got.boxes
    # Boxes at most split_gap_px apart on both axes are one object (cues._join_close's rule).
    first = Roi(0, 0, 10, 10)
    assert join_close([first, Roi(58, 0, 70, 10)], 48) == [Roi(0, 0, 70, 10)]
    assert len(join_close([first, Roi(59, 0, 70, 10)], 48)) == 2
    assert len(join_close([first, Roi(58, 59, 70, 70)], 48)) == 2


def test_peer_pipeline_runs_the_flow_and_tasks_in_its_rois_and_scores_them():
    a, b = _square_pair()
    mask = np.zeros((H, W), bool)
    mask[100 : 100 + SQUARE, 120 : 120 + SQUARE] = True
    moved = np.roll(mask, 6, axis=1)
    frames = [Frame(0, a, gt=GroundTruth(mask=mask)), Frame(1, b, gt=GroundTruth(mask=moved))]
    pipe = PeerPipeline(make_engine("farneback"))
    assert not pipe.step(frames[0]).primed
    res = pipe.step(frames[1])
    assert res.primed and res.mode == "neuromorphic" and res.rois
    assert set(res.timings_ms) >= {"cues", "inference", "prediction", "segmentation",
                                   "tracking", "wall"}
    assert res.cue_ms == res.timings_ms["cues"] > 0
    assert res.flow is not None and not res.flow[~metrics.roi_cover((H, W), res.rois)].any()
    assert res.scores["recall"] == 1.0 and 0 < res.scores["roi_precision"] < 1
    assert res.scores["pa"] is not None and res.mask is not None


def _bench(*extra: str) -> dict:
    res = CliRunner().invoke(cli, ["bench", "--source", "synthetic:vehicle", "--frames", "6",
                                   "--flow", "dis-ultrafast", "--json", *extra])
    assert res.exit_code == 0, res.output
    return json.loads(res.output)


def test_bench_reports_the_peer_beside_the_chip_and_no_peer_leaves_it_null():
    on, off = _bench(), _bench("--no-peer")
    assert on["peer"] is True and off["peer"] is False
    e, plain = on["engines"]["dis-ultrafast"], off["engines"]["dis-ultrafast"]
    p = e["peer"]
    assert set(p) >= PEER_KEYS and p["method"] == "frame differencing"
    assert p["cue_ms"] > 0 and 0 < p["roi_fraction"] < 0.5
    assert 0.99 <= p["recall"] <= 1.0 and 0 < p["recall_min"] <= p["recall"]
    assert 0 < p["inference_ratio"] < 1 and 0 < p["processing_ratio"] < 1
    assert p["frames_measured"] == e["frames_measured"]
    assert p["loop"]["inference_ms"] > 0 and p["loop"]["epe_moving"] is not None
    # --no-peer: the same keys, the peer null; the chip's ROIs and scores do not change.
    assert plain["peer"] is None and set(plain) == set(e)
    for key in ("roi_fraction", "recall", "recall_min", "roi_precision", "cue_fraction"):
        assert plain[key] == e[key]
    for key in ("epe_moving", "ssim", "pa", "iou"):
        assert plain["neuromorphic"][key] == e["neuromorphic"][key]
    text = CliRunner().invoke(cli, ["bench", "--source", "synthetic:vehicle", "--frames", "4",
                                    "--flow", "dis-ultrafast"])
    assert text.exit_code == 0, text.output
    assert "software peer (frame differencing): cue " in text.output
    assert "inference ratio" in text.output and "processing ratio" in text.output
    quiet = CliRunner().invoke(cli, ["bench", "--source", "synthetic:vehicle", "--frames", "4",
                                     "--flow", "dis-ultrafast", "--no-peer"])
    assert quiet.exit_code == 0 and "software peer" not in quiet.output


@pytest.mark.parametrize("passes", ["interleaved", "blocks", "separate"])
def test_neither_mode_runs_right_after_the_peers_or_the_overlapped_loops_work(monkeypatch,
                                                                              passes):
    """The peer and the overlapped loop run in passes of their own after the two modes'
    frames: right before the conventional step, the peer's flow and tasks slowed that call
    (Middlebury Grove2, DIS-fast: inference ratio 0.87 against 1.00 without the peer). The
    real calls run; they are only logged, by the pipeline making them, in the order the
    benchmark makes them."""
    from neuroflow_hil.vision import bench
    from neuroflow_hil.vision.pipeline import Pipeline

    order: list[object] = []
    flow_and_tasks, peer_step = Pipeline.flow_and_tasks, PeerPipeline.step

    def logged(self, *args, **kwargs):
        order.append(self)
        return flow_and_tasks(self, *args, **kwargs)

    def peer_logged(self, frame):
        order.append("peer")
        return peer_step(self, frame)

    monkeypatch.setattr(Pipeline, "flow_and_tasks", logged)
    monkeypatch.setattr(PeerPipeline, "step", peer_logged)
    frames = bench.load_frames("synthetic:vehicle", None, 12)
    bench.bench_engine(frames, "dis-ultrafast", passes=passes, overlap=True)
    modes = {id(p): p.mode for p in order if p != "peer"}
    conv = [p for p in order if p != "peer" and p.mode == "conventional"]
    neuro = [p for p in order if p != "peer" and p.mode == "neuromorphic"]
    assert len(conv) == 11 and len(neuro) == 22 and order.count("peer") == 12
    inline = neuro[0]  # the in-line loop's first flow comes before the overlapped loop's
    role = ["peer" if p == "peer" else "overlapped" if modes[id(p)] == "neuromorphic"
            and p is not inline else modes[id(p)] for p in order]
    after = [b for a, b in zip(role[:-1], role[1:], strict=True)
             if a in ("peer", "overlapped") and b in ("neuromorphic", "conventional")]
    # only the next batch's first step may follow those passes, and batches are long
    assert len(after) <= 12 // bench.batch_frames(frames[0].image.shape[:2])
