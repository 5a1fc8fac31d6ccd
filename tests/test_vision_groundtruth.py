"""Ground-truth readers (CDnet, DAVIS, KITTI, masks paired with frames) and the scores that
honour what the truth leaves out, each checked against values worked out by hand."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from neuroflow_hil.cli import cli
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision import metrics
from neuroflow_hil.vision.bench import _pixel_recall
from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.frames import Frame, GroundTruth
from neuroflow_hil.vision.groundtruth import open_truth, pair_files, roi_truth
from neuroflow_hil.vision.middlebury import write_flo
from neuroflow_hil.vision.pipeline import FrameResult, Pipeline
from neuroflow_hil.vision.sources import open_source

H, W = 6, 8


def _frames(folder: Path, names: list[str], shape: tuple[int, int] = (H, W)) -> Path:
    folder.mkdir(parents=True)
    for k, name in enumerate(names):
        cv2.imwrite(str(folder / name), np.full(shape, 10 * k, np.uint8))
    return folder


def _truths(spec: Path, frames: Path) -> list[GroundTruth | None]:
    with open_source(str(frames), gt=str(spec)) as src:
        return [f.gt for f in src]


# ----- CDnet ---------------------------------------------------------------------------------
def _cdnet_labels() -> np.ndarray:
    labels = np.zeros((H, W), np.uint8)
    labels[0, :] = 50  # shadow: static
    labels[1, :2] = 85  # outside the region of interest: left out
    labels[2:5, 2:7] = 255  # a 3 x 5 moving car ...
    labels[2, 2] = 170  # ... with an unknown boundary pixel: left out
    return labels


def test_cdnet_folder_all_five_labels(tmp_path):
    frames = _frames(tmp_path / "input", ["in000007.jpg", "in000008.jpg"])
    gt_dir = tmp_path / "groundtruth"
    gt_dir.mkdir()
    labels = _cdnet_labels()
    cv2.imwrite(str(gt_dir / "gt000007.png"), cv2.merge([labels] * 3))  # CDnet stores RGB
    cv2.imwrite(str(gt_dir / "gt000008.png"), labels)
    assert open_truth(gt_dir, sorted(frames.iterdir())).kind == "cdnet"
    for gt in _truths(gt_dir, frames):
        assert gt is not None and gt.flow is None
        np.testing.assert_array_equal(gt.mask, labels == 255)
        excluded = np.zeros((H, W), bool)
        excluded[1, :2] = True
        excluded[2, 2] = True
        np.testing.assert_array_equal(gt.mask_valid, ~excluded)
        assert gt.mask_valid.sum() == H * W - 3
        assert gt.boxes == []  # 14 moving pixels: below the 20 px an object box needs


def test_cdnet_told_by_its_labels_or_its_names(tmp_path):
    frames = sorted(_frames(tmp_path / "f", ["a1.png", "a2.png"]).iterdir())
    labels = _cdnet_labels()
    by_labels, by_name, plain = (tmp_path / d for d in ("labels", "groundtruth", "plain"))
    for d in (by_labels, by_name, plain):
        d.mkdir()
    for k in (1, 2):
        cv2.imwrite(str(by_labels / f"m{k}.png"), labels)  # 50/85/170: only CDnet has them
        cv2.imwrite(str(by_name / f"m{k}.png"), (labels == 255).astype(np.uint8) * 255)
        cv2.imwrite(str(plain / f"m{k}.png"), (labels == 255).astype(np.uint8) * 255)
    assert open_truth(by_labels, frames).kind == "cdnet"
    assert open_truth(by_name, frames).kind == "cdnet"
    assert open_truth(plain, frames).kind == "mask"
    # named like CDnet but holding other labels (0/1 masks): plain masks, nonzero moving
    ones = tmp_path / "ones" / "groundtruth"
    ones.mkdir(parents=True)
    for k in (1, 2):
        cv2.imwrite(str(ones / f"gt{k}.png"), (labels == 255).astype(np.uint8))
    assert open_truth(ones, frames).kind == "mask"
    np.testing.assert_array_equal(_truths(ones, tmp_path / "f")[0].mask, labels == 255)


def test_cdnet_file_with_a_foreign_label_is_one_clear_error(tmp_path):
    # CDnet is told from the first, middle and last files; every file is checked when read
    frames = _frames(tmp_path / "input", [f"in{k}.png" for k in range(5)])
    bad = tmp_path / "groundtruth"
    bad.mkdir()
    labels = _cdnet_labels()
    for k in range(5):
        cv2.imwrite(str(bad / f"gt{k}.png"), labels)
    labels[5, 7] = 7
    cv2.imwrite(str(bad / "gt1.png"), labels)
    assert open_truth(bad, sorted(frames.iterdir())).kind == "cdnet"
    with pytest.raises(ConfigError, match=r"gt1\.png holds labels \[7\]"):
        _truths(bad, frames)


# ----- DAVIS ---------------------------------------------------------------------------------
def _palette_png(path: Path, index: np.ndarray, colors: list[tuple[int, int, int]]) -> None:
    img = Image.frombytes("P", (index.shape[1], index.shape[0]), index.astype(np.uint8).tobytes())
    img.putpalette([c for rgb in colors for c in rgb] + [0] * (768 - 3 * len(colors)))
    img.save(path)


def test_davis_annotations_palette_and_binary(tmp_path):
    frames = _frames(tmp_path / "JPEGImages" / "480p" / "bear", ["00000.jpg", "00001.jpg"])
    ann = tmp_path / "Annotations" / "480p" / "bear"
    ann.mkdir(parents=True)
    index = np.zeros((H, W), np.uint8)
    index[1:3, 1:3] = 1
    index[4, 5:8] = 2
    index[0, 7] = 4  # DAVIS's dark blue (0, 0, 128): still an object
    _palette_png(ann / "00000.png", index, [(0, 0, 0), (128, 0, 0), (0, 128, 0), (128, 128, 0),
                                            (0, 0, 128)])
    binary = np.zeros((H, W), np.uint8)
    binary[3:, :4] = 255
    cv2.imwrite(str(ann / "00001.png"), binary)
    assert open_truth(ann, sorted(frames.iterdir())).kind == "davis"
    first, second = _truths(ann, frames)
    np.testing.assert_array_equal(first.mask, index > 0)
    np.testing.assert_array_equal(second.mask, binary > 0)
    assert first.mask_valid is None and second.mask_valid is None  # every pixel evaluated
    assert second.boxes == [] and first.boxes == []  # all smaller than 20 px


def test_palette_index_zero_need_not_be_black(tmp_path):
    frames = _frames(tmp_path / "f", ["0.png"])
    ann = tmp_path / "objects"  # palette PNGs that are not CDnet's: DAVIS-style anywhere
    ann.mkdir()
    index = np.zeros((H, W), np.uint8)
    index[2:4, 3:5] = 1
    _palette_png(ann / "0.png", index, [(255, 255, 255), (0, 0, 0)])  # white background
    assert open_truth(ann, sorted(frames.iterdir())).kind == "davis"
    (gt,) = _truths(ann, frames)
    np.testing.assert_array_equal(gt.mask, index > 0)


# ----- KITTI ---------------------------------------------------------------------------------
def _kitti_png(path: Path, flow: np.ndarray, valid: np.ndarray) -> None:
    rgb = np.zeros((*flow.shape[:2], 3), np.uint16)
    rgb[..., 0] = np.round(flow[..., 0] * 64 + 2 ** 15)
    rgb[..., 1] = np.round(flow[..., 1] * 64 + 2 ** 15)
    rgb[..., 2] = valid
    cv2.imwrite(str(path), rgb[..., ::-1].copy())  # OpenCV writes B, G, R


def test_kitti_flow_png_u_v_valid(tmp_path):
    frames = _frames(tmp_path / "image_2", ["000000_10.png", "000000_11.png"])
    occ = tmp_path / "flow_occ"
    occ.mkdir()
    raw = np.zeros((H, W, 3), np.uint16)  # B, G, R as OpenCV reads and writes them
    raw[..., 2] = 2 ** 15 + 96  # R: u = 96/64 = 1.5
    raw[..., 1] = 2 ** 15 - 144  # G: v = -144/64 = -2.25
    raw[0, 0, 2], raw[0, 0, 1] = 2 ** 15 + 16, 2 ** 15  # u = 0.25, v = 0: not moving
    raw[..., 0] = 1  # B: valid ...
    raw[5, :, 0] = 0  # ... but the last row
    cv2.imwrite(str(occ / "000000_10.png"), raw)  # `raw` is in OpenCV's order, B G R
    assert open_truth(occ, sorted(frames.iterdir())).kind == "kitti"
    first, second = _truths(occ, frames)
    assert second is None  # KITTI's flow starts at frame _10; _11 has none
    assert first.mask is None
    assert first.flow[3, 3].tolist() == [1.5, -2.25]
    assert first.flow[0, 0].tolist() == [0.25, 0.0]
    assert (first.flow[5] == 0).all()  # unknown flow is set to 0
    assert first.flow_valid.sum() == 5 * W and not first.flow_valid[5].any()
    moving = first.moving_flow_mask()
    assert moving.sum() == 5 * W - 1 and not moving[0, 0]


def test_kitti_truth_through_bench_gives_epe_fl_and_recall(tmp_path):
    """A synthetic scene saved as KITTI (frames and 16-bit flow PNGs of its exact flow): the
    benchmark scores flow and, from the moving pixels, the ROIs' recall."""
    images, occ = tmp_path / "image_2", tmp_path / "flow_occ"
    images.mkdir()
    occ.mkdir()
    for f in open_source("synthetic:uav?frames=6&seed=3"):
        cv2.imwrite(str(images / f"{f.index:06d}.png"), f.image)
        _kitti_png(occ / f"{f.index:06d}.png", f.gt.flow, np.ones(f.shape, bool))
    res = CliRunner().invoke(cli, ["bench", "--source", str(images), "--gt", str(occ),
                                   "--flow", "farneback", "--frames", "6", "--json"])
    assert res.exit_code == 0, res.output
    e = json.loads(res.output)["engines"]["farneback"]
    assert e["recall"] is not None and e["recall"] >= 0.9
    assert e["roi_precision"] is not None and 0 < e["roi_precision"] <= 1
    for mode in ("conventional", "neuromorphic"):
        m = e[mode]
        assert m["epe_moving"] is not None and m["epe_all"] is not None
        assert 0 <= m["fl_all"] <= 1
        assert m["pa"] is None and m["f_measure"] is None and m["iou"] is None  # no masks


