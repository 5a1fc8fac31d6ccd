"""Each stage of the vision loop on inputs with known answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision import metrics
from neuroflow_hil.vision.colorwheel import flow_to_color, make_colorwheel
from neuroflow_hil.vision.cues import CueDetector, CueParams, Roi, merge_rois, parse_cue_settings
from neuroflow_hil.vision.decoder import current_for_level, decode, decode_float
from neuroflow_hil.vision.encoder import BlockGrid, Encoder, EncoderParams
from neuroflow_hil.vision.flow import DIS_PRESETS, FarnebackEngine, make_engine
from neuroflow_hil.vision.middlebury import read_flo, write_flo
from neuroflow_hil.vision.readout import TemporalArray
from neuroflow_hil.vision.synthetic import SyntheticScene
from neuroflow_hil.vision.tasks import Tasks


def _textured(shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(100 + 10 * rng.standard_normal(shape), 0, 255).astype(np.uint8)


def _square_pair(x0: int, dx: int, size: int = 30, shape=(400, 400)):
    """A bright square moving right by dx over a fixed textured background."""
    bg = _textured(shape)
    a, b = bg.copy(), bg.copy()
    a[150 : 150 + size, x0 : x0 + size] = 220
    b[150 : 150 + size, x0 + dx : x0 + dx + size] = 220
    return a, b


# ----- encoder (Eq. 1-3) -----------------------------------------------------------------
def test_block_grid_means_are_exact():
    img = np.arange(8 * 12, dtype=np.uint8).reshape(8, 12)
    grid = BlockGrid((8, 12), (2, 3))
    want = img.reshape(2, 4, 3, 4).mean(axis=(1, 3))
    np.testing.assert_allclose(grid.mean(img), want, rtol=1e-6)


def test_encoder_signs_strong_change_negative_quiet_positive():
    a, b = _square_pair(x0=215, dx=12)  # the square sits in cell (1, 2) of a 4x4 grid
    enc = Encoder(a.shape, (4, 4))
    out = enc.encode(a, b)
    assert out.pulses[1, 2] < 0  # strong change: potentiate
    quiet = np.ones((4, 4), bool)
    quiet[1, 2] = False
    assert np.all(out.pulses[quiet] > 0)  # mild / no change: depress (forget)
    assert np.all(np.abs(out.pulses) <= 15.0)


def test_encoder_rejects_global_brightness_change():
    a = _textured((400, 400))
    b = np.clip(a.astype(int) + 6, 0, 255).astype(np.uint8)  # lights up by 6 grey levels
    out = Encoder(a.shape, (4, 4)).encode(a, b)  # the camera reference: a brightness model
    assert np.all(out.pulses > 0) and out.offset == 6.0 and not out.camera.moving
    # The frame difference with its common mode rejects it too ...
    cm = Encoder(a.shape, (4, 4), EncoderParams(reference="previous")).encode(a, b)
    assert np.all(cm.pulses > 0)
    # ... and without either the same brightening reads as motion everywhere.
    raw = Encoder(a.shape, (4, 4), EncoderParams(reference="previous",
                                                 common_mode_quantile=None)).encode(a, b)
    assert np.all(raw.pulses < 0)


def test_encoder_paper_literal_block_mean_mode():
    a = np.full((400, 400), 100, np.uint8)
    b = a.copy()
    b[100:200, 300:400] = 200  # cell (1, 3) brightens as a whole
    literal = EncoderParams(change="block-mean", reference="previous", common_mode_quantile=None)
    out = Encoder(a.shape, (4, 4), literal).encode(a, b)
    assert out.pulses[1, 3] < 0 and (out.pulses > 0).sum() == 15
    with pytest.raises(ConfigError):
        Encoder(a.shape, (4, 4), EncoderParams(change="bogus"))
    with pytest.raises(ConfigError, match="needs reference=previous"):
        EncoderParams(change="block-mean")


def test_encoder_cells_equal_the_array_formulas():
    """The per-frame path works on plain floats; it must agree with Eq. 1-3 on arrays."""
    a, b = _square_pair(x0=215, dx=12)
    b = np.clip(b.astype(int) + 3, 0, 255).astype(np.uint8)  # some drift for a common mode
    enc = Encoder(a.shape, (4, 4), EncoderParams(a=1.5, reference="previous"))
    out = enc.encode(a, b)
    want = enc._sampled.mean(cv2.absdiff(b[::4], a[::4]))  # noqa: SLF001 - the sampled grid
    np.testing.assert_allclose(out.change, want, rtol=1e-12)
    assert out.common_mode == np.sort(want.ravel())[3] > 2.0
    np.testing.assert_allclose(out.v, 1.5 * (want - out.common_mode), rtol=1e-12)
    np.testing.assert_allclose(out.pulses, enc.pulses_for(out.v_abs), rtol=0, atol=1e-9)
    assert (out.pulses < 0).sum() == 1


def test_row_sampling_follows_the_cell_height():
    """By default every 4th row, every 8th where each cell keeps >= 25 sampled rows; a given
    row_step is kept where it divides the cell height, so the sampled rows fall into the cells
    as the frame's rows do: otherwise the nearest divisor below it, or above it where the only
    one below is 1 and the cell has the rows for it."""
    a = _textured((800, 800))
    assert Encoder(a.shape, (4, 4)).encode(a, a).row_step == 8  # 200-row cells
    assert Encoder(a.shape, (8, 8)).encode(a, a).row_step == 4  # 100-row cells
    assert Encoder((480, 640), (4, 4)).encode(a[:480, :640], a[:480, :640]).row_step == 4
    assert Encoder(a.shape, (4, 4), EncoderParams(row_step=4)).encode(a, a).row_step == 4
    assert Encoder((12, 12), (4, 4), EncoderParams(row_step=4)).encode(a[:12, :12],
                                                                        a[:12, :12]).row_step == 3
    assert Encoder((480, 640), (32, 32))._step == 3  # 15-row cells
    assert Encoder((480, 640), (64, 64))._step == 1  # 7-row cells: every row
    assert Encoder(a.shape, (32, 32))._step == 5  # 25-row cells
    for grid in ((32, 32), (64, 64)):  # the sampled cells cover the frame's cells' rows
        enc = Encoder((480, 640), grid)
        assert enc._sampled.m * enc._step == enc.grid.m
    with pytest.raises(ConfigError):
        Encoder(a.shape, (4, 4), EncoderParams(row_step=-1))


def test_pulses_follow_eq3_piecewise():
    p = EncoderParams(a=1.0, vth=2.0, plus1=-1.0, bia1=-10.0, plus2=-0.5, bia2=30.0)
    enc = Encoder((4, 4), (4, 4), p)
    got = enc.pulses_for(np.array([0.0, 2.0, 2.5, 4.0, 9.0]))
    np.testing.assert_allclose(got, [15.0, 14.0, -12.5, -14.0, -15.0])  # last one clipped


@settings(max_examples=200, deadline=None)
@given(st.floats(-2.0, 5.0), st.floats(-3.0, 3.0), st.floats(-30.0, 30.0), st.floats(-3.0, 3.0),
       st.floats(-40.0, 40.0), st.floats(1.0, 20.0), st.integers(0, 2**32 - 1))
def test_pulse_table_equals_the_piecewise_formula(vth, plus1, bia1, plus2, bia2, vmax, seed):
    """Eq. 3 runs as one interpolation over its breakpoints; it must equal the branches."""
    p = EncoderParams(vth=vth, plus1=plus1, bia1=bia1, plus2=plus2, bia2=bia2)
    enc = Encoder((8, 8), (4, 4), p, vmax_abs=vmax)
    rng = np.random.default_rng(seed)
    edge = max(vth, 0.0)
    v_abs = np.concatenate([np.abs(rng.normal(0, 20, 64)), [0.0, edge, np.nextafter(edge, 9),
                                                             1e6]])
    want = np.clip(np.where(v_abs > vth, plus1 * (v_abs - bia1), plus2 * (v_abs - bia2)),
                   -vmax, vmax)
    np.testing.assert_allclose(enc.pulses_for(v_abs), want, rtol=0, atol=1e-9)


def test_change_image_survives_the_next_frame():
    """The change image of frame t is still intact after frame t+1 is encoded (the cue stage
    of a frame may run after the next frame arrived)."""
    a, b = _square_pair(x0=215, dx=12)
    enc = Encoder(a.shape, (4, 4))
    first = enc.encode(a, b)
    kept = first.absdiff.copy()
    second = enc.encode(b, b)
    assert np.array_equal(first.absdiff, kept) and not second.absdiff.any()
    assert kept.any()


# ----- decoder (Eq. 4) -------------------------------------------------------------------
def test_decoder_known_values():
    i = np.array([1e-11, 1e-9, 1e-7, 1e-6, 1e-5, 0.0, 1e-13])
    np.testing.assert_array_equal(decode(i), [0, 68, 175, 255, 255, 0, 0])
    levels = np.array([1.0, 68.0, 174.857, 254.0])
    np.testing.assert_allclose(decode_float(current_for_level(levels)), levels, rtol=1e-9)


# ----- chip step ---------------------------------------------------------------------------
def test_readout_flags_strong_cells_and_forgets_them():
    with open_chip("sim://?seed=3") as chip:
        enc = Encoder((400, 400), chip.shape)
        arr = TemporalArray(chip, enc)
        cal = arr.calibrate()
        assert cal.margin > 20
        pulses = enc.pulses_for(np.zeros(chip.shape))
        pulses[2, 1] = enc.pulses_for(np.array([8.0]))[0]
        step = arr.step(pulses)
        assert step.active[2, 1] and step.active.sum() == 1
        assert step.temporal[2, 1] > cal.threshold[2, 1] > np.median(step.temporal)
        assert step.currents[2, 1] > 100 * np.median(step.currents)
        quiet = arr.step(enc.pulses_for(np.zeros(chip.shape)))
        assert not quiet.active.any()  # the next quiet frame forgets the motion


def test_readout_rejects_mismatched_grid():
    with open_chip("sim://?rows=2&cols=2") as chip, pytest.raises(ConfigError):
        TemporalArray(chip, Encoder((400, 400), (4, 4)))


# ----- cues ------------------------------------------------------------------------------
def test_cue_rectangle_for_a_moving_square():
    a, b = _square_pair(x0=215, dx=12)
    enc = Encoder(a.shape, (4, 4), EncoderParams(row_step=1))
    out = enc.encode(a, b)
    det = CueDetector(enc.grid, CueParams(pad_px=8))
    active = out.pulses < 0
    (roi,) = det.detect(active, out.absdiff, out.row_step, out.common_mode)
    # The square covered x 215..256, y 150..179 across both frames; 8 px padding.
    assert (roi.x0, roi.y0, roi.x1, roi.y1) == (215 - 8, 150 - 8, 257 + 8, 180 + 8)
    # Sampling every 4th row (the default) may only widen the rows by less than the step.
    out4 = Encoder(a.shape, (4, 4)).encode(a, b)
    assert out4.row_step == 4 and out4.pulses[1, 2] < 0
    (r4,) = det.detect(out4.pulses < 0, out4.absdiff, out4.row_step, out4.common_mode)
    assert (r4.x0, r4.x1) == (roi.x0, roi.x1)
    assert roi.y0 - 4 < r4.y0 <= roi.y0 and roi.y1 <= r4.y1 < roi.y1 + 4
    untight = CueDetector(enc.grid, CueParams(pad_px=0, tighten=False))
    assert untight.detect(active, out.absdiff, out.row_step) == [Roi(200, 100, 300, 200)]


def test_cue_grows_into_a_neighbour_cell_the_chip_missed():
    a, b = _square_pair(x0=280, dx=12)  # crosses from cell (1, 2) into (1, 3)
    enc = Encoder(a.shape, (4, 4))
    out = enc.encode(a, b)
    active = np.zeros((4, 4), bool)
    active[1, 2] = True  # only one of the two cells flagged
    (roi,) = CueDetector(enc.grid, CueParams(pad_px=0)).detect(active, out.absdiff, out.row_step)
    assert roi.x1 == 280 + 12 + 30 and roi.x0 == 280


def test_connectivity_and_merging():
    grid = BlockGrid((400, 400), (4, 4))
    diag = np.zeros((4, 4), bool)
    diag[0, 0] = diag[1, 1] = True
    assert len(CueDetector(grid, CueParams(connectivity=8)).components(diag)) == 1
    assert len(CueDetector(grid, CueParams(connectivity=4)).components(diag)) == 2
    merged = merge_rois([Roi(0, 0, 10, 10), Roi(5, 5, 20, 20), Roi(50, 50, 60, 60)])
    assert merged == [Roi(0, 0, 20, 20), Roi(50, 50, 60, 60)]
    assert Roi(10, 10, 20, 20).at_least(64, 100, 40) == Roi(0, 0, 64, 40)
    with pytest.raises(ConfigError):
        CueDetector(grid, CueParams(connectivity=6))


# ----- flow --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vehicle_pair():
    scene = SyntheticScene("vehicle", seed=1, n_frames=5)
    return scene.render(3), scene.render(4)


def _roi_and_full(pair, name):
    f0, f1 = pair
    eng = make_engine(name)
    full = eng.calc(f0.image, f1.image)
    x, y, w, h = f0.gt.boxes[0]
    roi = Roi(x - 40, y - 40, x + w + 60, y + h + 40).at_least(eng.min_side_for(f0.shape), 800, 800)
    part = eng.calc_rois(f0.image, f1.image, [roi])
    outside = np.ones(f0.shape, bool)
    outside[roi.slices()] = False
    assert not part[outside].any()  # zero outside the ROI
    return f0, roi, part, full


def test_roi_flow_equals_full_frame_flow_inside_farneback(vehicle_pair):
    f0, roi, part, full = _roi_and_full(vehicle_pair, "farneback")
    inner = Roi(roi.x0 + 32, roi.y0 + 32, roi.x1 - 32, roi.y1 - 32).slices()
    diff = np.abs(part - full).max(axis=2)
    assert float(np.median(diff[inner])) < 0.01
    assert float(diff[f0.gt.mask].mean()) < 0.01  # on the pedestrian: the same flow
    epe_roi = metrics.epe(part, f0.gt.flow, f0.gt.mask)
    assert epe_roi <= 1.01 * metrics.epe(full, f0.gt.flow, f0.gt.mask)


def test_roi_flow_dis_is_close_to_full_frame(vehicle_pair):
    # DIS picks its coarsest scale from the input size, so a crop is not bit-identical.
    f0, _, part, full = _roi_and_full(vehicle_pair, "dis-fast")
    epe_roi = metrics.epe(part, f0.gt.flow, f0.gt.mask)
    assert epe_roi <= 1.5 * metrics.epe(full, f0.gt.flow, f0.gt.mask) + 0.05


@pytest.mark.parametrize("preset", ["fast", "medium"])
def test_dis_crops_on_a_shared_instance_equal_fresh_instances(vehicle_pair, preset):
    """Crops share one DIS instance; a small crop (which lowers DIS's scales for good) must
    not change what the next, larger crop gets: each equals a fresh instance's answer."""
    f0, f1 = vehicle_pair
    eng = make_engine(f"dis-{preset}")
    rois = [Roi(300, 300, 620, 560), Roi(10, 10, 70, 60), Roi(100, 200, 360, 420),
            Roi(400, 20, 440, 50), Roi(300, 300, 620, 560)]
    for r in rois:
        got = eng.calc_rois(f0.image, f1.image, [r])[r.slices()]
        c = eng.crop_of(r, f0.shape)
        ys, xs = c.slices()
        fresh = cv2.DISOpticalFlow_create(DIS_PRESETS[preset]).calc(
            np.ascontiguousarray(f0.image[ys, xs]), np.ascontiguousarray(f1.image[ys, xs]), None)
        np.testing.assert_array_equal(got, fresh[r.y0 - c.y0 : r.y1 - c.y0,
                                                 r.x0 - c.x0 : r.x1 - c.x0])
    assert eng.last_processed_px == eng.crop_of(rois[-1], f0.shape).area
    full = eng.calc(f0.image, f1.image)
    np.testing.assert_array_equal(full, cv2.DISOpticalFlow_create(DIS_PRESETS[preset]).calc(
        f0.image, f1.image, None))
    assert eng.last_processed_px == f0.image.size


@pytest.mark.parametrize(("preset", "multiple"), [("ultrafast", 4), ("fast", 4), ("medium", 2)])
def test_dis_crops_have_sides_dis_scales_exactly(vehicle_pair, preset, multiple):
    """DIS computes at 1 / 2**finest scale and scales its flow back up: each crop is grown to
    sides that are multiples of that (kept in the frame); only the ROI gets its flow."""
    f0, f1 = vehicle_pair
    eng = make_engine(f"dis-{preset}")
    assert eng.side_multiple == multiple
    rois = [Roi(301, 302, 574, 445), Roi(0, 0, 97, 203), Roi(703, 597, 800, 800)]
    field = eng.calc_rois(f0.image, f1.image, rois)
    inside = np.zeros(f0.shape, bool)
    for r in rois:
        c = eng.crop_of(r, f0.shape)
        assert c.width % multiple == 0 and c.height % multiple == 0
        assert c.x0 <= r.x0 and c.y0 <= r.y0 and c.x1 >= r.x1 and c.y1 >= r.y1
        assert min(c.x0, c.y0) >= 0 and max(c.x1, c.y1) <= 800
        assert c.width - r.width < multiple and c.height - r.height < multiple
        inside[r.slices()] = True
    assert eng.last_processed_px == sum(eng.crop_of(r, f0.shape).area for r in rois)
    assert not field[~inside].any()
    # A frame side that is no multiple: a crop as wide as the frame stays the frame.
    odd = np.ascontiguousarray(f0.image[:, :799])
    assert eng.crop_of(Roi(0, 10, 799, 90), odd.shape) == Roi(0, 10, 799, 90 + (-80) % multiple)
    assert make_engine("farneback").crop_of(rois[0], f0.shape) == rois[0]


def test_roi_fields_are_reused_only_when_released_and_stay_zero_outside(vehicle_pair):
    """The assembled field comes from a pool: a field someone still holds (or a slice of it)
    is never overwritten, a released one is reused with only the stale rectangles zeroed."""
    f0, f1 = vehicle_pair
    eng = make_engine("farneback")
    a, b = Roi(300, 300, 600, 600), Roi(100, 50, 400, 350)
    first = eng.calc_rois(f0.image, f1.image, [a])
    kept = first.copy()
    part = first[a.slices()]  # a view keeps the field alive too
    del first
    second = eng.calc_rois(f0.image, f1.image, [b])
    assert not np.shares_memory(second, part)
    np.testing.assert_array_equal(part, kept[a.slices()])
    del part, second
    third = eng.calc_rois(f0.image, f1.image, [b])  # one of the two released fields again
    pool = eng._fields  # noqa: SLF001 - the engine's pool
    assert pool.holds(third) and len(pool) == 2
    outside = np.ones(f0.shape, bool)
    outside[b.slices()] = False
    assert not third[outside].any()  # a's old flow was zeroed where b does not cover it
    # Farneback writes straight into the field from in-place crops: the same numbers as
    # contiguous copies.
    ys, xs = b.slices()
    want = cv2.calcOpticalFlowFarneback(np.ascontiguousarray(f0.image[ys, xs]),
                                        np.ascontiguousarray(f1.image[ys, xs]), None,
                                        *eng.args)
    np.testing.assert_array_equal(third[ys, xs], want)


def test_farneback_min_side_keeps_the_frame_pyramid():
    eng = FarnebackEngine()
    assert eng.min_side_for((800, 800)) == 256  # 3 levels of 0.5 above 32 px
    assert eng.min_side_for((160, 160)) == 128  # the frame itself only gets 2
    with pytest.raises(ConfigError):
        make_engine("nope")


def test_raft_loader_on_a_tiny_model(tmp_path):
    torch = pytest.importorskip("torch")

    class Shift(torch.nn.Module):  # a "RAFT" that answers a constant flow of (1.5, -2)
        def forward(self, a, b):
            flow = torch.zeros(a.shape[0], 2, a.shape[2], a.shape[3])
            flow[:, 0] = 1.5
            flow[:, 1] = -2.0
            return [flow * 0.5, flow]

    path = tmp_path / "tiny.pt"
    torch.jit.script(Shift()).save(str(path))
    eng = make_engine(f"raft:{path}")
    f = eng.calc(np.zeros((20, 30), np.uint8), np.zeros((20, 30), np.uint8))
    assert f.shape == (20, 30, 2) and np.allclose(f[..., 0], 1.5) and np.allclose(f[..., 1], -2)


def test_raft_loader_errors(tmp_path):
    with pytest.raises(ConfigError):
        make_engine(f"raft:{tmp_path / 'missing.pt'}")


# ----- tasks -------------------------------------------------------------------------------
def _square_flow(shape=(200, 200), box=(60, 80, 40, 30), d=(6.0, -3.0)):
    flow = np.zeros((*shape, 2), np.float32)
    x, y, w, h = box
    flow[y : y + h, x : x + w] = d
    return flow


def test_segmentation_and_tracking_find_the_moving_square():
    flow = _square_flow()
    truth = np.zeros((200, 200), bool)
    truth[80:110, 60:100] = True
    t = Tasks()
    mask = t.segment(flow, None)
    assert metrics.pixel_accuracy(mask, truth) > 0.995
    boxes = t.track(flow, None)
    assert boxes == [(60, 80, 40, 30)]
    assert t.track(flow, [Roi(0, 0, 50, 50)]) == []  # nothing moves in that ROI
    assert not t.segment(flow, [Roi(0, 0, 50, 50)]).any()
    # Inside an ROI around the square the mask is the full-frame one, outside it is empty.
    roi = Roi(50, 70, 120, 130)
    part = t.segment(flow, [roi])
    assert part.dtype == np.bool_ and np.array_equal(part[roi.slices()], mask[roi.slices()])
    assert part.sum() == part[roi.slices()].sum() > 0
    # Masks come from a pool: a released one, reused for another ROI, is empty outside it.
    del part
    other = Roi(0, 0, 60, 60)
    again = t.segment(flow, [other])
    assert t._masks.holds(again) and len(t._masks) == 1  # noqa: SLF001 - the task's pool
    assert again.sum() == again[other.slices()].sum() and not again[roi.slices()].any()


def test_what_a_cue_box_cuts_is_not_tracked_but_what_the_frame_cuts_is():
    flow = _square_flow()  # the square (60, 80, 40, 30) moves
    flow[60:140, 110:130] = (0.0, 3.0)  # a post beside it, 20 px wide, also moves
    roi = Roi(50, 70, 114, 120)  # round the square, cutting 4 px off the post
    t = Tasks()
    assert t.track(flow, [roi]) == [(60, 80, 40, 30)]  # no 4 px sliver of the post
    # the segmentation's 3 px opening drops a 2 px sliver, as in the whole frame it would
    assert not t.segment(flow, [Roi(50, 70, 112, 120)])[:, 110:].any()
    # a car entering the frame: 3 rows of it at the top edge, in an ROI touching that edge
    top = np.zeros((200, 200, 2), np.float32)
    top[0:3, 40:80] = (0.0, 4.0)
    assert t.track(top, [Roi(20, 0, 100, 40)]) == [(40, 0, 40, 3)] == t.track(top, None)


def test_prediction_moves_the_object():
    rng = np.random.default_rng(0)
    prev = np.clip(100 + 5 * rng.standard_normal((200, 200)), 0, 255).astype(np.uint8)
    cur = prev.copy()
    prev[80:110, 60:100] = 230
    cur[80:110, 60:100] = prev[80:110, 60:100] * 0 + 100  # uncovered background (flat)
    cur[77:107, 66:106] = 230
    flow = _square_flow(d=(6.0, -3.0))
    pred = Tasks().predict(prev, flow, None)
    assert metrics.ssim(pred[77:107, 66:106], cur[77:107, 66:106]) > 0.99
    assert metrics.ssim(pred, cur) > metrics.ssim(prev, cur)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.5, 8.0))
