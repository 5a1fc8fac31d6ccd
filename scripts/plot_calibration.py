#!/usr/bin/env python3
"""Draw the default (or a given) calibration's Fig. 2-style curves to one PNG.

    .venv/bin/python scripts/plot_calibration.py [-o out/calibration_fig2.png]
        [--calibration FILE] [--seed N]

Panels: b transfer hysteresis (±5/±10/±15 V), c 16+16 pulses, d ΔG vs amplitude and width,
e switching, f 100+100 pulses, g endurance, h retention, l device-to-device variation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from neuroflow_hil.backends.sim import SimChip  # noqa: E402
from neuroflow_hil.characterization import protocols as proto  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", default="out/calibration_fig2.png")
    ap.add_argument("--calibration", default=None)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()

    def chip() -> SimChip:
        return SimChip(seed=args.seed, calibration_path=args.calibration)

    fig, axes = plt.subplots(3, 3, figsize=(14, 12))
    ax = axes.ravel()

    c = chip()
    for vmax, color in ((5, "tab:gray"), (10, "tab:blue"), (15, "tab:red")):
        r = proto.transfer(c, (0, 0), v_max=vmax)
        ax[0].semilogy(r.vgs, np.maximum(r.ids, 1e-13), color=color,
                       label=f"±{vmax} V, window {proto.memory_window(r):.1f} V")
    ax[0].set(xlabel="$V_{gs}$ (V)", ylabel="$I_{ds}$ (A)", title="b  transfer, $V_{ds}$ = 1 V")
    ax[0].legend(fontsize=8)

    c = chip()
    proto.prepare(c, 7.5, repeats=16)
    tr = proto.pulse_train(c, 16, 7.5, 1e-3, cells=[(0, 0)])
    ax[1].plot(np.arange(1, 33), tr.conductance_s[:, 0, 0] * 1e6, "o-", ms=3)
    ax[1].axvline(16.5, color="k", lw=0.5)
    ax[1].set(xlabel="pulse number", ylabel="G (µS)", title="c  16 × −7.5 V then 16 × +7.5 V, 1 ms")

    c = chip()
    amp = proto.amplitude_dependence(c)
    wid = proto.width_dependence(c)
    ax[2].semilogy(np.abs(amp.values), amp.delta_g_s, "o-", label="vs |amplitude| (1 ms)")
    ax2 = ax[2].twiny()
    ax2.loglog(wid.values, wid.delta_g_s, "s-", color="tab:orange", label="vs width (−7.5 V)")
    ax2.set_xlabel("pulse width (s)", color="tab:orange")
    ax[2].set(xlabel="|pulse amplitude| (V)", ylabel="|ΔG| (S)", title="d  one pulse from reset")
    ax[2].legend(loc="upper left", fontsize=8)
    ax2.legend(loc="lower right", fontsize=8)

    c = chip()
    sw = proto.switching(c)
    ax[3].plot((sw.time_s - sw.pulse_start_s) * 1e3, sw.current_a * 1e6, "o-", ms=3)
    ax[3].axvspan(0, 0.1, color="tab:red", alpha=0.2, label="−15 V, 100 µs")
    ax[3].set(xlabel="time (ms)", ylabel="$I_{ds}$ (µA)",
              title=f"e  switching, read $V_{{gs}}$={sw.vgs_read_v:g} V, $V_{{ds}}$={sw.vds_v:g} V")
    ax[3].legend(fontsize=8)

    c = chip()
    proto.prepare(c, 7.5, 1e-4, repeats=100)
    tf = proto.pulse_train(c, 100, 7.5, 1e-4, cells=[(0, 0)])
    ax[4].plot(np.arange(1, 201), tf.conductance_s[:, 0, 0] * 1e6, ".", ms=3)
    ax[4].set(xlabel="pulse number", ylabel="G (µS)", title="f  100 × ∓7.5 V, 100 µs")

    c = chip()
    en = proto.endurance(c, 8000, read_every=100)
    ax[5].semilogy(en.cycle, np.median(en.high_a, axis=(1, 2)), ".", label="high (after −15 V)")
    ax[5].semilogy(en.cycle, np.median(en.low_a, axis=(1, 2)), ".", label="low (after +15 V)")
    ax[5].set(xlabel="cycle", ylabel="$I_{ds}$ (A)", ylim=(1e-11, 1e-4), title="g  endurance ±15 V, 1 ms")
    ax[5].legend(fontsize=8)

    for state in ("high", "low"):
        c = chip()
        rt = proto.retention(c, state, times_s=proto.log_time_grid(2e4))
        ax[6].loglog(rt.time_s, np.median(rt.current_a, axis=(1, 2)), "o-", ms=3, label=state)
    ax[6].set(xlabel="time (s)", ylabel="$I_{ds}$ (A)", ylim=(1e-11, 1e-4), title="h  retention")
    ax[6].legend(fontsize=8)

    c = chip()
    va = proto.variation(c)
    g = va.conductance_s.reshape(32, -1) * 1e6
    x = np.arange(1, 33)
    ax[7].plot(x, g, color="tab:blue", alpha=0.25, lw=0.8)
    ax[7].plot(x, g.mean(axis=1), color="tab:blue", lw=2, label="mean of 16 devices")
    ax[7].fill_between(x, g.mean(1) - g.std(1), g.mean(1) + g.std(1), color="tab:blue", alpha=0.2)
    ax[7].set(xlabel="pulse number", ylabel="G (µS)", title="l  16 devices × 16 pulses ±7.5 V, 1 ms")
    ax[7].legend(fontsize=8)

    ax[8].axis("off")
    ax[8].text(0.0, 0.9, f"calibration: {c.calibration.name}\nseed {args.seed}\n\n"
               "reads at $V_{ds}$ = 1 V, $V_{gs}$ = 0 V\nunless a panel says otherwise",
               va="top", fontsize=11)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main()
