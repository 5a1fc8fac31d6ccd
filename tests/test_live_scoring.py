"""Scores of a real-time run come from a thread off the loop's path: the same scores as
inline scoring for the frames it takes, and a run that never waits for them."""

from __future__ import annotations

import threading

import numpy as np

from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.live.runner import RunConfig, run_configured
from neuroflow_hil.live.scoring import ScoreWorker
from neuroflow_hil.vision.flow import make_engine
from neuroflow_hil.vision.pipeline import Pipeline
from neuroflow_hil.vision.sources import open_source


def test_the_worker_gives_the_inline_scores():
    frames = list(open_source("synthetic:vehicle?frames=8&seed=3"))
    with open_chip("sim://?seed=1") as chip:
        inline = Pipeline(make_engine("dis-ultrafast"), chip=chip)
        want = [inline.step(f).scores for f in frames]
    done = threading.Event()
    got: dict[int, dict] = {}

    def scored(res):
        got[res.index] = dict(res.scores)
        done.set()

    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip, score=False)
        worker = ScoreWorker(pipe, scored)
        prev = None
        for f in frames:
            res = pipe.step(f)
            assert res.scores == {}  # nothing scored on the loop's path
            if prev is not None:
                done.clear()
                assert worker.offer(prev, f, res)
                assert done.wait(30)  # idle again: the next offer is taken
            prev = f
        worker.close()
    assert sorted(got) == list(range(1, 8)) and worker.summary()["scored"] == 7
    for i, scores in got.items():
        assert scores.keys() == want[i].keys()
        for key, value in scores.items():
            assert value == want[i][key] or (value is not None and want[i][key] is not None
                                             and np.isclose(value, want[i][key])), key


def test_a_busy_worker_skips_instead_of_waiting():
    frames = list(open_source("synthetic:uav?frames=4&seed=1"))
    release = threading.Event()

    def slow(_res):
        release.wait(10)  # a scoring that takes long

    with open_chip("sim://?seed=1") as chip:
        pipe = Pipeline(make_engine("dis-ultrafast"), chip=chip, score=False)
        results = [pipe.step(f) for f in frames]
        worker = ScoreWorker(pipe, slow)
        assert worker.offer(frames[0], frames[1], results[1])
        # while it works on that one, the others are skipped at once
        assert not worker.offer(frames[1], frames[2], results[2])
        assert not worker.offer(frames[2], frames[3], results[3])
        release.set()
        worker.close()
    assert worker.summary() == {"scored": 1, "offered": 3}


def test_a_realtime_run_scores_off_the_loop(tmp_path):
    cfg = RunConfig(source="synthetic:vehicle", out_dir=tmp_path / "out", progress=False,
                    score=True, engine="dis-ultrafast", task="all", frames=40,
                    realtime=True, fps=20.0)
    s = run_configured(cfg, say=lambda _m: None).summary
    assert s["scoring"] == "off the loop (a sample)"
    assert s["offered"] == 39 and 0 < s["scored"] <= 39
    assert s["drops"] == 0 and s["chip_state"] == "safe"
    assert s["recall"] >= 0.99 and 0.9 < s["pa"] <= 1.0  # the scores of the sampled frames
    # free-running too: the loop does not wait; without scoring, nothing is offered
    free = RunConfig(source="synthetic:vehicle", out_dir=tmp_path / "free", progress=False,
                     score=True, engine="dis-ultrafast", task="all", frames=10)
    s = run_configured(free, say=lambda _m: None).summary
    assert s["scoring"] == "off the loop (a sample)" and s["offered"] == 9
    off = RunConfig(source="synthetic:vehicle", out_dir=tmp_path / "off", progress=False,
                    score=False, engine="dis-ultrafast", task="all", frames=10)
    s = run_configured(off, say=lambda _m: None).summary
    assert s["scoring"] == "off" and s["scored"] == 0 and s["recall"] is None
