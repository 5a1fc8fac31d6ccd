#!/usr/bin/env python3
"""What the crash-safe run store costs, and how long the Fig. 2 set and a fit take (JSON).

* `commit_us_per_step`: median time to commit one step of 16 points (one transaction,
  synchronous=FULL in WAL mode), in a fresh database.
* `endurance_store_ratio`: the endurance procedure (2,000 cycles, reads every 100) streamed
  into the store, divided by the bare `protocols.endurance` call on the same simulated chip;
  both measured side by side in one run, medians of the repeats.
* `all_sim_s`: `characterize all` on `sim://` (the nine Fig. 2 runs), median wall time.
* `fit_s`: `calibrate` over transfer, pulse-train, amplitude, width and retention runs.

    .venv/bin/python scripts/bench_characterization.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization import protocols
from neuroflow_hil.characterization.fit import fit_calibration, make_target
from neuroflow_hil.characterization.procedures import ALL_SEQUENCE, run_procedure
from neuroflow_hil.characterization.store import Point, RunStore
from neuroflow_hil.physics.calibration import load_calibration


def commit_times(db: Path, steps: int) -> list[float]:
    with RunStore(db) as store:
        run = store.create_run("endurance", {}, "sim://", {}, steps)
        out = []
        for s in range(steps):
            pts = [Point(s, "high", i // 4, i % 4, float(s), 1e-5) for i in range(16)]
            t0 = time.perf_counter()
            store.add_step(run, pts)
            out.append(time.perf_counter() - t0)
    return out


def endurance_pair(db: Path) -> tuple[float, float]:
    params = {"cycles": 2000, "read_every": 100}
    with RunStore(db) as store, SimChip("sim://?seed=1", seed=1) as chip:
        t0 = time.perf_counter()
        run_procedure(chip, store, "endurance", params, progress=False)
        stored = time.perf_counter() - t0
    with SimChip("sim://?seed=1", seed=1) as chip:
        t0 = time.perf_counter()
        protocols.endurance(chip, cycles=2000, read_every=100)
        bare = time.perf_counter() - t0
    return stored, bare


def all_time(db: Path) -> float:
    with RunStore(db) as store, SimChip() as chip:
        t0 = time.perf_counter()
        for name, params in ALL_SEQUENCE:
            run_procedure(chip, store, name, params, progress=False)
        return time.perf_counter() - t0


def fit_time(db: Path) -> tuple[float, int]:
    with RunStore(db) as store:
        ids = []
        for name, params in (
            ("transfer", {"step_v": 0.2}),
            ("pulse-train", {}),
            ("amplitude", {}),
            ("width", {}),
            ("retention", {"per_decade": 2}),
        ):
            with SimChip("sim://?seed=3", seed=3) as chip:
                ids.append(run_procedure(chip, store, name, params, progress=False).run_id)
        targets = [make_target(store.get_run(i), store.points(i)) for i in ids]
    t0 = time.perf_counter()
    res = fit_calibration(targets, load_calibration())
    return time.perf_counter() - t0, res.evaluations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        commits = commit_times(d / "commit.db", 500)
        pairs = [endurance_pair(d / f"e{k}.db") for k in range(args.repeats)]
        alls = [all_time(d / f"a{k}.db") for k in range(args.repeats)]
        fit_s, evals = fit_time(d / "fit.db")
    stored = statistics.median(p[0] for p in pairs)
    bare = statistics.median(p[1] for p in pairs)
    print(
        json.dumps(
            {
                "commit_us_per_step": round(statistics.median(commits) * 1e6, 1),
                "endurance_2000_stored_s": round(stored, 4),
                "endurance_2000_bare_s": round(bare, 4),
                "endurance_store_ratio": round(stored / bare, 3),
                "all_sim_s": round(statistics.median(alls), 3),
                "fit_s": round(fit_s, 2),
                "fit_evaluations": evals,
                "repeats": args.repeats,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
