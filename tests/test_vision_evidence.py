"""The tasks' evidence from the frames (a still camera): the moving mask and boxes keep only
pixels near a brightness change, so an engine's halo of motion on plain background is not
"moving"; and the sequence-level segmentation scores CDnet defines."""

from __future__ import annotations

import numpy as np
import pytest

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision import metrics
from neuroflow_hil.vision.bench import _mode_summary
from neuroflow_hil.vision.camera import CameraMotion
from neuroflow_hil.vision.flow import DisEngine
from neuroflow_hil.vision.pipeline import FrameResult
from neuroflow_hil.vision.tasks import TaskParams, Tasks

SHAPE = (120, 160)
CAR = (slice(50, 70), slice(60, 90))  # rows, columns of the car in the first frame
SHIFT = 3  # px to the right per frame


def _pair(offset: int = 0, noise: float = 1.5, seed: int = 0):
    """A textured car on a plain noisy road, moved SHIFT px right; `offset` brightens the
    second frame (a global light change)."""
    rng = np.random.default_rng(seed)
    road = np.full(SHAPE, 100.0)
    car = rng.integers(150, 250, (20, 30)).astype(np.float64)
    a, b = road.copy(), road.copy()
    a[CAR] = car
    b[CAR[0], CAR[1].start + SHIFT : CAR[1].stop + SHIFT] = car
    b += offset

    def noisy(img):
        return np.clip(img + noise * rng.standard_normal(SHAPE), 0, 255).astype(np.uint8)

    return noisy(a), noisy(b)


def _halo_flow() -> np.ndarray:
    """The car's motion as a smoothing engine reports it: on the car and 8 px around it."""
    flow = np.zeros((*SHAPE, 2), np.float32)
    flow[CAR[0].start - 8 : CAR[0].stop + 8, CAR[1].start - 8 : CAR[1].stop + 8, 0] = SHIFT
    return flow


def _car_mask() -> np.ndarray:
    m = np.zeros(SHAPE, bool)
    m[CAR] = True
    return m


def test_the_evidence_trims_the_halo_to_the_car():
    prev, cur = _pair()
    flow = _halo_flow()
    truth = _car_mask()
    t = Tasks()
    plain = t.segment(flow, None)
    ev = t.evidence(prev, cur)
    assert ev is not None
    trimmed = t.segment(flow, None, evidence=ev)
    # without the frames the halo counts: 46 x 36 px against the car's 30 x 20
    assert metrics.Confusion.of(plain, truth).precision < 0.4
    c = metrics.Confusion.of(trimmed, truth)
    # what it keeps beyond the car: the 3 px it moves into and the 1 px grown (170 px)
    assert c.recall > 0.95 and c.precision > 0.75
    # nothing further than the car's shift (plus the 1 px grown) from the car is moving
    near = np.zeros(SHAPE, bool)
    near[CAR[0].start - 1 : CAR[0].stop + 1, CAR[1].start - 1 : CAR[1].stop + SHIFT + 1] = True
    assert not (trimmed & ~near).any()
    # the tracking box is the car's (and its shift), not the halo's
    (box,) = t.track(flow, None, evidence=ev)
    x, y, w, h = box
    assert abs(x - 60) <= 1 and abs(y - 50) <= 1 and 30 <= w <= 30 + SHIFT + 2 and 20 <= h <= 22
    assert t.track(flow, None) == [(52, 42, 46, 36)]  # the halo's box without the frames


def test_a_sparsely_textured_object_stays_one_box():
    """Where a plain part of an object did not change, the evidence leaves pinholes; the
    closing before the opening keeps the object one box (without it, most of these split)."""
    split = 0
    for seed in range(4):
        rng = np.random.default_rng(seed)
        car = np.full((24, 40), 170.0)
        dots = rng.random(car.shape) < 0.15
        car[dots] = rng.integers(60, 250, int(dots.sum()))
        a, b = np.full(SHAPE, 170.0), np.full(SHAPE, 170.0)
        a[50:74, 60:100] = car
        b[50:74, 61:101] = car
        a, b = (np.clip(x + rng.standard_normal(SHAPE), 0, 255).astype(np.uint8) for x in (a, b))
        flow = np.zeros((*SHAPE, 2), np.float32)
        flow[46:78, 56:105, 0] = 1.0
        t = Tasks()
        (box,) = t.track(flow, None, evidence=t.evidence(a, b))
        assert abs(box[0] - 60) <= 1 and abs(box[1] - 50) <= 1 and 39 <= box[2] <= 43
        bare = Tasks(TaskParams(close_kernel=0))
        split += len(bare.track(flow, None, evidence=bare.evidence(a, b))) > 1
    assert split >= 3


def test_the_evidence_reads_the_noise_and_the_light_change_from_the_pair():
    prev, cur = _pair(offset=12, noise=2.0)
    ev = Tasks().evidence(prev, cur)
    assert ev is not None
    assert ev.offset == 12
    assert ev.level == pytest.approx(5.0 * 2.0 * np.sqrt(2), rel=0.2)  # the difference's s
    # the light change alone is no change: the road away from the car stays still
    changed = ev.changed(slice(0, SHAPE[0]), slice(0, SHAPE[1])) > 0
    assert changed[:40].mean() < 1e-3 and changed[CAR].mean() > 0.5
    # a flat pair without noise still asks for evidence_min_level grey levels
    flat = np.full(SHAPE, 90, np.uint8)
    assert Tasks().evidence(flat, flat).level == TaskParams().evidence_min_level


