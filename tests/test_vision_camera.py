"""The cue stage with a moving camera, stage by stage on pairs made here with known answers,
then end to end on real footage (a DAVIS panning-camera cut committed under tests/data, and
the optional full sequences)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from neuroflow_hil.cli import cli
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.camera import (
    CameraMotion,
    CameraMotionEstimator,
    ChangeStats,
    ToleratedReference,
    _model,
    fit_flow,
)
from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.encoder import Encoder, EncoderParams, joined_cells
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.frames import Frame, GroundTruth
from neuroflow_hil.vision.pipeline import Pipeline
from neuroflow_hil.vision.sources import open_source

H, W = 480, 640


def _texture(shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    """A band-limited random texture, 0..255, as real scenes have at several scales."""
    rng = np.random.default_rng(seed)
    out = np.zeros(shape, np.float32)
    for sigma in (1.5, 4.0, 10.0):
        n = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), sigma)
        out += n / n.std()
    return np.clip(128 + 30 * out, 0, 255).astype(np.uint8)


def _pan(frames: int, step: tuple[int, int], obj_step: tuple[int, int] | None = None,
         noise: float = 2.0, seed: int = 1) -> list[Frame]:
    """A camera panning by `step` px per frame over a static textured scene (crops of a
    larger texture), with sensor noise; with `obj_step`, a 70 x 70 textured square that moves
    by that much per frame in the image, i.e. against the pan. Ground truth: the square's
    mask and boxes, and the exact flow (the pan everywhere, the square's own step on it)."""
    rng = np.random.default_rng(seed)
    big = _texture((H + abs(step[1]) * frames + 8, W + abs(step[0]) * frames + 8), seed)
    patch = _texture((70, 70), seed + 7)
    out = []
    for t in range(frames):
        x0 = 4 + (step[0] * t if step[0] >= 0 else abs(step[0]) * (frames - t))
        y0 = 4 + (step[1] * t if step[1] >= 0 else abs(step[1]) * (frames - t))
        img = big[y0 : y0 + H, x0 : x0 + W].astype(np.float32)
        flow = np.zeros((H, W, 2), np.float32)
        flow[..., 0], flow[..., 1] = -step[0], -step[1]  # the scene moves against the pan
        mask = np.zeros((H, W), bool)
        if obj_step is not None:
            ox, oy = 300 + obj_step[0] * t, 200 + obj_step[1] * t
            img[oy : oy + 70, ox : ox + 70] = patch
            mask[oy : oy + 70, ox : ox + 70] = True
            flow[oy : oy + 70, ox : ox + 70] = obj_step
        img += rng.normal(0, noise, img.shape)
        gt = GroundTruth(flow=flow, flow_valid=np.ones((H, W), bool), mask=mask,
                         boxes=[(ox, oy, 70, 70)] if obj_step is not None else [])
        out.append(Frame(t, np.clip(img, 0, 255).astype(np.uint8), gt=gt))
    return out


def test_a_known_shift_is_estimated_as_a_translation():
    a = _texture((H, W))
    b = np.roll(a, (-5, 9), axis=(0, 1))  # the scene moves by (+9, -5)
    motion = CameraMotionEstimator((H, W)).track(a, b)
    assert motion.model == "translation"
    np.testing.assert_allclose(motion.matrix[:2, 2], [9.0, -5.0], atol=0.3)
    assert motion.moving and abs(motion.median_px() - np.hypot(9, 5)) < 0.3


def test_a_known_homography_is_estimated():
    a = _texture((H, W), seed=3)
    true = np.array([[1.02, 0.01, -6.0], [-0.012, 1.015, 4.0], [2e-5, -1e-5, 1.0]])
    b = cv2.warpPerspective(a, true, (W, H), borderMode=cv2.BORDER_REFLECT)
    motion = CameraMotionEstimator((H, W)).track(a, b)
    assert motion.model == "homography"
    y, x = np.mgrid[40:H - 40:40, 40:W - 40:40].astype(np.float64)
    got = motion.displacement(x, y)
    want = CameraMotion("homography", true, (H, W)).displacement(x, y)
    err = np.hypot(got[0] - want[0], got[1] - want[1])
    assert float(np.median(err)) < 0.3 and float(err.max()) < 1.0


def test_small_frames_are_tracked_as_finely_and_as_far():
    """A 240 x 320 frame is not reduced to 80 x 60 (fine_factor): on a noisy pair the
    homography stays within 0.03 px of the true one (median) and 0.1 px of its tracks, where
    tracking at 1/4 gave 0.05-0.09 px and 0.15 px; the deeper pyramid still follows a fast
    pan."""
    h, w = 240, 320
    est = CameraMotionEstimator((h, w))
    assert est.fine == 1 and est.levels > 2
    assert CameraMotionEstimator((480, 854)).fine == 4  # larger frames as before
    rng = np.random.default_rng(5)
    a = _texture((h, w), seed=5)
    true = np.array([[1.015, 0.008, -3.0], [-0.01, 1.01, 2.0], [2e-5, -1e-5, 1.0]])
    b = cv2.warpPerspective(a, true, (w, h), borderMode=cv2.BORDER_REFLECT)
    noisy = [np.clip(f + rng.normal(0, 3, f.shape), 0, 255).astype(np.uint8) for f in (a, b)]
    motion = est.track(*noisy)
    y, x = np.mgrid[20:h - 20:20, 20:w - 20:20].astype(np.float64)
    got = motion.displacement(x, y)
    want = CameraMotion("homography", true, (h, w)).displacement(x, y)
    assert float(np.median(np.hypot(got[0] - want[0], got[1] - want[1]))) < 0.03
    assert motion.residual_px < 0.1
    fast = np.roll(a, (6, -18), axis=(0, 1))  # the scene moves by (-18, +6)
    np.testing.assert_allclose(est.track(a, fast).matrix[:2, 2], [-18.0, 6.0], atol=0.3)


def _range_by_hand(prev: np.ndarray, y: int, x: int, px: int) -> tuple[int, int]:
    h, w = prev.shape
    part = prev[max(y - px, 0):min(y + px + 1, h), max(x - px, 0):min(x + px + 1, w)]
    return int(part.min()), int(part.max())


@pytest.mark.parametrize("native", [None, False])
def test_the_tolerated_reference_is_the_range_around_the_moved_pixel(native):
    """Each sampled pixel of the current frame against the range of the previous frame
    within a pixel of where the model puts it (its block's offset, to the nearest pixel),
    counted by hand; the current pixel itself where that lies outside the frame."""
    rng = np.random.default_rng(4)
    h, w, step = 37, 53, 3
    prev = rng.integers(0, 256, (h, w), dtype=np.uint8)
    cur = rng.integers(0, 256, (h, w), dtype=np.uint8)
    rows = -(-h // step)
    for shift, offset in (((4.3, -2.6), 0), ((-7.6, 1.2), 30), ((0.0, 0.0), -50)):
        m = np.eye(3)
        m[0, 2], m[1, 2] = shift
        motion = CameraMotion("translation", m, (h, w)) if any(shift) else \
            CameraMotion.still((h, w))
        out = np.empty((rows, w), np.uint8)
        ToleratedReference(1, native=native).write(motion, prev, cur, step, out, offset)
        dx, dy = (int(np.floor(-v + 0.5)) for v in shift)  # the source is x - shift
        for s in range(rows):
            y = s * step
            for x in range(w):
                sx, sy = x + dx, y + dy
                if not (0 <= sx < w and 0 <= sy < h):
                    assert out[s, x] == cur[y, x]
                    continue
                lo, hi = (min(max(v + offset, 0), 255) for v in _range_by_hand(prev, sy, sx, 1))
                assert out[s, x] == min(max(int(cur[y, x]), lo), hi), (shift, s, x)


def test_without_tolerance_the_reference_is_the_moved_previous_frame():
    """`tolerance_px=0`: the previous frame moved by the model (bilinear, so a whole-pixel
    pan moves it exactly) and brightened by the offset; the current pixel where nothing of
    the previous frame arrives."""
    rng = np.random.default_rng(6)
    h, w, step = 40, 60, 4
    prev = rng.integers(0, 240, (h, w), dtype=np.uint8)
    cur = rng.integers(0, 256, (h, w), dtype=np.uint8)
    m = np.eye(3)
    m[0, 2], m[1, 2] = 3.0, -2.0  # the scene moves right 3 and up 2
    out = np.empty((h // step, w), np.uint8)
    ToleratedReference(0).write(CameraMotion("translation", m, (h, w)), prev,
                                              cur, step, out, 10)
    for s in range(h // step):
        y = s * step
        for x in range(w):
            sy, sx = y + 2, x - 3
            want = int(prev[sy, sx]) + 10 if 0 <= sx < w and 0 <= sy < h else cur[y, x]
            assert out[s, x] == want, (s, x)


def test_a_sub_pixel_pan_leaves_no_tolerated_change_and_a_mover_keeps_its_own():
    """The previous frame panned by a fraction of a pixel more than the model says (its
    residual error): every pixel lies within the range around where the model puts it, so
    the change is zero; a square moving 4 px further on its own still changes."""
    a = cv2.GaussianBlur(_texture((H, W), seed=2), (0, 0), 1.2)
    true = np.float64([[1, 0, 6.4], [0, 1, -3.3]])
    b = cv2.warpAffine(a, true, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    b[200:260, 300:360] = a[200:260, 290:350]  # 10 px where the pan moves it 6.4
    model = np.eye(3)
    model[:2, 2] = (6.0, -3.0)  # 0.4 and 0.3 px short of the truth
    out = np.empty((H // 4, W), np.uint8)
    ToleratedReference(1).write(CameraMotion("translation", model, (H, W)), a, b,
                                           4, out)
    change = cv2.absdiff(b[::4], out)
    inner = np.ones_like(change, bool)
    inner[:, :12] = inner[:, -12:] = False
    inner[:3] = inner[-3:] = False
    square = np.zeros_like(inner)
    square[50:65, 300:360] = True
    assert change[inner & ~square].max() <= 1  # rounding of the bilinear pan
    assert np.mean(change[square] > 8) > 0.3


def test_a_streamed_pan_is_tracked_when_its_frames_are_freed(tmp_path):
    """A stream holds only the last frames: a freed frame's id comes back for a new one. A
    reduction cached by id alone then stood for the wrong frame: this pan came out as
    -9, +9 and +4 px translations, and full-frame calls, instead of -4 px and no ROI."""
    scene = _texture((H + 200, W + 200), seed=7)
    for t in range(10):  # the camera pans 4 px a frame (the scene moves left)
        shifted = cv2.warpAffine(scene, np.float64([[1, 0, -20 - 4 * t], [0, 1, -100]]), (W, H))
        cv2.imwrite(str(tmp_path / f"f{t:03d}.png"), shifted)
    with open_chip("sim://") as chip, open_source(str(tmp_path)) as src:
        pipe = Pipeline(make_engine("farneback"), chip=chip)
        prev, shifts, shares = None, [], []
        for f in src:  # as a user's loop does: the frame before kept, older ones freed
            r = pipe.step(f)
            if prev is not None:
                shifts.append(r.camera.matrix[0, 2] if r.camera is not None else 0.0)
                shares.append(r.roi_fraction)
            prev = f
    np.testing.assert_allclose(shifts, -4.0, atol=0.2)
    assert max(shares) == 0.0


def test_the_camera_field_is_the_model_everywhere():
    true = np.array([[1.01, 0.02, 5.0], [-0.01, 0.99, -3.0], [1e-5, 2e-5, 1.0]])
    motion = CameraMotion("homography", true, (H, W))
    field = motion.flow()
    u, v = motion.displacement(np.arange(W, dtype=float)[None, :],
                               np.arange(H, dtype=float)[:, None])
    err = np.hypot(field[..., 0] - u, field[..., 1] - v)
    assert err.max() < 0.01  # bilinear between the centres of 8 px cells
    part = motion.flow(region=(slice(100, 180), slice(200, 330)))
    np.testing.assert_allclose(part, field[100:180, 200:330], atol=0.01)
    assert fit_flow(np.dstack([u, v]).astype(np.float32)).model == "homography"
    assert CameraMotion.still((H, W)).field() is None


def test_change_statistics_of_a_known_histogram():
    rng = np.random.default_rng(0)
    d = np.round(rng.normal(3.0, 2.0 * np.sqrt(2), 100_000)).astype(int)  # offset 3, s 2.83
    d[:10_000] = rng.integers(-120, 120, 10_000)  # 10 % moving pixels
    stats = ChangeStats.from_hist(np.bincount(d + 255, minlength=511))
    assert abs(stats.offset - 3.0) < 0.2 and 2.7 < stats.noise_s < 3.4
    assert 0.07 < stats.changed_share < 0.1


def test_a_pure_pan_over_a_still_scene_raises_no_roi():
    frames = _pan(8, (6, 2))
    enc = Encoder((H, W), (4, 4))
    moved = [enc.encode(a.image, b.image) for a, b in zip(frames, frames[1:], strict=False)]
    assert all(e.camera.moving for e in moved)
    for e in moved:  # the pan is the camera's (the scene moves by -6, -2)
        np.testing.assert_allclose(e.camera.matrix[:2, 2], [-6.0, -2.0], atol=0.3)
    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-fast"), chip=chip)
        results = [pipe.step(f) for f in frames]
    assert all(not r.rois for r in results[1:])
    # the paper's frame difference flags every cell, and a common mode not all of them
    literal = Encoder((H, W), (4, 4), EncoderParams(reference="previous",
                                                    common_mode_quantile=None))
    assert (literal.encode(frames[3].image, frames[4].image).pulses < 0).sum() == 16


def test_an_object_moving_against_the_pan_gets_the_roi_and_the_rest_the_pan():
    frames = _pan(8, (6, 2), obj_step=(-10, 3))
    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-fast"), chip=chip)
        results = [pipe.step(f) for f in frames]
    for r in results[2:]:
        assert r.camera is not None and r.camera.moving
        assert r.scores["recall"] >= 0.99 and 0 < r.roi_fraction < 0.5
        assert not r.full_frame
        # outside the ROIs the field is the camera's flow, inside it the engine's
        outside = np.ones((H, W), bool)
        for roi in r.rois:
            outside[roi.slices()] = False
        assert np.abs(r.flow[outside] - np.array([-6.0, -2.0])).max() < 0.3
        assert r.scores["epe_all"] < 1.0
        # segmentation works on the flow relative to the camera: the square, not the scene
        assert r.scores["f_measure"] > 0.6 and r.scores["pa"] > 0.95


def test_weak_cells_join_the_strong_cell_they_touch():
    cells = [0.0, 0.0, 0.0, 0.0,
             0.7, 0.0, 0.0, 0.0,
             0.7, 2.0, 0.0, 0.7,
             0.0, 0.0, 0.6, 3.0]
    # 4 touches 8, 8 touches the strong 9; 11 and 14 touch the strong 15; 0.6 is over 0.5
    assert joined_cells(cells, (4, 4), strong=1.0, weak=0.5) == (4, 8, 11, 14)
    assert joined_cells(cells, (4, 4), strong=1.0, weak=0.65) == (4, 8, 11)
    assert joined_cells([0.7] * 16, (4, 4), strong=1.0, weak=0.5) == ()  # nothing strong


def _followed(frames: int, tail: tuple[int, int] = (12, 30), seed: int = 2) -> list[Frame]:
    """A pan (6, 2) px per frame over a textured scene, with an object moving down by 4 px a
    frame against it: a 90 x 90 body in one cell and a small tail (rows, columns) in the cell
    to its right, whose cell's change alone is mostly under the strong level. Ground truth:
    their mask."""
    rng = np.random.default_rng(seed)
    big = _texture((H + 2 * frames + 8, W + 6 * frames + 8), seed)
    body, part = _texture((90, 90), seed + 7), _texture(tail, seed + 9)
    out = []
    for t in range(frames):
        img = big[4 + 2 * t : 4 + 2 * t + H, 4 + 6 * t : 4 + 6 * t + W].astype(np.float32)
        mask = np.zeros((H, W), bool)
        oy = 130 + 4 * t
        img[oy : oy + 90, 180:270] = body
        img[oy + 30 : oy + 30 + tail[0], 330 : 330 + tail[1]] = part
        mask[oy : oy + 90, 180:270] = True
        mask[oy + 30 : oy + 30 + tail[0], 330 : 330 + tail[1]] = True
        img += rng.normal(0, 2.0, img.shape)
        out.append(Frame(t, np.clip(img, 0, 255).astype(np.uint8),
                         gt=GroundTruth(mask=mask, mask_valid=np.ones((H, W), bool))))
    return out


def test_a_followed_objects_weak_part_joins_its_strong_part():
    frames = _followed(6)
    alone = Encoder((H, W), (4, 4), EncoderParams(join_share=0))
    joined = Encoder((H, W), (4, 4))
    weak_pairs = []
    for t, (a, b) in enumerate(zip(frames, frames[1:], strict=False), start=1):
        e0, e1 = alone.encode(a.image, b.image), joined.encode(a.image, b.image)
        assert e0.camera.moving and e0.floor is not None and e0.joined == ()
        assert e0.cells[5] - e0.floor > 5  # the body's cell (1, 1) is strong
        over = e0.cells[6] - e0.floor  # the tail's cell (1, 2)
        if 0.5 < over < 1.0:  # over the floor, by less than the strong level: joined
            weak_pairs.append(t)
            assert e0.pulses[1, 2] > 0 and e1.joined == (6,) and e1.pulses[1, 2] < 0
        # nothing else: the pan's cells stay mild
        assert set(np.flatnonzero(e1.pulses.ravel() < 0)) == {5, 6} - ({6} if over < 0.5 else set())
    assert len(weak_pairs) >= 2
    recalls = {}
    for share in (0.0, 0.5):
        with open_chip("sim://?seed=1") as chip:
            pipe = Pipeline(make_engine("dis-fast"), chip=chip, tasks=(),
                            encoder_params=EncoderParams(join_share=share))
            recalls[share] = [pipe.step(f).scores.get("recall") for f in frames]
    for t in weak_pairs:
        assert recalls[0.5][t] >= 0.99 and recalls[0.0][t] < 0.97  # alone, the tail is cut


def test_a_parked_moving_camera_result_restores_its_whole_frame_prediction():
    from neuroflow_hil.vision.parked import ScoreQueue

    frames = _pan(4, (6, 2), obj_step=(-10, 3))
    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip)
        queue = ScoreQueue(pipe)
        for prev, cur in zip([None, *frames[:-1]], frames, strict=True):
            res = pipe.step(cur)
            if prev is None:
                continue
            assert res.camera is not None and res.camera.moving
            want = [x.copy() for x in (res.flow, res.prediction, res.mask)]
            queue.park(prev, cur, res)
            back = queue._parked[-1].restore()  # noqa: SLF001 - what scoring reads
            for a, b in zip(want, (back.flow, back.prediction, back.mask), strict=True):
                np.testing.assert_array_equal(b, a)


def test_the_break_even_rule_makes_one_full_frame_call():
    frames = _pan(4, (0, 0), obj_step=(8, 0))
    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("farneback"), chip=chip,
                        cue_settings={"full_frame_share": 0.01})
        results = [pipe.step(f) for f in frames]
    for r in results[2:]:
        assert r.full_frame and r.rois == [Roi(0, 0, W, H)] and r.roi_fraction == 1.0
        assert r.task_rois and r.task_rois[0].area < H * W  # the tasks still look in the cues


def test_brightness_flicker_and_noise_alone_raise_no_roi():
    rng = np.random.default_rng(4)
    base = _texture((H, W), seed=5).astype(np.float32)
    frames = []
    for t in range(10):
        gain = 1.0 + (0.06 if t % 2 else -0.04)  # the light flickers by +-5 %
        img = base * gain + (8.0 if t % 3 == 0 else 0.0) + rng.normal(0, 3.0, base.shape)
        frames.append(Frame(t, np.clip(img, 0, 255).astype(np.uint8)))
    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip, tasks=())
        results = [pipe.step(f) for f in frames]
    assert all(not r.rois for r in results)


def _bench(source: str, gt: str, engine: str = "dis-fast", frames: int | None = None) -> dict:
    args = ["bench", "--source", source, "--gt", gt, "--flow", engine, "--json", "--no-peer"]
    res = CliRunner().invoke(cli, args + ([] if frames is None else ["--frames", str(frames)]))
    assert res.exit_code == 0, res.output
    return json.loads(res.output)["engines"][engine]


def test_real_panning_camera_cut(fixture_data):
    """Ten DAVIS 2016 `dog` frames (the camera pans and tilts to follow the dog)."""
    davis = fixture_data / "davis_dog"
    e = _bench(str(davis / "JPEGImages"), str(davis / "Annotations"))
    assert e["camera_motion"]["model"] == "homography" and e["camera_motion"]["median_px"] > 3
    assert e["recall"] >= 0.99 and e["roi_fraction"] <= 0.4
    n, c = e["neuromorphic"], e["conventional"]
    assert n["f_measure"] >= 0.6 and n["f_measure"] >= c["f_measure"] - 0.05
    assert n["pa"] >= n["pa_background"] - 0.02


@pytest.mark.slow
def test_real_panning_camera_whole_clip(optional_data):
    davis = optional_data("real/davis_dog")
    e = _bench(str(davis / "JPEGImages"), str(davis / "Annotations"), frames=60)
    assert e["recall"] >= 0.98 and e["roi_fraction"] <= 0.45
    assert e["neuromorphic"]["f_measure"] >= 0.6


@pytest.mark.slow
def test_real_static_camera_motorway_whole_clip(optional_data):
    cdnet = optional_data("real/cdnet_highway_train")
    e = _bench(str(cdnet / "input"), str(cdnet / "groundtruth"), engine="farneback",
               frames=300)
    assert e["camera_motion"]["model"] == "static" and e["full_frame_share"] < 0.05
    assert e["recall"] >= 0.8 and e["roi_fraction"] <= 0.5
    n, c = e["neuromorphic"], e["conventional"]
    # the segmentation finds the cars (the flow-speed threshold from the still background)
    # without marking more of the road than it finds: PA at least the all-background mask's
    assert n["pa"] >= n["pa_background"] and n["f_measure"] >= 0.4
    assert n["f_measure"] >= c["f_measure"] - 0.02


def test_tracks_scattered_about_no_motion_are_a_still_camera():
    """Tracks of a still camera whose noise exceeds the translation's 0.5 px fit: the
    homography fitted to them moves no pixel by half a pixel, so the camera is still (the
    module's STILL_PX rule, which the translation already obeyed)."""
    rng = np.random.default_rng(0)
    src = np.stack(np.meshgrid(np.linspace(40, W - 40, 6), np.linspace(40, H - 40, 4)),
                   -1).reshape(-1, 2)
    dst = src + rng.uniform(-0.8, 0.8, src.shape)
    motion = _model(src, dst, (H, W))
    assert not motion.moving and motion.residual_px > 0.5  # past the translation's fit
    # the same scatter about a real pan is still that pan
    panned = _model(src, dst + [3.0, -2.0], (H, W))
    assert panned.moving and abs(panned.median_px() - np.hypot(3, 2)) < 0.3