def test_kitti_folder_with_8_bit_files_is_an_error(tmp_path):
    frames = _frames(tmp_path / "f", ["000000_10.png"])
    occ = tmp_path / "flow_noc"
    occ.mkdir()
    cv2.imwrite(str(occ / "000000_10.png"), np.zeros((H, W, 3), np.uint8))
    with pytest.raises(ConfigError, match="000000_10.png is not a 16-bit RGB PNG"):
        _truths(occ, frames)


# ----- pairing -------------------------------------------------------------------------------
def _numbered_masks(folder: Path, names: list[str]) -> dict[str, np.ndarray]:
    folder.mkdir()
    out = {}
    for k, name in enumerate(names):
        m = np.zeros((H, W), np.uint8)
        m[k, :] = 255  # mask k marks row k: which file landed where is visible
        cv2.imwrite(str(folder / name), m)
        out[name] = m > 0
    return out


def test_masks_paired_by_stem_a_frame_without_its_mask_has_none(tmp_path):
    frames = _frames(tmp_path / "f", [f"{k:05d}.jpg" for k in range(4)])
    masks = _numbered_masks(tmp_path / "m", ["00000.png", "00001.png", "00003.png"])
    truths = _truths(tmp_path / "m", frames)
    assert truths[2] is None  # not shifted onto 00003.png
    for k in (0, 1, 3):
        np.testing.assert_array_equal(truths[k].mask, masks[f"{k:05d}.png"])