def test_prediction_splat_equals_the_plain_scatter(seed, spread):
    """Frame t's flow grid is made by splatting each moving pixel's flow to where it lands,
    later pixels winning collisions: the 8-byte-item scatter must equal the plain one."""
    rng = np.random.default_rng(seed)
    prev = rng.integers(0, 256, (60, 80), dtype=np.uint8)
    flow = rng.normal(0, spread, (60, 80, 2)).astype(np.float32)
    flow[rng.random((60, 80)) < 0.3] = 0.0
    roi = Roi(5, 7, 71, 52)
    ys, xs = roi.slices()
    f = flow[ys, xs]
    h, w = f.shape[:2]
    back = f.copy()
    yy, xx = np.nonzero(cv2.magnitude(f[..., 0], f[..., 1]) >= 0.5)
    tx = np.clip(np.rint(xx + f[yy, xx, 0]).astype(np.intp), 0, w - 1)
    ty = np.clip(np.rint(yy + f[yy, xx, 1]).astype(np.intp), 0, h - 1)
    back[ty, tx] = f[yy, xx]
    grid = np.dstack(np.meshgrid(np.arange(80, dtype=np.float32), np.arange(60, dtype=np.float32)))
    want = prev.copy()
    want[ys, xs] = cv2.remap(prev, grid[ys, xs] - back, None, cv2.INTER_LANCZOS4,
                             borderMode=cv2.BORDER_REPLICATE)
    np.testing.assert_array_equal(Tasks().predict(prev, flow, [roi]), want)