def test_no_evidence_with_a_moving_camera_or_when_turned_off():
    prev, cur = _pair()
    moving = CameraMotion("translation", np.array([[1, 0, 4.0], [0, 1, 0], [0, 0, 1]]), SHAPE,
                          0.2, 0.0)
    assert moving.moving
    assert Tasks().evidence(prev, cur, moving) is None
    assert Tasks(TaskParams(evidence_px=0)).evidence(prev, cur) is None
    assert Tasks().evidence(prev.astype(np.float32), cur.astype(np.float32)) is None


@pytest.mark.parametrize("field, value", [("evidence_z", -1.0), ("evidence_px", -1),
                                          ("evidence_min_level", -0.5), ("close_kernel", -1)])
def test_bad_evidence_settings_are_refused(field, value):
    with pytest.raises(ConfigError, match=field):
        TaskParams(**{field: value})


def test_sequence_scores_come_from_the_summed_counts():
    """CDnet scores a video from its summed confusion, not as a mean of per-frame scores: a
    frame with one true pixel found and a frame with 99 of 100 missed give F = 4/103 over
    the sequence (the per-frame mean would be 0.51)."""
    a = FrameResult(1, "conventional", confusion=metrics.Confusion(1, 0, 0, 99),
                    scores={"f_measure": 1.0})
    b = FrameResult(2, "conventional", confusion=metrics.Confusion(1, 0, 99, 0),
                    scores={"f_measure": 2 / 101})
    out = _mode_summary([a, b])
    assert out["f_measure"] == pytest.approx(4 / 103)
    assert out["seg_precision"] == 1.0 and out["seg_recall"] == pytest.approx(2 / 101)
    assert metrics.Confusion.total([None, None]) is None
    assert metrics.Confusion.total([a.confusion, None, b.confusion]) == metrics.Confusion(2, 0, 99, 99)


def test_dis_crops_of_a_two_scale_frame_keep_two_scales():
    """A 320 x 240 frame runs two DIS-fast scales; a crop shorter than 192 px runs one, so
    the crops are at least that long (below, they lost slow small cars the frame kept)."""
    eng = DisEngine("fast")
    assert eng.min_long_side_for((240, 320)) == eng.two_scale_long_px == 192
    assert eng.min_long_side_for((120, 160)) == 96  # a one-scale frame: its own rule


def _stream(frames: int, seed: int = 3):
    """A textured car moving SHIFT px right a frame on a plain noisy road, beside a post whose
    edges sway by a fraction of a pixel (their columns flip between two levels each frame)."""
    rng = np.random.default_rng(seed)
    car = rng.integers(150, 250, (20, 30)).astype(np.float64)
    out = []
    for t in range(frames):
        img = np.full(SHAPE, 100.0)
        x0 = 20 + SHIFT * t
        img[50:70, x0 : x0 + 30] = car
        img[20:100, 130:134] = 200.0
        img[20:100, 129] = 150.0 if t % 2 else 100.0
        img[20:100, 134] = 100.0 if t % 2 else 150.0
        out.append(np.clip(img + 1.5 * rng.standard_normal(SHAPE), 0, 255).astype(np.uint8))
    return out


def _stream_flow(x0: int) -> np.ndarray:
    """What an engine reports: the car's motion on it and 8 px round it, and the sway."""
    flow = np.zeros((*SHAPE, 2), np.float32)
    flow[42:78, x0 - 8 : x0 + 38, 0] = SHIFT
    flow[20:100, 126:138, 0] = 0.5
    return flow


def test_the_frames_before_the_pair_drop_sway_and_the_strip_a_car_moves_into():
    frames = _stream(9)
    x0 = 20 + SHIFT * 7  # the car in the pair's first frame
    flow = _stream_flow(x0)
    results = {}
    for history in (0, 8):
        t = Tasks(TaskParams(history_frames=history))
        for a, b in zip(frames[:-1], frames[1:], strict=True):
            ev = t.evidence(a, b)
        assert ev is not None and (ev.old is None) == (history == 0)
        results[history] = t.segment(flow, None, evidence=ev), t.track(flow, None, evidence=ev)
    (mask0, boxes0), (mask8, boxes8) = results[0], results[8]
    # without the older frames the swaying post is moving, and the car's box holds its shift
    assert mask0[20:100, 127:137].sum() > 100
    assert any(x >= 120 for x, *_ in boxes0)
    (car0,) = [b for b in boxes0 if b[0] < 120]
    assert car0[2] >= 30 + SHIFT
    # with them the post is still and the box is the car's in the first frame (1 px grown)
    assert not mask8[:, 120:].any()
    (box,) = boxes8
    x, y, w, h = box
    assert x0 - 1 <= x and x + w <= x0 + 31 and y >= 49 and y + h <= 71  # not the shift
    car = np.zeros(SHAPE, bool)
    car[50:70, x0 : x0 + 30] = True
    c = metrics.Confusion.of(mask8, car)
    assert c.recall > 0.8 and c.precision > 0.85  # the 1 px grown round it


def test_the_frames_held_are_dropped_when_the_camera_moves():
    frames = _stream(4)
    t = Tasks()
    for a, b in zip(frames[:-1], frames[1:], strict=True):
        ev = t.evidence(a, b)
    assert ev is not None and ev.old is frames[0]
    pan = CameraMotion("translation", np.array([[1.0, 0, 5.0], [0, 1.0, 0], [0, 0, 1.0]]), SHAPE)
    assert t.evidence(frames[2], frames[3], pan) is None
    assert t.evidence(frames[2], frames[3]).old is None  # one frame held again: too few
    t.reset()
    assert t.evidence(frames[1], frames[2]).old is None
    with pytest.raises(ConfigError):
        TaskParams(history_frames=-1)
