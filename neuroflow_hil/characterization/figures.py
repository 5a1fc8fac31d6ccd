"""Figures extracted from stored runs (memory window, ΔG, on/off ratio, ...) and the checks of
the DESIGN.md calibration targets (paper Fig. 2) against them.

Everything here reads a run's points back from the store, so the same numbers come out for a
run measured today, one resumed after a crash, or one exported and loaded elsewhere.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.characterization import protocols as proto
from neuroflow_hil.characterization.store import PointArrays, RunRecord

F64 = NDArray[np.float64]

#: |ΔG| below this is read noise on a low state (1 % of ~1e-9 A plus the floor, at 1 V).
DELTA_G_NOISE_S = 1e-10


def _cell(rec: RunRecord) -> tuple[int, int]:
    c = rec.params.get("cell", [0, 0])
    return int(c[0]), int(c[1])


def _p(rec: RunRecord) -> dict[str, Any]:
    return rec.params.get("procedure", {})


def transfer_sweeps(rec: RunRecord, pts: PointArrays) -> list[tuple[float, proto.TransferResult]]:
    """(v_max, sweep) for each complete sweep of a transfer run."""
    p = _p(rec)
    out, off = [], 0
    for vm in p["v_max"]:
        n = proto.sweep_voltages(vm, p["step_v"]).size
        m = (pts.step >= off) & (pts.step < off + n) & (pts.series == "sweep")
        if int(m.sum()) == n:
            order = np.argsort(pts.step[m])
            out.append((float(vm), proto.TransferResult(pts.x[m][order], pts.y[m][order], p["vds_v"])))
        off += n
    return out


def cell_matrix(pts: PointArrays, series: str) -> tuple[F64, F64]:
    """x values and currents [n_x, n_cells] of one series (cells in sorted order)."""
    m = pts.series == series
    xs = np.unique(pts.x[m])
    cells = sorted(set(zip(pts.row[m].tolist(), pts.col[m].tolist(), strict=True)))
    out = np.full((xs.size, len(cells)), np.nan)
    xi = np.searchsorted(xs, pts.x[m])
    ci = {c: k for k, c in enumerate(cells)}
    cols = np.array([ci[c] for c in zip(pts.row[m].tolist(), pts.col[m].tolist(), strict=True)], int)
    out[xi, cols] = pts.y[m]
    return xs, out


def train_curve(pts: PointArrays) -> tuple[F64, F64]:
    """Pulse number and the cell-mean current after each pulse (both signs in order)."""
    m = np.isin(pts.series, ["potentiate", "depress"])
    xs = np.unique(pts.x[m])
    mean = np.array([pts.y[m][pts.x[m] == x].mean() for x in xs])
    return xs, mean


def _distinguishable(levels: F64, noise: float) -> int:
    """How many of the levels (in order) differ from the previous kept one by > 3 sigma noise."""
    kept = [levels[0]]
    for v in levels[1:]:
        if abs(v - kept[-1]) > 3 * noise:
            kept.append(v)
    return len(kept)


def _monotonic_fraction(y: F64, sign: int) -> float:
    d = np.diff(y) * sign
    return float(np.mean(d > 0)) if d.size else float("nan")


#: What a run cut short (too few points for a figure) can raise inside an extractor.
_PARTIAL_ERRORS = (IndexError, ValueError, TypeError, KeyError, ZeroDivisionError)


def extract(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    """The headline numbers of one run, JSON-ready (`runs show --json`); {} when the run has
    too few points for them (an aborted or interrupted run)."""
    fn = _EXTRACTORS.get(rec.procedure)
    if fn is None or len(pts) == 0:
        return {}
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            out = fn(rec, pts)
    except _PARTIAL_ERRORS:
        return {}
    return {k: _plain(v) for k, v in out.items()}


def _plain(v: Any) -> Any:
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    return v


def _transfer(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    sweeps = transfer_sweeps(rec, pts)
    if not sweeps:
        return {}
    windows = {f"{vm:g}": proto.memory_window(res) for vm, res in sweeps}
    # The headline window is the ±10 V sweep of Fig. 2b when there is one, else the largest.
    ref = next((r for vm, r in sweeps if abs(vm - 10.0) < 1e-9), sweeps[-1][1])
    fwd, bwd = proto.threshold_voltages(ref)
    vms = [vm for vm, _ in sweeps]
    ws = [windows[f"{vm:g}"] for vm in vms]
    return {
        "memory_window_v": bwd - fwd,
        "threshold_forward_v": fwd,
        "threshold_backward_v": bwd,
        "clockwise": bool(bwd > fwd),
        "reference_v_max_v": float(ref.vgs.max()),
        "memory_window_by_v_max_v": windows,
        "window_grows_with_v_max": bool(len(ws) > 1 and np.all(np.diff(ws) > 0)),
        "threshold_current_a": proto.THRESHOLD_CURRENT_A,
        "vds_v": ref.vds_v,
    }


def _train(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    vds = _p(rec)["vds_v"]
    n = _p(rec)["n_pulses"]
    x, i = train_curve(pts)
    g = i / vds
    pot, dep = g[:n], g[n:]
    # Two levels count as distinguishable when they differ by more than 3x a 1 % read noise.
    noise = max(0.01 * float(np.median(np.abs(g))), 1e-12 / vds)
    levels = np.concatenate([pot, dep])
    first = np.diff(pot[: max(2, n // 4)])
    last = np.diff(pot[-max(2, n // 4) :])
    return {
        "g_start_s": float(pot[0]),
        "g_after_potentiation_s": float(pot[-1]),
        "g_after_depression_s": float(dep[-1]),
        "potentiation_monotonic_fraction": _monotonic_fraction(pot, +1),
        "depression_monotonic_fraction": _monotonic_fraction(dep, -1),
        "saturating": bool(abs(last.mean()) < abs(first.mean())) if first.size and last.size else False,
        "distinguishable_states": _distinguishable(levels, noise),
        "pulses": int(2 * n),
        "vds_v": vds,
    }


def _delta_g(rec: RunRecord, pts: PointArrays, key: str) -> dict[str, Any]:
    vds = _p(rec)["vds_v"]
    xb, ib = pts.xy("before")
    xa, ia = pts.xy("after")
    order_b, order_a = (
        np.argsort(pts.step[pts.series == "before"]),
        np.argsort(pts.step[pts.series == "after"]),
    )
    xs = xb[order_b]
    dg = np.abs(ia[order_a] - ib[order_b]) / vds
    mag = np.abs(xs) if key == "amplitude" else xs
    order = np.argsort(mag)
    return {
        f"{key}s": xs.tolist(),
        "delta_g_s": dg.tolist(),
        # Grows: never falls by more than the read noise of a low state, and spans > 100x.
        "delta_g_grows": bool(
            np.all(np.diff(dg[order]) > -DELTA_G_NOISE_S) and dg.max() > 100 * max(dg.min(), DELTA_G_NOISE_S)
        ),
        "delta_g_span": float(dg.max() / max(dg.min(), 1e-30)),
        "delta_g_max_s": float(dg.max()),
        "vds_v": vds,
    }


def _switching(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    p = _p(rec)
    t, i = pts.xy("trace")
    start = p["reads_before"] * p["read_interval_s"]
    pre, post = i[t < start], i[t > start]
    return {
        "delta_ids_a": float(post.mean() - pre.mean()),
        "ids_before_a": float(pre.mean()),
        "ids_after_a": float(post.mean()),
        "pulse_v": p["amplitude_v"],
        "pulse_width_s": p["width_s"],
        "read_vgs_v": p["vgs_read_v"],
        "read_vds_v": p["vds_v"],
    }


def _endurance(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    c, high = cell_matrix(pts, "high")
    _, low = cell_matrix(pts, "low")
    hm, lm = np.nanmean(high, axis=1), np.nanmean(low, axis=1)
    return {
        "cycles_read": float(c.max()),
        "high_first_a": float(hm[0]),
        "high_last_a": float(hm[-1]),
        "low_first_a": float(lm[0]),
        "low_last_a": float(lm[-1]),
        "high_min_a": float(np.nanmin(high)),
        "low_max_a": float(np.nanmax(low)),
        "on_off_ratio_min": float(np.nanmin(high) / max(np.nanmax(low), 1e-30)),
        "reads": int(c.size),
    }


def _retention(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for state in ("high", "low"):
        if not np.any(pts.series == state):
            continue
        t, cur = cell_matrix(pts, state)
        m = np.nanmean(cur, axis=1)
        out[f"{state}_first_a"] = float(m[0])
        out[f"{state}_last_a"] = float(m[-1])
        out[f"{state}_log10_drift_decades"] = float(np.log10(m[-1] / m[0]))
        out["t_max_s"] = float(t.max())
    if "high_last_a" in out and "low_last_a" in out:
        out["on_off_ratio_at_t_max"] = out["high_last_a"] / max(out["low_last_a"], 1e-30)
    return out


def _variation(rec: RunRecord, pts: PointArrays) -> dict[str, Any]:
    vds = _p(rec)["vds_v"]
    pot_x, pot = cell_matrix(pts, "potentiate")
    dep_x, dep = cell_matrix(pts, "depress")
    g = np.concatenate([pot, dep]) / vds
    mean = g.mean(axis=1)
    cv = g.std(axis=1) / mean
    return {
        "devices": int(g.shape[1]),
        "mean_g_s": mean.tolist(),
        "spread_cv_mean": float(cv.mean()),
        "spread_cv_max": float(cv.max()),
        "mean_potentiation_monotonic_fraction": _monotonic_fraction(mean[: pot.shape[0]], +1),
    }


_EXTRACTORS: dict[str, Callable[[RunRecord, PointArrays], dict[str, Any]]] = {
    "transfer": _transfer,
    "pulse-train": _train,
    "amplitude": lambda r, p: _delta_g(r, p, "amplitude"),
    "width": lambda r, p: _delta_g(r, p, "width"),
    "switching": _switching,
    "endurance": _endurance,
    "retention": _retention,
    "variation": _variation,
}


# ----- the DESIGN.md calibration targets ---------------------------------------------------------
@dataclass(frozen=True)
class TargetCheck:
    """One Fig. 2 target: what it asks, the seed's (paper's) value, the tolerance used, what
    the run measured and whether that is within it. `runs show`, `characterize` and `report`
    all print these, so the three agree."""

    figure: str
    what: str
    measured: str
    ok: bool
    seed: str = ""
    tolerance: str = ""


def check_targets(rec: RunRecord, fig: dict[str, Any]) -> list[TargetCheck]:
    """Which Fig. 2 targets this run shows, and whether it meets them ([] if it cannot tell)."""
    try:
        return _check_targets(rec, fig)
    except _PARTIAL_ERRORS:
        return []


def _check_targets(rec: RunRecord, fig: dict[str, Any]) -> list[TargetCheck]:
    p = _p(rec)
    out: list[TargetCheck] = []
    if not fig:
        return out
    if rec.procedure == "transfer":
        w = fig["memory_window_v"]
        if abs(fig["reference_v_max_v"] - 10.0) < 1e-9:
            out.append(
                TargetCheck(
                    "2b",
                    "clockwise hysteresis, memory window 11.2 V ± 1 V (±10 V sweep)",
                    f"{w:.2f} V, {'clockwise' if fig['clockwise'] else 'counter-clockwise'}",
                    fig["clockwise"] and abs(w - 11.2) <= 1.0,
                    seed="11.2 V at ±10 V, clockwise",
                    tolerance="±1 V, clockwise",
                )
            )
        if len(fig["memory_window_by_v_max_v"]) > 1:
            ws = ", ".join(f"{k} V: {v:.1f}" for k, v in fig["memory_window_by_v_max_v"].items())
            out.append(
                TargetCheck(
                    "S4",
                    "window grows with max V_gs",
                    ws,
                    fig["window_grows_with_v_max"],
                    seed="grows with the maximum V_gs (Fig. S4; no value given at ±5 V)",
                    tolerance="strictly increasing",
                )
            )
    elif rec.procedure == "pulse-train" and p["n_pulses"] <= 32:
        out.append(
            TargetCheck(
                "2c",
                "negative pulses raise G step by step, positive lower it; saturating",
                f"monotonic {fig['potentiation_monotonic_fraction']:.2f}/"
                f"{fig['depression_monotonic_fraction']:.2f}, saturating={fig['saturating']}",
                fig["potentiation_monotonic_fraction"] >= 0.9
                and fig["depression_monotonic_fraction"] >= 0.9
                and fig["saturating"],
                seed="stepwise, saturating potentiation and depression",
                tolerance="≥ 90 % of steps monotonic, saturating",
            )
        )
    elif rec.procedure == "pulse-train":
        out.append(
            TargetCheck(
                "2f",
                "many distinguishable analog states (>= 32 of the pulses)",
                f"{fig['distinguishable_states']} of {fig['pulses']}",
                fig["distinguishable_states"] >= 32,
                seed="many analog states over 2×100 pulses",
                tolerance="≥ 32 states 3σ of read noise apart",
            )
        )
    elif rec.procedure in ("amplitude", "width"):
        out.append(
            TargetCheck(
                "2d",
                f"|ΔG| grows with pulse {rec.procedure}",
                f"span x{fig['delta_g_span']:.1f}, monotonic={fig['delta_g_grows']}",
                fig["delta_g_grows"],
                seed=f"|ΔG| grows with pulse {rec.procedure}",
                tolerance="monotonic within read noise, span > 100×",
            )
        )
    elif rec.procedure == "switching":
        d = fig["delta_ids_a"]
        out.append(
            TargetCheck(
                "2e",
                "one -15 V, 100 µs pulse: low -> high, ΔI ≈ 60 µA (±25 µA)",
                f"{d * 1e6:.1f} µA at V_gs={fig['read_vgs_v']:g} V, V_ds={fig['read_vds_v']:g} V",
                35e-6 <= d <= 85e-6,
                seed="≈ 60 µA under −15 V / 100 µs",
                tolerance="±25 µA",
            )
        )
    elif rec.procedure == "endurance":
        hi, lo = fig["high_min_a"], fig["low_max_a"]
        out.append(
            TargetCheck(
                "2g",
                f"{int(fig['cycles_read'])} cycles: low ≈ 1e-9 A, high ≈ 1e-5 A kept (within 1 decade)",
                f"high >= {hi:.2e} A, low <= {lo:.2e} A",
                fig["cycles_read"] >= 8000 and hi >= 1e-6 and lo <= 1e-8,
                seed="8,000 cycles; low ≈ 1e-9 A, high ≈ 1e-5 A at V_ds = 1 V",
                tolerance="≥ 8,000 cycles, each state within a decade",
            )
        )
    elif rec.procedure == "retention":
        ratio = fig.get("on_off_ratio_at_t_max", float("nan"))
        ok = fig.get("t_max_s", 0) >= 1e4 and ratio >= 100
        out.append(
            TargetCheck(
                "2h",
                "both states retained for > 1e4 s (on/off >= 100 at the end)",
                f"on/off {ratio:.2e} at {fig.get('t_max_s', 0):.0e} s",
                ok,
                seed="retention > 1e4 s",
                tolerance="≥ 1e4 s with on/off ≥ 100",
            )
        )
    elif rec.procedure == "variation":
        cv = fig["spread_cv_mean"]
        out.append(
            TargetCheck(
                "2l",
                f"{fig['devices']} devices: mean curve with visible, moderate spread (CV 2-40 %)",
                f"mean CV {cv * 100:.1f} %, mean monotonic {fig['mean_potentiation_monotonic_fraction']:.2f}",
                0.02 <= cv <= 0.4 and fig["mean_potentiation_monotonic_fraction"] >= 0.9,
                seed="several devices: a clear mean curve with moderate spread",
                tolerance="CV 2–40 %, mean ≥ 90 % monotonic",
            )
        )
    return out
