#!/usr/bin/env python3
"""Cost of one pulse-and-read frame step on the simulated chip, by array size (JSON).

Measured through the public `Chip.pulse_and_read` (limit checks included) with every cell
pulsed, as in the vision loop. Prints medians in µs and a least-squares line
`step_us = fixed_us + per_cell_ns * cells / 1000` over the sizes.

    .venv/bin/python scripts/bench_sim.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from neuroflow_hil import open_chip

SIZES = (4, 16, 64, 128, 256)


def step_times(n: int, repeats: int) -> list[float]:
    rng = np.random.default_rng(0)
    with open_chip(f"sim://?rows={n}&cols={n}&seed=1") as chip:
        frames = [rng.uniform(-10.0, 10.0, (n, n)) for _ in range(8)]
        for f in frames:  # warm-up
            chip.pulse_and_read(f, 1e-4)
        out = []
        for k in range(repeats):
            t0 = time.perf_counter()
            chip.pulse_and_read(frames[k % 8], 1e-4)
            out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=400)
    args = ap.parse_args()
    result: dict[str, object] = {}
    cells, medians = [], []
    for n in SIZES:
        reps = args.repeats if n <= 64 else max(args.repeats // 4, 20)
        t = np.asarray(step_times(n, reps)) * 1e6
        result[f"{n}x{n}"] = {
            "cells": n * n,
            "step_us_median": round(float(np.median(t)), 2),
            "step_us_p90": round(float(np.percentile(t, 90)), 2),
            "repeats": reps,
        }
        cells.append(n * n)
        medians.append(float(np.median(t)))
    slope, intercept = np.polyfit(cells, medians, 1)
    pred = np.polyval([slope, intercept], cells)
    ss_res = float(np.sum((np.asarray(medians) - pred) ** 2))
    ss_tot = float(np.sum((np.asarray(medians) - np.mean(medians)) ** 2))
    result["linear_fit"] = {
        "fixed_us": round(float(intercept), 2),
        "per_cell_ns": round(float(slope) * 1e3, 3),
        "r2": round(1 - ss_res / ss_tot, 5),
    }
    result["targets"] = {"4x4_us_max": 50, "256x256_us_max": 2000}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
