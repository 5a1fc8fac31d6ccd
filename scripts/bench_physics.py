#!/usr/bin/env python3
"""Cost of the simulated chip's frame step, compiled kernel vs numpy, side by side (JSON).

One 4x4 `Chip.pulse_and_read` on `sim://` (limit checks included, every cell pulsed, 100 us
pulses, as in the vision loop), measured two ways for both paths in one run, the paths
alternating step by step so machine load hits them alike:
  - "hot": back to back;
  - "cold": each step right after a full-frame Farneback call on an 800x800 pair (what the cue
    stage of `neuroflow-hil bench` sees: the flow engine has had the caches).
Cold steps are also split into the driver's limit checks (`Chip._check_pulses`, each after
its own Farneback call) and the model's step alone (`FloatingGateArray.pulse_and_read`).
A 256x256 array (beyond the kernel's size; numpy) is measured hot for comparison with earlier
runs. Medians and 90th percentiles in microseconds; "in_use" says how the frame step ran
(the compiled kernel's extension module or numpy).

    .venv/bin/python scripts/bench_physics.py [--cold-steps 60] [--hot-steps 2000]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import cv2
import numpy as np
from tqdm import tqdm

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.physics import fgt_native

WIDTH_S = 1e-4


def _us(ts: list[float]) -> dict[str, float]:
    a = np.asarray(ts) * 1e6
    return {"median_us": round(float(np.median(a)), 2),
            "p90_us": round(float(np.percentile(a, 90)), 2), "n": len(ts)}


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cold-steps", type=int, default=60)
    ap.add_argument("--hot-steps", type=int, default=2000)
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    frames = [rng.uniform(-10.0, 10.0, (4, 4)) for _ in range(16)]
    chips = {"native": SimChip("sim://?seed=1", seed=1, native=True),
             "numpy": SimChip("sim://?seed=1", seed=1, native=False)}
    img = rng.integers(0, 256, (800, 800), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 3)
    pair = (img, np.roll(img, 5, axis=1))

    def flow() -> None:
        cv2.calcOpticalFlowFarneback(*pair, None, 0.5, 3, 15, 3, 5, 1.2, 0)

    for c in chips.values():  # warm-up: first calls, the kernel's build/load
        for f in frames:
            c.pulse_and_read(f, WIDTH_S)

    hot: dict[str, list[float]] = {k: [] for k in chips}
    for k in range(args.hot_steps):
        for name, c in chips.items():
            f = frames[k % 16]
            hot[name].append(_timed(lambda c=c, f=f: c.pulse_and_read(f, WIDTH_S)))

    cold: dict[str, dict[str, list[float]]] = {
        k: {"step": [], "checks": [], "model_step": []} for k in chips}
    for k in tqdm(range(args.cold_steps), desc="cold steps", unit="step"):
        f = frames[k % 16]
        for name, c in chips.items():
            flow()
            cold[name]["step"].append(_timed(lambda c=c, f=f: c.pulse_and_read(f, WIDTH_S)))
            flow()
            cold[name]["checks"].append(_timed(lambda c=c, f=f: c._check_pulses(f, WIDTH_S)))
            flow()
            m, comp = c.model, c._compliance
            cold[name]["model_step"].append(
                _timed(lambda m=m, f=f, comp=comp: m.pulse_and_read(f, WIDTH_S, 1.0,
                                                                     ceiling_a=comp)))

    big = SimChip("sim://?rows=256&cols=256&seed=1", seed=1, rows=256, cols=256)
    big_frames = [rng.uniform(-10.0, 10.0, (256, 256)) for _ in range(4)]
    for f in big_frames:
        big.pulse_and_read(f, WIDTH_S)
    big_t = [_timed(lambda f=big_frames[k % 4]: big.pulse_and_read(f, WIDTH_S))
             for k in range(max(args.hot_steps // 20, 20))]

    result: dict[str, object] = {"kernel": fgt_native.status(), "array": "4x4",
                                 "pulse_width_s": WIDTH_S}
    for name, c in chips.items():
        result[name] = {"in_use": "extension" if c.model.native else "numpy",
                        "compiled_limit_check": c._peak_abs is not None,
                        "hot": _us(hot[name]),
                        "cold": {part: _us(ts) for part, ts in cold[name].items()}}
    result["ratio_native_over_numpy"] = {
        "hot": round(float(np.median(hot["native"]) / np.median(hot["numpy"])), 3),
        "cold": round(float(np.median(cold["native"]["step"])
                            / np.median(cold["numpy"]["step"])), 3),
    }
    result["256x256"] = {"in_use": "native" if big.model.native else "numpy",
                         "hot": _us(big_t)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
