"""Scoring after the timed frames (`vision.parked`): a parked result gives back the very arrays
its mode produced, so the benchmark's deferred scores equal the scores taken frame by frame."""

from __future__ import annotations

import numpy as np
import pytest

from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.vision import parked
from neuroflow_hil.vision.bench import WARMUP, bench_engine, load_frames
from neuroflow_hil.vision.cues import Roi
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.parked import Patches, ScoreQueue, batch_frames
from neuroflow_hil.vision.pipeline import Pipeline
from neuroflow_hil.vision.synthetic import KINDS


def test_patches_restore_the_array_from_its_rectangles_and_base():
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (40, 60), dtype=np.uint8)
    a = base.copy()
    regions = [Roi(5, 3, 20, 18).slices(), Roi(30, 10, 58, 39).slices()]
    for ys, xs in regions:
        a[ys, xs] = rng.integers(0, 255, a[ys, xs].shape, dtype=np.uint8)
    p = Patches.of(a, regions, base)
    a_before = a.copy()
    a[:] = 0  # the copies do not share memory with the original
    np.testing.assert_array_equal(p.restore(), a_before)
    flow = np.zeros((40, 60, 2), np.float32)
    flow[3:18, 5:20] = 1.5
    np.testing.assert_array_equal(Patches.of(flow, regions[:1]).restore(), flow)
    assert not Patches.of(flow, []).restore().any()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("mode", ["neuromorphic", "conventional"])
def test_a_parked_result_scores_as_it_would_have_at_once(kind, mode):
    frames = load_frames(f"synthetic:{kind}?seed=4", None, 6)
    with open_chip("sim://") as chip:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip if mode == "neuromorphic"
                        else None, mode=mode)
        queue = ScoreQueue(pipe)
        expected = []
        for prev, cur in zip([None, *frames[:-1]], frames, strict=True):
            res = pipe.step(cur)
            if prev is None:
                continue
            arrays = [None if x is None else x.copy() for x in (res.flow, res.prediction,
                                                                 res.mask)]
            expected.append((res, dict(res.scores), arrays))
            res.scores = {}
            queue.park(prev, cur, res)
            assert res.flow is None and res.prediction is None and res.mask is None
        restored = [p.restore() for p in queue._parked]
        for (res, _, arrays), back in zip(expected, restored, strict=True):
            assert back is res
            for want, got in zip(arrays, (back.flow, back.prediction, back.mask), strict=True):
                np.testing.assert_array_equal(got, want)
        queue.flush()
    assert len(queue) == 0
    for res, scores, _ in expected:
        assert res.scores == scores and res.flow is None


def test_bench_scores_equal_frame_by_frame_scores_in_any_batch_size(monkeypatch):
    frames = load_frames("synthetic:grasp?seed=5", None, 7)
    with open_chip("sim://") as chip:
        pipe = Pipeline(make_engine("farneback"), chip=chip)
        direct = [pipe.step(f) for f in frames]
    kept = [r for r, f in zip(direct, frames, strict=True) if r.primed and f.index >= WARMUP]
    want_pa = sum(r.scores["pa"] for r in kept) / len(kept)
    want_recall = sum(r.scores["recall"] for r in kept) / len(kept)
    whole = bench_engine(frames, "farneback")
    assert whole["neuromorphic"]["pa"] == pytest.approx(want_pa, rel=0, abs=0)
    assert whole["recall"] == pytest.approx(want_recall, rel=0, abs=0)
    # A budget of two frames scores in batches of two: the same scores.
    monkeypatch.setattr(parked, "PARK_BUDGET_BYTES", 2 * frames[0].image.size * 10)
    assert batch_frames(frames[0].image.shape) == 2
    small = bench_engine(frames, "farneback", passes="separate")
    for mode in ("conventional", "neuromorphic"):
        for key in ("epe_moving", "ssim", "pa", "iou"):
            assert small[mode][key] == whole[mode][key]
    assert small["recall"] == whole["recall"]
