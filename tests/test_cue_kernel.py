"""The compiled cue stage (native/cue_kernel.c) gives the Python code's results bit for bit:
Eq. 1-3 (cells, common mode, pulses, change image) and the ROIs and cue boxes, on every
synthetic scene, the real traffic video and random inputs; and it is the one in use here."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision import cue_kernel
from neuroflow_hil.vision.camera import CameraMotion, ToleratedReference
from neuroflow_hil.vision.cues import CueDetector, CueParams
from neuroflow_hil.vision.encoder import BlockGrid, Encoder, EncoderParams
from neuroflow_hil.vision.readout import TemporalArray
from neuroflow_hil.vision.sources import open_source

SCENES = ("synthetic:vehicle", "synthetic:uav", "synthetic:pingpong", "synthetic:grasp")


def test_the_kernel_is_built_and_used_here():
    # CI has a C compiler (it builds the firmware): the compiled path must be the one tested.
    assert cue_kernel.available()
    enc = Encoder((800, 800), (4, 4))
    assert enc.native and CueDetector(enc.grid).native
    assert not Encoder((800, 800), (4, 4), native=False).native
    assert not CueDetector(enc.grid, native=False).native
    # Settings the kernel does not cover keep the Python code, or say why if forced.
    assert not Encoder((800, 800), (4, 4), EncoderParams(change="block-mean",
                                                         reference="previous")).native
    assert not CueDetector(enc.grid, CueParams(expand_cells=1)).native
    with pytest.raises(ConfigError):
        CueDetector(enc.grid, CueParams(expand_cells=1), native=True)
    # More cells than the kernel's scratch holds (it says how many): the Python code.
    assert cue_kernel.available(4096) and not cue_kernel.available(4097)
    big = Encoder((650, 650), (65, 65))
    assert not big.native and not CueDetector(big.grid).native
    assert Encoder((640, 640), (64, 64)).native


def _same_encoding(a, b) -> None:
    assert list(a.cells) == list(b.cells)
    assert a.common_mode == b.common_mode
    assert np.array_equal(a.pulses, b.pulses) and a.pulses.shape == b.pulses.shape
    assert np.array_equal(a.absdiff, b.absdiff)
    assert a.speck_boxes == b.speck_boxes


def _compare_loop(frames, chip_url: str, params: CueParams | None = None) -> int:
    """Runs the cue stage natively and in Python on the same frames (one chip each, same
    seed, so the same currents) and checks every output; returns the frames with ROIs."""
    shape = frames[0].shape
    with open_chip(chip_url) as c1, open_chip(chip_url) as c2:
        encs = [Encoder(shape, c1.shape, vmax_abs=c1.limits.vgs_max_abs_v, native=n)
                for n in (True, False)]
        arrays = [TemporalArray(c, e) for c, e in zip((c1, c2), encs, strict=True)]
        for arr in arrays:
            arr.calibrate()
        dets = [CueDetector(encs[0].grid, params or CueParams(pad_px=16, min_side_px=128),
                            native=n) for n in (True, False)]
        with_rois = 0
        for prev, cur in zip(frames[:-1], frames[1:], strict=True):
            out = [e.encode(prev, cur) for e in encs]
            _same_encoding(*out)
            currents = [arr.read(o.pulses) for arr, o in zip(arrays, out, strict=True)]
            assert np.array_equal(*currents)
            got = [d.detect_currents(i, arr.threshold_a, o.absdiff, o.row_step, o.common_mode)
                   for d, i, arr, o in zip(dets, currents, arrays, out, strict=True)]
            (act_n, rois_n, cores_n), (act_p, rois_p, cores_p) = got
            assert np.array_equal(act_n, act_p) and act_n.dtype == np.bool_
            assert rois_n == rois_p and cores_n == cores_p
            with_rois += bool(rois_n)
    return with_rois


@pytest.mark.parametrize("scene", SCENES)
def test_native_equals_python_on_the_synthetic_scenes(scene):
    with open_source(scene, max_frames=14) as src:
        frames = [f.image for f in src]
    assert _compare_loop(frames, "sim://?seed=3") >= 8  # the comparison saw real cues


def test_native_equals_python_on_the_traffic_video(fixture_data):
    video = fixture_data / "videos" / "traffic_highway_cut.avi"
    with open_source(str(video), max_frames=12) as src:
        frames = [f.image for f in src]
    assert _compare_loop(frames, "sim://?seed=1") >= 1


def test_pipeline_results_are_the_same_either_way():
    """The whole loop with every kernel on and with all off (NEUROFLOW_HIL_NATIVE=0): the
    same ROIs and recall on every frame."""
    results = []
    for native in ("1", "0"):
        code = (
            "import json,sys\n"
            "from neuroflow_hil.driver.registry import open_chip\n"
            "from neuroflow_hil.vision.flow import make_engine\n"
            "from neuroflow_hil.vision.pipeline import Pipeline\n"
            "from neuroflow_hil.vision.sources import open_source\n"
            "out=[]\n"
            "with open_chip('sim://?seed=2') as chip, open_source('synthetic:pingpong',"
            " max_frames=8) as src:\n"
            "    pipe=Pipeline(make_engine('farneback'),chip=chip)\n"
            "    for f in src:\n"
            "        r=pipe.step(f)\n"
            "        out.append([[list(map(int,(b.x0,b.y0,b.x1,b.y1))) for b in r.rois],"
            " r.scores.get('recall')])\n"
            "    out.append(pipe._encoder.native)\n"
            "json.dump(out,sys.stdout)\n")
        env = dict(os.environ, NEUROFLOW_HIL_NATIVE=native)
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=env, timeout=300, check=True)
        results.append(res.stdout)

    native_run, python_run = (json.loads(r) for r in results)
    assert native_run[-1] is True and python_run[-1] is False  # each ran the path it names
    assert native_run[:-1] == python_run[:-1] and len(native_run) == 9


def test_views_and_other_dtypes():
    """A cropped view (row stride larger than the width) goes through the kernel as it is;
    a frame it cannot read (float) takes the Python code; the results agree."""
    rng = np.random.default_rng(0)
    big = rng.integers(0, 255, (2, 500, 520), dtype=np.uint8)
    a, b = big[0, 10:490, 7:507], big[1, 10:490, 7:507]
    assert a.strides[0] == 520
    nat, py = Encoder(a.shape, (4, 4), native=True), Encoder(a.shape, (4, 4), native=False)
    _same_encoding(nat.encode(a, b), py.encode(np.ascontiguousarray(a), np.ascontiguousarray(b)))
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    _same_encoding(nat.encode(fa, fb), py.encode(fa, fb))


def _scene(rng: np.random.Generator, shape, boxes, noise):
    """A frame pair: textured background, moving rectangles, sparse noise pixels."""
    h, w = shape
    a = rng.integers(0, 256, shape, dtype=np.uint8)
    b = a.copy()
    for x0, y0, bw, bh, dx in boxes:
        x0, y0 = x0 % w, y0 % h
        patch = rng.integers(0, 256, (min(bh, h - y0), min(bw, w - x0)), dtype=np.uint8)
        b[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
        x1 = min(x0 + dx, w - 1)
        b[y0 : y0 + patch.shape[0], x1 : x1 + patch.shape[1]][...] = \
            patch[:, : b[y0 : y0 + patch.shape[0], x1 : x1 + patch.shape[1]].shape[1]]
    flip = rng.random(shape) < noise
    b[flip] = rng.integers(0, 256, int(flip.sum()), dtype=np.uint8)
    return a, b


@settings(max_examples=250, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    grid=st.tuples(st.integers(1, 6), st.integers(1, 6)),
    shape=st.tuples(st.integers(40, 260), st.integers(40, 260)),
    boxes=st.lists(st.tuples(st.integers(0, 300), st.integers(0, 300), st.integers(2, 90),
                             st.integers(2, 90), st.integers(0, 30)), max_size=4),
    noise=st.sampled_from([0.0, 0.001, 0.02]),
    step=st.sampled_from([1, 2, 4, 7]),
    connectivity=st.sampled_from([4, 8]),
    pads=st.tuples(st.integers(0, 40), st.integers(0, 20), st.integers(0, 200),
                   st.integers(0, 200)),
    split=st.tuples(st.integers(0, 60), st.integers(0, 6), st.integers(0, 30)),
    levels=st.tuples(st.sampled_from([0.0, 3.5, 8.0, 40.0, 300.0]),
                     st.sampled_from([0.0, 2.0, 6.0]), st.sampled_from([0.0, 0.1, 0.5]),
                     st.sampled_from([0.0, 0.05, 0.5])),
    min_count=st.integers(0, 5),
    tighten=st.booleans(),
    density=st.floats(0.0, 1.0),
)
def test_native_equals_python_on_random_inputs(seed, grid, shape, boxes, noise, step,
                                               connectivity, pads, split, levels, min_count,
                                               tighten, density):
    R, C = grid
    if shape[0] < R or shape[1] < C:
        return
    rng = np.random.default_rng(seed)
    a, b = _scene(rng, shape, boxes, noise)
    eparams = EncoderParams(row_step=step, common_mode_quantile=float(rng.choice([0.0, 0.25, 0.9])))
    encs = [Encoder(shape, grid, eparams, native=n) for n in (True, False)]
    out = [e.encode(a, b) for e in encs]
    _same_encoding(*out)
    o = out[0]
    params = CueParams(connectivity=connectivity, pad_px=pads[0], task_pad_px=pads[1],
                       min_side_px=pads[2], min_long_side_px=pads[3], split_gap_px=split[0],
                       min_band_px=split[1], grow_margin_px=split[2], min_level=levels[0],
                       noise_factor=levels[1], min_share=levels[2], band_share=levels[3],
                       min_count=min_count, tighten=tighten)
    currents = rng.random(grid)
    threshold = np.full(grid, 1.0 - density)
    change = o.absdiff if rng.random() < 0.9 else None
    got = [CueDetector(BlockGrid(shape, grid), params, native=n).detect_currents(
        currents, threshold, change, o.row_step, o.common_mode) for n in (True, False)]
    assert np.array_equal(got[0][0], got[1][0])
    assert got[0][1] == got[1][1] and got[0][2] == got[1][2]


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shape=st.tuples(st.integers(1, 70), st.integers(1, 90)),
       step=st.integers(1, 9), px=st.integers(1, 3), offset=st.integers(-255, 255),
       spread=st.sampled_from([0.0, 0.5, 4.0, 60.0]), still=st.booleans())
def test_tolerated_reference_native_equals_numpy(seed, shape, step, px, offset, spread, still):
    """The compiled tolerated reference against its numpy twin, byte for byte: homographies
    from none to far outside the frame, any step, tolerance and brightness offset."""
    rng = np.random.default_rng(seed)
    h, w = shape
    prev, cur = (rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(2))
    a, s = np.deg2rad(rng.normal(0, 3)), 1 + rng.normal(0, 0.03)
    m = np.array([[s * np.cos(a), -s * np.sin(a), rng.normal(0, spread)],
                  [s * np.sin(a), s * np.cos(a), rng.normal(0, spread)],
                  [rng.normal(0, 1e-3 / max(h, w)), rng.normal(0, 1e-3 / max(h, w)), 1.0]])
    motion = CameraMotion.still(shape) if still else CameraMotion("homography", m, shape)
    rows = -(-h // step)
    got = []
    for native in (None, False):
        out = np.zeros((rows, w), np.uint8)
        ToleratedReference(px, native=native).write(motion, prev, cur, step, out,
                                                              offset)
        got.append(out)
    assert np.array_equal(*got)


def test_tolerated_reference_kernel_is_used_and_reads_views():
    """The kernel is the one in use here; a cropped view goes through it, a float frame
    takes the numpy code, with the same result."""
    assert cue_kernel.tolerated() is not None
    rng = np.random.default_rng(2)
    big = rng.integers(0, 256, (60, 90), dtype=np.uint8)
    prev, cur = big[5:45, 10:70], big[10:50, 20:80]
    m = np.eye(3)
    m[0, 2], m[1, 2] = 2.6, -1.4
    motion = CameraMotion("translation", m, prev.shape)
    outs = [np.zeros((10, 60), np.uint8) for _ in range(3)]
    ToleratedReference().write(motion, prev, cur, 4, outs[0])
    ToleratedReference(native=False).write(motion, prev, cur, 4, outs[1])
    ToleratedReference().write(motion, prev.astype(np.float32), cur, 4, outs[2])
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], outs[2])


def test_python_fallback_when_turned_off():
    code = ("from neuroflow_hil.vision.encoder import Encoder\n"
            "from neuroflow_hil import native\n"
            "print(Encoder((100, 100), (4, 4)).native, native.status('cue_module'))\n")
    env = dict(os.environ, NEUROFLOW_HIL_NATIVE="0")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120, check=True)
    assert res.stdout.split()[0] == "False" and "python" in res.stdout


def test_detect_currents_takes_any_array_the_python_code_takes():
    """Currents of another type or layout than the chip's float64 go to the Python code,
    with the same answer as the kernel gives on float64."""
    with open_source("synthetic:vehicle", max_frames=4) as src:
        frames = [f.image for f in src]
    enc = Encoder(frames[0].shape, (4, 4))
    out = enc.encode(frames[2], frames[3])
    det = CueDetector(enc.grid, CueParams(pad_px=16))
    currents = np.where(out.pulses < 0, 1e-5, 1e-9)
    threshold = np.full((4, 4), 1e-7)
    want = det.detect_currents(currents, threshold, out.absdiff, out.row_step, out.common_mode)
    assert want[1], "the vehicle pair must give a cue"
    wide = np.zeros((4, 8))
    wide[:, ::2] = currents
    for other in (currents.astype(np.float32), wide[:, ::2], currents.astype(">f8")):
        got = det.detect_currents(other, threshold, out.absdiff, out.row_step, out.common_mode)
        assert np.array_equal(got[0], want[0]) and got[1:] == want[1:]