# ----- metrics, formats --------------------------------------------------------------------
def test_metrics_known_values():
    f = np.zeros((4, 4, 2), np.float32)
    g = f.copy()
    g[..., 0] = 3.0
    g[..., 1] = 4.0
    assert metrics.epe(f, g) == pytest.approx(5.0)
    img = np.arange(64, dtype=np.uint8).reshape(8, 8) * 3
    assert metrics.ssim(img, img) == pytest.approx(1.0)
    assert metrics.box_iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)
    assert metrics.boxes_iou([(0, 0, 10, 10), (50, 50, 5, 5)], [(0, 0, 10, 10)]) == 0.5
    assert metrics.boxes_iou([], []) is None
    m = np.zeros((10, 10), bool)
    m[2:4, 2:6] = True
    assert metrics.roi_recall(m, [Roi(0, 0, 4, 10)]) == 0.5


def test_box_iou_counts_only_the_evaluated_pixels():
    # an object of 10 x 10 px with CDnet's unknown band of 2 px round it (not evaluated)
    valid = np.ones((40, 40), bool)
    valid[8:22, 8:22] = False
    valid[10:20, 10:20] = True
    gt = [(10, 10, 10, 10)]
    # a box on the band's outer edge: every evaluated pixel of it is the object's
    assert metrics.boxes_iou([(8, 8, 14, 14)], gt, valid) == pytest.approx(1.0)
    assert metrics.boxes_iou([(8, 8, 14, 14)], gt) == pytest.approx(100 / 196)
    # 6 px past the band on the right: 14 x 6 evaluated background pixels count
    assert metrics.boxes_iou([(8, 8, 20, 14)], gt, valid) == pytest.approx(100 / 184)
    # a box inside the object is scored as without the band
    assert metrics.boxes_iou([(10, 10, 5, 10)], gt, valid) == pytest.approx(0.5)
    # a spurious box still costs: (1 + 0) / 2
    assert metrics.boxes_iou([(8, 8, 14, 14), (30, 30, 5, 5)], gt, valid) == pytest.approx(0.5)
    area = metrics.evaluated_area(valid)
    assert area(0, 0, 40, 40) == 40 * 40 - (14 * 14 - 100) and area(-5, -5, 3, 3) == 9


