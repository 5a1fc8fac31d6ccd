"""The synthetic scenes' renderer: a stand-in camera cheap enough for the live loop's capture
thread, deterministic from the seed, with its ground truth and its nuisances (drift, noise,
sway) intact. Its speed is measured by scripts/bench_live.py, not here."""

from __future__ import annotations

import numpy as np
import pytest

from neuroflow_hil.vision.synthetic import KINDS, Nuisance, SyntheticScene


@pytest.mark.parametrize("kind", KINDS)
def test_the_same_seed_renders_the_same_frames_and_truth(kind):
    a, b = SyntheticScene(kind, seed=5, n_frames=6), SyntheticScene(kind, seed=5, n_frames=6)
    other = SyntheticScene(kind, seed=6, n_frames=6)
    for t in (0, 3, 5):
        fa, fb, fo = a.render(t), b.render(t), other.render(t)
        assert fa.image.dtype == np.uint8 and fa.image.shape == (a.height, a.width)
        assert np.array_equal(fa.image, fb.image) and not np.array_equal(fa.image, fo.image)
        assert np.array_equal(fa.gt.mask, fb.gt.mask) and fa.gt.boxes == fb.gt.boxes
        assert np.array_equal(fa.gt.flow, fb.gt.flow)
    # a frame rendered again, or out of order, is the same frame
    assert np.array_equal(a.render(2).image, b.render(2).image)


def test_the_flow_truth_is_built_when_asked_and_is_exact():
    scene = SyntheticScene("vehicle", seed=1, n_frames=8)
    f = scene.render(4)
    assert f.gt._flow is None  # not built yet: the live loop may never score this frame
    flow = f.gt.flow
    assert flow is f.gt.flow  # built once
    sx, sy = scene._sway(4)
    nx, ny = scene._sway(5)
    still = ~f.gt.mask
    np.testing.assert_allclose(flow[still], [[nx - sx, ny - sy]] * int(still.sum()), atol=1e-6)
    sprite = scene.sprites[0]
    step = sprite.path[5] - sprite.path[4]
    assert np.all(flow[f.gt.mask] == step.astype(np.float32))
    assert (f.gt.moving_flow_mask() == f.gt.mask).all()  # the sway stays under 0.5 px


def test_the_nuisances_are_there():
    quiet = Nuisance(noise_sigma=0.0, gain_drift=0.0, offset_drift=0.0, sway_px=0.0)
    base = SyntheticScene("pingpong", seed=2, n_frames=40, nuisance=quiet, objects=0)
    noisy = SyntheticScene("pingpong", seed=2, n_frames=40,
                           nuisance=Nuisance(noise_sigma=3.0, gain_drift=0.0, offset_drift=0.0,
                                             sway_px=0.0), objects=0)
    d = noisy.render(7).image.astype(np.float32) - base.render(7).image
    assert abs(float(d.mean())) < 0.1 and 2.8 < float(d.std()) < 3.2  # sigma 3, rounded
    # the noise changes from frame to frame
    d2 = noisy.render(8).image.astype(np.float32) - base.render(8).image
    assert abs(float(np.corrcoef(d.ravel(), d2.ravel())[0, 1])) < 0.05
    drift = SyntheticScene("pingpong", seed=2, n_frames=40, objects=0,
                           nuisance=Nuisance(noise_sigma=0.0, gain_drift=0.004,
                                             offset_drift=0.5, sway_px=0.0))
    m0 = float(drift.render(0).image.mean())
    m30 = float(drift.render(30).image.mean())
    assert m30 - m0 == pytest.approx(m0 * 0.004 * 30 + 0.5 * 30, abs=1.0)
    sway = SyntheticScene("pingpong", seed=2, n_frames=40, objects=0,
                          nuisance=Nuisance(noise_sigma=0.0, gain_drift=0.0, offset_drift=0.0,
                                            sway_px=0.3))
    frames = [sway.render(t).image for t in range(4)]
    assert all(not np.array_equal(frames[0], f) for f in frames[1:])
    assert max(int(np.abs(f.astype(int) - frames[0]).max()) for f in frames[1:]) < 80