def test_masks_paired_by_trailing_number_across_prefixes(tmp_path):
    frames = _frames(tmp_path / "input", [f"in{k:06d}.jpg" for k in (680, 681, 682)])
    masks = _numbered_masks(tmp_path / "gt", ["gt000680.png", "gt000682.png", "gt000683.png"])
    truths = _truths(tmp_path / "gt", frames)
    np.testing.assert_array_equal(truths[0].mask, masks["gt000680.png"])
    assert truths[1] is None
    np.testing.assert_array_equal(truths[2].mask, masks["gt000682.png"])


def test_masks_paired_in_sorted_order_when_names_say_nothing(tmp_path):
    names = [Path(n) for n in ("b.png", "a.png", "c.png")]
    assert pair_files([Path("x.png"), Path("y.png"), Path("z.png"), Path("zz.png")], names) == [
        Path("a.png"), Path("b.png"), Path("c.png"), None]
    assert pair_files(None, names) == [Path("a.png"), Path("b.png"), Path("c.png")]  # a video


def test_folder_of_flo_files_paired_by_stem(tmp_path):
    frames = _frames(tmp_path / "clean", ["frame_0001.png", "frame_0002.png"])
    flo = tmp_path / "flow"
    flo.mkdir()
    field = np.zeros((H, W, 2), np.float32)
    field[..., 0] = 2.0
    write_flo(flo / "frame_0001.flo", field)
    first, second = _truths(flo, frames)
    assert second is None and first.flow[0, 0].tolist() == [2.0, 0.0]