def test_flo_roundtrip_and_unknowns(tmp_path):
    flow = np.random.default_rng(0).standard_normal((5, 7, 2)).astype(np.float32)
    flow[1, 2] = 1e10
    write_flo(tmp_path / "a.flo", flow)
    back, valid = read_flo(tmp_path / "a.flo")
    assert back.shape == (5, 7, 2) and not valid[1, 2] and valid.sum() == 34
    np.testing.assert_array_equal(back[valid], flow[valid])
    (tmp_path / "bad.flo").write_bytes(b"nope" * 4)
    with pytest.raises(ConfigError):
        read_flo(tmp_path / "bad.flo")


def test_colorwheel_coding():
    wheel = make_colorwheel()
    assert wheel.shape == (55, 3) and wheel.max() == 255
    flow = np.zeros((3, 3, 2), np.float32)
    flow[0, 0] = (1.0, 0.0)
    flow[0, 1] = (-1.0, 0.0)
    img = flow_to_color(flow, max_flow=1.0, bgr=False)
    assert (img[1, 1] == 255).all()  # at rest: white
    assert tuple(img[0, 0]) == (255, 0, 0)  # rightward motion is red in Baker et al.
    assert img[0, 1, 0] < 64 and img[0, 1, 2] == 255  # leftward: blue-cyan


