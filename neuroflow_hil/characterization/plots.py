"""Fig. 2-style panels of stored runs, one panel per run, to PNG or SVG.

Each panel has labelled axes with units, as in the paper: transfer curves on a log current
axis, conductance in µS against pulse number, |ΔG| against amplitude or width, the switching
trace in µA against ms, endurance and retention on log axes.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from neuroflow_hil.characterization import figures as figs  # noqa: E402
from neuroflow_hil.characterization.store import PointArrays, RunRecord  # noqa: E402
from neuroflow_hil.driver.errors import ConfigError  # noqa: E402
from neuroflow_hil.outputs import output_path  # noqa: E402

FORMATS = (".png", ".svg", ".pdf")
POT, DEP = "#c0392b", "#2c6fbb"  # potentiation red, depression blue, as in the paper


def _title(ax: Axes, rec: RunRecord, label: str) -> None:
    ax.set_title(f"{label}  (run {rec.id}, {rec.procedure})", fontsize=9, loc="left")


def _transfer(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    sweeps = figs.transfer_sweeps(rec, pts)
    cmap = plt.get_cmap("viridis")
    for k, (vm, res) in enumerate(sweeps):
        color = cmap(k / max(len(sweeps) - 1, 1)) if len(sweeps) > 1 else "k"
        t = res.turn
        ax.semilogy(res.vgs[: t + 1], res.ids[: t + 1], "-", color=color, lw=1.2, label=f"±{vm:g} V")
        ax.semilogy(res.vgs[t:], res.ids[t:], "--", color=color, lw=1.2)
    ax.set_xlabel("$V_{gs}$ (V)")
    ax.set_ylabel("$I_{ds}$ (A)")
    if sweeps:
        f = figs.extract(rec, pts)
        w = f.get("memory_window_v")
        if w is not None:
            ax.text(0.03, 0.95, f"ΔV = {w:.1f} V", transform=ax.transAxes, va="top", fontsize=8)
            # Mark the two threshold voltages of the reference sweep, as Fig. 2b does.
            for key in ("threshold_forward_v", "threshold_backward_v"):
                if f.get(key) is not None:
                    ax.axvline(f[key], color="0.5", lw=0.6, ls=":")
        ax.legend(fontsize=7, title="forward — / backward --", title_fontsize=7, loc="lower right")
    _title(ax, rec, "b")


def _train(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    vds = rec.params["procedure"]["vds_v"]
    for series, color in (("potentiate", POT), ("depress", DEP)):
        x, y = pts.xy(series)
        ax.plot(x, y / vds * 1e6, "o-", ms=2.5, lw=0.8, color=color, label=series)
    ax.set_xlabel("pulse number")
    ax.set_ylabel("G (µS)")
    ax.legend(fontsize=7)
    _title(ax, rec, "c" if rec.params["procedure"]["n_pulses"] <= 32 else "f")


def _delta(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    f = figs.extract(rec, pts)
    if rec.procedure == "amplitude":
        x = np.abs(np.asarray(f["amplitudes"]))
        ax.semilogy(x, np.asarray(f["delta_g_s"]) * 1e6, "s-", color=POT, ms=4)
        ax.set_xlabel(f"|pulse amplitude| (V), width {rec.params['procedure']['width_s'] * 1e3:g} ms")
    else:
        x = np.asarray(f["widths"])
        ax.loglog(x * 1e3, np.asarray(f["delta_g_s"]) * 1e6, "s-", color=POT, ms=4)
        ax.set_xlabel(f"pulse width (ms), amplitude {rec.params['procedure']['amplitude_v']:g} V")
    ax.set_ylabel("|ΔG| (µS)")
    _title(ax, rec, "d")


def _switching(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    p = rec.params["procedure"]
    t, i = pts.xy("trace")
    ax.plot(t * 1e3, i * 1e6, "o-", ms=3, color="k")
    start = p["reads_before"] * p["read_interval_s"] * 1e3
    ax.axvspan(start, start + p["width_s"] * 1e3, color=POT, alpha=0.3, label=f"{p['amplitude_v']:g} V pulse")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel(f"$I_{{ds}}$ (µA) at $V_{{gs}}$={p['vgs_read_v']:g} V, $V_{{ds}}$={p['vds_v']:g} V")
    ax.legend(fontsize=7)
    _title(ax, rec, "e")


def _endurance(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    for series, color in (("high", POT), ("low", DEP)):
        c, cur = figs.cell_matrix(pts, series)
        ax.semilogy(c, np.nanmean(cur, axis=1), "o", ms=2.5, color=color, label=f"{series} state")
    ax.set_xlabel("cycle")
    ax.set_ylabel("$I_{ds}$ (A)")
    ax.set_ylim(1e-11, 1e-3)
    ax.legend(fontsize=7)
    _title(ax, rec, "g")


def _retention(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    for series, color in (("high", POT), ("low", DEP)):
        if not np.any(pts.series == series):
            continue
        t, cur = figs.cell_matrix(pts, series)
        ax.loglog(t, np.nanmean(cur, axis=1), "o-", ms=3, color=color, label=f"{series} state")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("$I_{ds}$ (A)")
    ax.set_ylim(1e-11, 1e-3)
    ax.legend(fontsize=7)
    _title(ax, rec, "h")


def _variation(ax: Axes, rec: RunRecord, pts: PointArrays) -> None:
    vds = rec.params["procedure"]["vds_v"]
    for series, color in (("potentiate", POT), ("depress", DEP)):
        x, cur = figs.cell_matrix(pts, series)
        g = cur / vds * 1e6
        ax.plot(x, g, "-", color=color, lw=0.5, alpha=0.3)
        m, s = g.mean(axis=1), g.std(axis=1)
        ax.fill_between(x, m - s, m + s, color=color, alpha=0.2)
        ax.plot(x, m, "o-", ms=2.5, color=color, label=f"{series}: mean ± s.d. of {g.shape[1]}")
    ax.set_xlabel("pulse number")
    ax.set_ylabel("G (µS)")
    ax.legend(fontsize=7)
    _title(ax, rec, "l")


_PANELS = {
    "transfer": _transfer,
    "pulse-train": _train,
    "amplitude": _delta,
    "width": _delta,
    "switching": _switching,
    "endurance": _endurance,
    "retention": _retention,
    "variation": _variation,
}


def draw_panel(ax: Axes, rec: RunRecord, pts: PointArrays) -> bool:
    """Draw one run's Fig. 2 panel on `ax`; False (and a line saying why) when it has too
    few points to draw."""
    if len(pts) == 0:
        ax.text(0.5, 0.5, f"run {rec.id}: no points", ha="center", transform=ax.transAxes)
        ax.set_axis_off()
        return False
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            _PANELS[rec.procedure](ax, rec, pts)
    except (IndexError, ValueError, TypeError, KeyError, ZeroDivisionError):
        ax.clear()
        why = f"run {rec.id}: too few points to draw ({len(pts)})"
        ax.text(0.5, 0.5, why, ha="center", transform=ax.transAxes)
        ax.set_axis_off()
        return False
    ax.tick_params(labelsize=8)
    ax.grid(True, which="major", alpha=0.25)
    return True


def draw(runs: Sequence[tuple[RunRecord, PointArrays]]) -> Figure:
    """One panel per run, in a grid of up to three columns."""
    if not runs:
        raise ConfigError("nothing to plot: no runs given")
    n = len(runs)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for ax, (rec, pts) in zip(axes.flat, runs, strict=False):
        draw_panel(ax, rec, pts)
    for ax in list(axes.flat)[n:]:
        ax.set_axis_off()
    fig.tight_layout()
    return fig


def save_plot(runs: Sequence[tuple[RunRecord, PointArrays]], out: str | Path) -> Path:
    path = output_path(out, FORMATS, "plot")
    fig = draw(runs)
    try:
        fig.savefig(path, dpi=130)
    finally:
        plt.close(fig)
    return path