# ----- bad input -----------------------------------------------------------------------------
def test_bad_ground_truth_is_one_line_naming_the_file(tmp_path):
    frames = _frames(tmp_path / "f", ["0.png", "1.png"])
    cases = {}
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "0.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    cases[garbage] = "0.png"
    small = tmp_path / "small"
    small.mkdir()
    cv2.imwrite(str(small / "0.png"), np.zeros((H - 1, W), np.uint8))
    cases[small] = "is 8x5, the frame is 8x6"
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("nothing here")
    cases[empty] = "no PNG masks, KITTI flow PNGs or .flo files"
    cases[tmp_path / "missing"] = "ground truth not found"
    for gt, words in cases.items():
        res = CliRunner().invoke(cli, ["bench", "--source", str(frames), "--gt", str(gt),
                                       "--frames", "2", "--json"])
        assert res.exit_code == 2, res.output
        assert res.output.startswith("error:") and words in res.output
        assert len(res.output.strip().splitlines()) == 1, res.output


# ----- metrics, by hand ----------------------------------------------------------------------
def test_segmentation_confusion_by_hand():
    gt = np.array([[1, 1, 0, 0],
                   [1, 0, 0, 0]], bool)
    pred = np.array([[1, 0, 1, 0],
                     [1, 0, 0, 1]], bool)
    # TP (0,0) (1,0); FP (0,2) (1,3); FN (0,1); TN (0,3) (1,1) (1,2)
    c = metrics.Confusion.of(pred, gt)
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 2, 1, 3)
    assert c.precision == pytest.approx(2 / 4) and c.recall == pytest.approx(2 / 3)
    assert c.f_measure == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))  # 4/7
    assert metrics.pixel_accuracy(pred, gt) == pytest.approx(5 / 8)
    assert metrics.pa_background(gt) == pytest.approx(5 / 8)
    # leave out (0,1) (the FN) and (1,3) (an FP), as CDnet's 170 or 85 would
    valid = np.ones_like(gt)
    valid[0, 1] = valid[1, 3] = False
    c = metrics.Confusion.of(pred, gt, valid)
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 1, 0, 3)
    assert metrics.seg_precision(pred, gt, valid) == pytest.approx(2 / 3)
    assert metrics.seg_recall(pred, gt, valid) == 1.0
    assert metrics.f_measure(pred, gt, valid) == pytest.approx(0.8)  # 2 * 2/3 / (5/3)
    assert metrics.pixel_accuracy(pred, gt, valid) == pytest.approx(5 / 6)
    assert metrics.pa_background(gt, valid) == pytest.approx(4 / 6)


def test_segmentation_scores_where_undefined():
    none = np.zeros((2, 2), bool)
    some = np.eye(2, dtype=bool)
    c = metrics.Confusion.of(none, none)  # nothing moves, nothing predicted
    assert c.precision is None and c.recall is None and c.f_measure is None
    c = metrics.Confusion.of(none, some)  # every object missed
    assert c.precision is None and c.recall == 0.0 and c.f_measure == 0.0
    c = metrics.Confusion.of(some, none)  # only false alarms
    assert c.precision == 0.0 and c.recall is None and c.f_measure == 0.0
    assert metrics.pixel_accuracy(some, some, np.zeros((2, 2), bool)) is None
    assert metrics.pa_background(some, np.zeros((2, 2), bool)) is None