# ----- properties ----------------------------------------------------------------------------
rects = st.tuples(st.integers(0, 300), st.integers(0, 300), st.integers(1, 200),
                  st.integers(1, 200)).map(lambda t: Roi(t[0], t[1], t[0] + t[2], t[1] + t[3]))


@settings(max_examples=150, deadline=None)
@given(st.lists(rects, max_size=8))
def test_merged_rois_never_overlap_and_cover_the_inputs(rois):
    merged = merge_rois(rois)
    assert all(not a.overlaps(b) for i, a in enumerate(merged) for b in merged[i + 1 :])
    for r in rois:
        assert any(m.x0 <= r.x0 and m.y0 <= r.y0 and m.x1 >= r.x1 and m.y1 >= r.y1
                   for m in merged)


@settings(max_examples=150, deadline=None)
@given(rects, st.integers(1, 400), st.integers(1, 600), st.integers(1, 600))
def test_grown_rois_stay_in_the_frame(r, side, width, height):
    r = Roi(min(r.x0, width - 1), min(r.y0, height - 1), min(r.x1, width), min(r.y1, height))
    g = r.at_least(side, width, height)
    assert 0 <= g.x0 <= r.x0 and r.x1 <= g.x1 <= width and 0 <= g.y0 <= r.y0
    assert r.y1 <= g.y1 <= height
    assert g.width >= min(side, width) and g.height >= min(side, height)
    lg = r.long_side_at_least(side, width, height)
    assert lg.x0 >= 0 and lg.x1 <= width and lg.y0 >= 0 and lg.y1 <= height
    assert max(lg.width, lg.height) >= min(side, max(width, height))


