"""Specks (vision/specks.py): on a still camera, a thing of a few dozen pixels that hardly
moves its cell's mean still makes the cell a strong change; an edge swaying by a fraction of a
pixel does not; the compiled test gives the Python code's answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision.encoder import Encoder, EncoderParams
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.pipeline import Frame, Pipeline

H, W = 240, 320  # 4 x 4 cells of 80 x 60 px, as on a CDnet clip
CAR = (6, 4)  # px (width, height): a distant car
CELL = 1  # row 0, column 1


def _scene(n: int, car: bool = True, line: bool = False, seed: int = 0) -> list[np.ndarray]:
    """A still, textured, noisy scene; `car`: a 6 x 4 px bright block moving 1 px a frame
    through cell (0, 1); `line`: a thin bright vertical line in cell (2, 2) swaying by 0.3 px."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.uniform(60, 190, (H, W)).astype(np.float32), (0, 0), 2.0)
    frames = []
    for t in range(n):
        img = texture.copy()
        if line:
            bar = np.zeros((H, W), np.float32)
            bar[120:180, 200:202] = 120.0
            shift = np.float32([[1, 0, 0.3 * np.sin(0.7 * t)], [0, 1, 0.3 * np.cos(0.45 * t)]])
            img += cv2.warpAffine(bar, shift, (W, H), flags=cv2.INTER_LINEAR)
        if car:
            x, y = 100 + t, 20 + t // 3
            img[y : y + CAR[1], x : x + CAR[0]] = 235.0
        img += rng.normal(0.0, 2.0, (H, W))
        frames.append(np.clip(img + 0.5, 0, 255).astype(np.uint8))
    return frames


def _encode(frames, params: EncoderParams | None = None, native: bool | None = None):
    enc = Encoder((H, W), (4, 4), params, native=native)
    return [enc.encode(a, b) for a, b in zip(frames[:-1], frames[1:], strict=True)]


def test_a_distant_car_makes_its_cell_strong_and_its_box_holds_it():
    frames = _scene(16)
    out = _encode(frames)
    plain = _encode(frames, EncoderParams(speck_z=0))
    for t, (e, p) in enumerate(zip(out, plain, strict=True), start=1):
        # its mean alone: the car moves the cell's mean by far less than the noise floor
        assert p.pulses.ravel()[CELL] > 0 and (p.pulses < 0).sum() == 0, t
        if t < 3:  # the frame two back is held from the third pair on: before, nothing
            # tells sway from motion
            assert e.speck_boxes == ()
        if t < 4:  # two frames back the 1 px/frame car has left one sampled row by 2 px
            continue
        assert e.pulses.ravel()[CELL] < 0 and (e.pulses < 0).sum() == 1, t
        (cell, x0, y0, x1, y1), = e.speck_boxes
        assert cell == CELL
        # the box holds the car where it was and where it is (rows to the sampled ones')
        cx, cy = 100 + t, 20 + t // 3
        assert x0 <= cx - 1 and x1 >= cx + CAR[0] and y0 <= cy and y1 >= cy + CAR[1] - 1, t
        assert (x1 - x0) * (y1 - y0) < 300


def test_a_swaying_thin_edge_and_the_noise_make_no_speck():
    out = _encode(_scene(24, car=False, line=True))
    assert all(e.speck_boxes == () for e in out)
    assert all((e.pulses < 0).sum() == 0 for e in out)


def test_the_car_beside_the_swaying_edge_still_counts():
    out = _encode(_scene(16, line=True))
    assert all([b[0] for b in e.speck_boxes] == [CELL] for e in out[3:])


def test_the_compiled_speck_test_answers_as_the_python_code():
    for frames in (_scene(20), _scene(20, line=True, seed=3), _scene(20, car=False, line=True)):
        native, python = _encode(frames, native=None), _encode(frames, native=False)
        for a, b in zip(native, python, strict=True):
            assert a.speck_boxes == b.speck_boxes
            assert np.array_equal(a.pulses, b.pulses)
            assert list(a.cells) == list(b.cells)


def test_a_moving_camera_forgets_the_frames_held():
    rng = np.random.default_rng(5)
    busy = cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 1.5)
    frames = [np.clip(busy + rng.normal(0.0, 2.0, (H, W)) + 0.5, 0, 255).astype(np.uint8)
              for _ in range(12)]
    enc = Encoder((H, W), (4, 4))
    for a, b in zip(frames[:-1], frames[1:], strict=True):
        enc.encode(a, b)
    assert enc._specks is not None and len(enc._specks._held) == 8
    # the whole textured scene panned by 6 px: the camera moved
    moved = np.roll(frames[-1], 6, axis=1)
    e = enc.encode(frames[-1], moved)
    assert e.camera is not None and e.camera.moving
    assert len(enc._specks._held) == 0 and e.speck_boxes == ()


@pytest.mark.parametrize("setting", ["speck_z=-1", "speck_px=0", "speck_frames=0",
                                     "speck_level=300"])
def test_bad_speck_settings_are_one_line_errors(setting):
    from neuroflow_hil.driver.errors import ConfigError

    with pytest.raises(ConfigError, match="speck"):
        EncoderParams.parse(setting)


def test_the_flow_roi_holds_the_distant_car():
    frames = _scene(16)
    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-fast"), chip=chip, tasks=(), score=False)
        for t, img in enumerate(frames):
            res = pipe.step(Frame(index=t, image=img))
            if t < 4:
                continue
            cx, cy = 100 + t, 20 + t // 3
            assert any(r.x0 <= cx and r.x1 >= cx + CAR[0] and r.y0 <= cy and r.y1 >= cy + CAR[1]
                       for r in res.rois), t