def test_roi_recall_and_precision_by_hand():
    mask = np.zeros((4, 6), bool)
    mask[1:3, 1:4] = True  # 6 moving pixels
    rois = [Roi(0, 0, 3, 4), Roi(2, 0, 4, 2)]  # x0 y0 x1 y1: columns 0-2 and, above, 2-3
    # cover: columns 0-2 of all rows (12 px) and (0,3) (1,3): 14 px; moving inside: (1,1)
    # (1,2) (2,1) (2,2) (1,3) = 5
    assert metrics.roi_recall(mask, rois) == pytest.approx(5 / 6)
    assert metrics.roi_precision(mask, rois) == pytest.approx(5 / 14)
    valid = np.ones_like(mask)
    valid[:, 0] = False  # 4 ROI pixels, none moving, left out
    valid[2, 3] = False  # the one moving pixel outside the ROIs left out
    assert metrics.roi_recall(mask, rois, valid) == 1.0
    assert metrics.roi_precision(mask, rois, valid) == pytest.approx(5 / 10)
    assert metrics.roi_precision(mask, [], valid) is None
    assert metrics.roi_recall(np.zeros_like(mask), rois) is None
    counts = ("roi_moving_px", "roi_covered_px")
    assert [metrics.roi_scores(mask, rois)[k] for k in counts] == [6.0, 5.0]
    assert [metrics.roi_scores(mask, rois, valid)[k] for k in counts] == [5.0, 5.0]
    got = metrics.roi_scores(mask, rois)
    assert got == {"recall": pytest.approx(5 / 6), "roi_precision": pytest.approx(5 / 14),
                   "roi_moving_px": 6.0, "roi_covered_px": 5.0}


def test_pixel_recall_weighs_pixels_where_recall_weighs_frames():
    """A frame whose 100 moving pixels are all covered and one whose only 10 are missed: the
    frames' mean recall is 0.5, the sequence's pixels 100 / 110 (CDnet's counting)."""
    frames = []
    for moving, covered in ((100.0, 100.0), (10.0, 0.0)):
        r = FrameResult(index=len(frames) + 1, mode="neuromorphic")
        r.scores = {"recall": covered / moving, "roi_moving_px": moving,
                    "roi_covered_px": covered}
        frames.append(r)
    assert _pixel_recall(frames) == pytest.approx(100 / 110)
    assert _pixel_recall(frames[:0]) is None


def test_epe_and_kitti_fl_all_by_hand():
    gt = np.zeros((1, 5, 2), np.float32)
    flow = np.zeros_like(gt)
    gt[0, 0], flow[0, 0] = (10, 0), (14, 0)  # error 4 > 3 px and > 0.5 px: outlier
    gt[0, 1], flow[0, 1] = (100, 0), (104, 0)  # error 4 > 3 px but < 5 px: not
    gt[0, 2], flow[0, 2] = (0, 0.3), (0, 2.3)  # error 2: not; |gt| < 0.5 px: not moving
    gt[0, 3], flow[0, 3] = (0, 0), (30, 40)  # error 50, but unknown flow
    gt[0, 4], flow[0, 4] = (0, 0), (0, 0)
    valid = np.array([[True, True, True, False, True]])
    assert metrics.fl_all(flow, gt, valid) == pytest.approx(1 / 4)
    assert metrics.fl_all(flow, gt) == pytest.approx(2 / 5)
    assert metrics.epe(flow, gt, valid) == pytest.approx((4 + 4 + 2 + 0) / 4)
    truth = GroundTruth(flow=gt, flow_valid=valid)
    moving = truth.moving_flow_mask()
    assert moving.tolist() == [[True, True, False, False, False]]
    assert metrics.epe(flow, gt, moving) == pytest.approx(4.0)
    assert metrics.fl_all(flow, gt, np.zeros_like(valid)) is None


def test_roi_truth_joins_both_frames():
    a = GroundTruth(mask=np.array([[1, 0, 0, 0]], bool),
                    mask_valid=np.array([[1, 1, 0, 1]], bool))
    b = GroundTruth(mask=np.array([[0, 1, 0, 0]], bool),
                    mask_valid=np.array([[1, 1, 1, 0]], bool))
    moving, valid = roi_truth(a, b)
    assert moving.tolist() == [[True, True, False, False]]
    # static pixels count only where both frames know them; moving ones wherever known
    assert valid.tolist() == [[True, True, False, False]]
    assert roi_truth(None, b) is None
    only_flow = GroundTruth(flow=np.array([[[0.6, 0], [0.2, 0], [0, 0], [0, 1]]], np.float32),
                            flow_valid=np.array([[1, 1, 1, 0]], bool))
    moving, valid = roi_truth(only_flow, None)
    assert moving.tolist() == [[True, False, False, False]] and valid.tolist() == [[1, 1, 1, 0]]