@settings(max_examples=150, deadline=None)
@given(rects, st.integers(1, 16), st.integers(1, 600), st.integers(1, 600))
def test_rois_grown_to_side_multiples_stay_in_the_frame(r, m, width, height):
    r = Roi(min(r.x0, width - 1), min(r.y0, height - 1), min(r.x1, width), min(r.y1, height))
    g = r.sides_multiple_of(m, width, height)
    assert 0 <= g.x0 <= r.x0 and r.x1 <= g.x1 <= width
    assert 0 <= g.y0 <= r.y0 and r.y1 <= g.y1 <= height
    for side, grown, limit in ((r.width, g.width, width), (r.height, g.height, height)):
        assert grown % m == 0 or grown == limit
        assert grown - side < m


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 100.0), st.floats(-50.0, 50.0))
def test_encoder_pulses_stay_within_the_board_limit(seed, a, bia1):
    rng = np.random.default_rng(seed)
    prev = rng.integers(0, 256, (64, 64), dtype=np.uint8)
    cur = rng.integers(0, 256, (64, 64), dtype=np.uint8)
    enc = Encoder(prev.shape, (4, 4), EncoderParams(a=a, bia1=bia1), vmax_abs=15.0)
    pulses = enc.encode(prev, cur).pulses
    assert np.all(np.isfinite(pulses)) and np.abs(pulses).max() <= 15.0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 300), max_size=40), st.integers(0, 60))
