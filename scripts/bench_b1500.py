#!/usr/bin/env python3
"""Cost of chip operations through the simulated B1500A (`visa://`, real TCP, FLEX with
ERRX? after every command) against `sim://`, side by side in one run (JSON, medians).

Operations: a spot read, one SPGU gate pulse (100 us), one pulsed-SMU gate pulse (1 ms), a
401-point -10 -> +10 -> -10 V transfer sweep (two staircase sweeps), and the FLEX round
messages each costs
(commands and queries, ERRX? included).

    .venv/bin/python scripts/bench_b1500.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from neuroflow_hil import open_chip
from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization.protocols import sweep_voltages
from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.instruments.b1500.server import B1500Server
from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500

SWEEP = sweep_voltages(10.0, 0.1)


def _ops(chip: Chip) -> dict[str, Callable[[], object]]:
    return {
        "read_currents": lambda: chip.read_currents(1.0),
        "pulse_100us": lambda: chip.apply_pulses([[-7.5]], 1e-4),
        "pulse_1ms": lambda: chip.apply_pulses([[7.5]], 1e-3),
        "transfer_sweep_401": lambda: chip.sweep_transfer((0, 0), SWEEP, 1.0, 5e-3),
    }


def _median_us(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return float(np.median(t)) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    sim_dev = SimulatedB1500(SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=1))
    smu_dev = SimulatedB1500(SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=1))
    result: dict[str, object] = {}
    with (
        B1500Server(sim_dev) as srv,
        B1500Server(smu_dev) as srv_smu,
        open_chip(f"visa://{srv.resource}") as visa,
        open_chip(f"visa://{srv_smu.resource}?spgu=0") as visa_smu,
        open_chip("sim://?rows=1&cols=1&seed=1") as direct,
    ):
        chips = {"sim": direct, "visa_spgu": visa, "visa_smu_pulse": visa_smu}
        for name, _ in _ops(direct).items():
            row: dict[str, float] = {}
            reps = max(args.repeats // 20, 5) if name.startswith("transfer") else args.repeats
            for label, chip in chips.items():
                if label == "visa_smu_pulse" and name == "pulse_100us":
                    continue  # pulsed SMU sources need >= 0.5 ms
                dev = smu_dev if label == "visa_smu_pulse" else sim_dev
                before = len(dev.commands)
                row[f"{label}_us"] = round(_median_us(_ops(chip)[name], reps), 1)
                if label != "sim":
                    row[f"{label}_flex_messages_per_op"] = round(
                        (len(dev.commands) - before) / (reps + 1), 1
                    )
            row["visa_over_sim"] = round(row["visa_spgu_us"] / row["sim_us"], 1)
            row["repeats"] = reps
            result[name] = row
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