def test_pipeline_scores_every_key_by_hand():
    """`Pipeline.scores` on hand-made frames: a CDnet-style mask truth on frame t-1 (as every
    score but SSIM uses), a result with known ROIs, mask and boxes."""
    shape = (10, 10)
    mask = np.zeros(shape, bool)
    mask[2:7, 2:7] = True  # 25 moving pixels
    valid = np.ones(shape, bool)
    valid[0, :] = False  # 10 pixels outside the region of interest
    prev = Frame(0, np.zeros(shape, np.uint8),
                 gt=GroundTruth(mask=mask, mask_valid=valid, boxes=[(2, 2, 5, 5)]))
    cur = Frame(1, np.zeros(shape, np.uint8))
    pred = np.zeros(shape, bool)
    pred[2:7, 2:5] = True  # 15 px, all moving
    pred[0, 0] = True  # a false alarm outside the ROI: not evaluated
    pred[9, 9] = True  # a false alarm that counts
    with open_chip("sim://") as chip:
        pipe = Pipeline(make_engine("farneback"), chip=chip)
        res = FrameResult(index=1, mode="neuromorphic", rois=[Roi(0, 0, 5, 10)],
                          flow=np.zeros((*shape, 2), np.float32),
                          prediction=np.zeros(shape, np.uint8), mask=pred,
                          boxes=[(2, 2, 5, 5)])
        s = pipe.scores(prev, cur, res)
    assert set(s) == set(metrics.FRAME_SCORES)
    assert s["epe_moving"] is None and s["epe_all"] is None and s["fl_all"] is None
    assert s["ssim"] == pytest.approx(1.0)
    # 90 evaluated: TP 15, FP 1, FN 10, TN 64
    assert s["pa"] == pytest.approx(79 / 90) and s["pa_background"] == pytest.approx(65 / 90)
    assert s["seg_precision"] == pytest.approx(15 / 16) and s["seg_recall"] == pytest.approx(0.6)
    assert s["f_measure"] == pytest.approx(30 / 41)
    assert s["iou"] == 1.0
    # ROI columns 0-4 over rows 1-9 evaluated: 45 px, 15 of them moving
    assert s["recall"] == pytest.approx(15 / 25) and s["roi_precision"] == pytest.approx(15 / 45)
    conv = Pipeline(make_engine("farneback"), mode="conventional").scores(prev, cur, res)
    assert conv["recall"] is None and conv["roi_precision"] is None
    assert conv["pa"] == s["pa"]


# ----- end to end on the committed CDnet cut --------------------------------------------------
def test_bench_on_real_cdnet_groundtruth(fixture_data):
    cdnet = fixture_data / "cdnet_highway"
    # CDnet's own files are palette PNGs of grey entries: labels, not DAVIS object indices
    assert open_truth(cdnet / "groundtruth", sorted((cdnet / "input").iterdir())).kind == "cdnet"
    res = CliRunner().invoke(cli, ["bench", "--source", str(cdnet / "input"),
                                   "--gt", str(cdnet / "groundtruth"),
                                   "--flow", "farneback", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["frames"] == 12 and data["frame"] == [240, 320]
    e = data["engines"]["farneback"]
    # 4x4 cells of 80x60 pixels over lanes full of cars: ROIs on the moving cars, not the road
    assert 0 < e["roi_fraction"] < 0.8 and e["recall"] >= 0.99
    assert 0.9 <= e["recall_min"] <= e["recall"] <= 1
    assert e["recall_min"] <= e["recall_pixels"] <= 1
    assert 0 < e["roi_precision"] <= 1
    # Frames 2..11 are measured and scored against the truth of frames 1..10. The PA of
    # "nothing moves" by hand, on CDnet's evaluated pixels (85 and 170 left out) ...
    labels = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
              for p in sorted((cdnet / "groundtruth").glob("gt*.png"))][1:11]
    want = np.mean([np.isin(lab, (0, 50)).sum() / (~np.isin(lab, (85, 170))).sum()
                    for lab in labels])
    # ... not the value with the unknown boundary pixels taken as static, nor as moving
    as_static = np.mean([(lab != 255).mean() for lab in labels])
    as_moving = np.mean([np.isin(lab, (0, 50, 85)).mean() for lab in labels])
    assert want != pytest.approx(as_static, rel=1e-4) and want != pytest.approx(as_moving, rel=1e-4)
    for mode in ("conventional", "neuromorphic"):
        m = e[mode]
        assert m["epe_moving"] is None and m["epe_all"] is None and m["fl_all"] is None
        assert m["pa_background"] == pytest.approx(want, rel=1e-9)
        for key in ("pa", "pa_background", "seg_precision", "seg_recall", "f_measure", "iou",
                    "ssim"):
            assert 0 <= m[key] <= 1, key
        assert m["pa"] > m["pa_background"]  # the segmentation does better than nothing
        assert m["f_measure"] > 0.3