def test_runs_split_exactly_at_gaps(values, gap):
    from neuroflow_hil.vision.cues import _runs

    idx = np.unique(np.array(values, dtype=np.intp))
    want, start = [], None
    for k, v in enumerate(idx.tolist()):
        if start is None:
            start = v
        elif v - idx[k - 1] > gap:
            want.append((start, int(idx[k - 1])))
            start = v
    if start is not None:
        want.append((start, int(idx[-1])))
    assert _runs(idx, gap) == want


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.integers(0, 2**32 - 1), st.sampled_from([4, 8]))
def test_grid_components_equal_opencv(rows, cols, seed, connectivity):
    """The per-frame components on the array grid (plain Python) give OpenCV's boxes (the
    order may differ at 8-connectivity; ROIs are merged and sorted afterwards)."""
    from neuroflow_hil.vision.cues import _grid_components

    cells = np.random.default_rng(seed).random((rows, cols)) < 0.45
    n, _, stats, _ = cv2.connectedComponentsWithStats(cells.astype(np.uint8),
                                                      connectivity=connectivity)
    want = [(int(s[1]), int(s[0]), int(s[1] + s[3] - 1), int(s[0] + s[2] - 1))
            for s in stats[1:n]]
    assert sorted(_grid_components(cells.tolist(), connectivity)) == sorted(want)


def test_settings_parse_to_each_fields_type():
    p = EncoderParams.parse("vth=2,row_step=8,change=block-mean,common_mode_quantile=none,"
                            "reference=previous")
    assert (p.vth, p.row_step, p.change, p.common_mode_quantile) == (2.0, 8, "block-mean", None)
    assert p.reference == "previous" and EncoderParams.parse("noise_z=4").noise_z == 4.0
    assert isinstance(p.vth, float) and isinstance(p.row_step, int)
    assert parse_cue_settings(" tighten = off , pad_px=24,min_share=0.2 ") == {
        "tighten": False, "pad_px": 24, "min_share": 0.2}
    assert parse_cue_settings("") == {}
    for bad in ("row_step=1.5", "pad_px=none", "tighten=2", "=3"):
        with pytest.raises(ConfigError):
            EncoderParams.parse(bad) if bad.startswith("row") else parse_cue_settings(bad)


@pytest.mark.parametrize("bad, says", [
    ("a=0", "a must be positive"), ("width_s=-1e-4", "width_s must be positive"),
    ("row_step=-1", "row_step must be non-negative"), ("vth=nan", "vth must be a finite"),
    ("bia2=inf", "bia2 must be a finite"), ("change=blocks", "change must be mean-abs or"),
    ("common_mode_quantile=1.5", "common_mode_quantile must be between 0 and 1"),
])
def test_encoder_settings_out_of_range_are_refused_naming_the_setting(bad, says):
    with pytest.raises(ConfigError, match=says):
        EncoderParams.parse(bad)
    with pytest.raises(ConfigError, match=says):  # made in code, not parsed: the same check
        key, value = bad.split("=")
        EncoderParams(**{key: value if key == "change" else float(value)})


@pytest.mark.parametrize("bad, says", [
    ("connectivity=6", "connectivity must be 4 or 8"), ("pad_px=-5", "pad_px must be non-neg"),
    ("split_gap_px=-1", "split_gap_px must be non-negative"),
    ("min_share=1.5", "min_share must be between 0 and 1"),
    ("band_share=-0.1", "band_share must be between 0 and 1"),
    ("noise_factor=nan", "noise_factor must be a finite"),
])
def test_cue_settings_out_of_range_are_refused_naming_the_setting(bad, says):
    with pytest.raises(ConfigError, match=says):
        parse_cue_settings(bad)
    key = bad.split("=")[0]
    good = "4" if key == "connectivity" else "1"
    assert parse_cue_settings(f"{key}={good}") == {key: int(good)}  # in range: taken
