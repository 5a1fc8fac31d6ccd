"""The report's figures, drawn with matplotlib and embedded as PNG data URIs (the page needs
no network and no files beside it)."""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from neuroflow_hil.characterization.device_fit import DEVICE_PARAMS, DeviceMap  # noqa: E402
from neuroflow_hil.characterization.fit import ALL_PARAMS  # noqa: E402
from neuroflow_hil.characterization.plots import draw_panel  # noqa: E402
from neuroflow_hil.characterization.store import PointArrays, RunRecord  # noqa: E402


def png_uri(fig: Figure, dpi: int = 110) -> str:
    """The figure as a `data:image/png;base64,...` URI; the figure is closed."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def fig2_panel(rec: RunRecord, pts: PointArrays) -> str | None:
    """One run's Fig. 2 panel, or None when the run has too few points to draw."""
    fig, ax = plt.subplots(figsize=(4.4, 3.3))
    if not draw_panel(ax, rec, pts):
        plt.close(fig)
        return None
    fig.tight_layout()
    return png_uri(fig)


def device_heat_maps(dm: DeviceMap) -> str:
    """One heat map per fitted parameter over the array, each cell labelled with its value."""
    fig, axes = plt.subplots(1, len(DEVICE_PARAMS) + 1, figsize=(3.3 * (len(DEVICE_PARAMS) + 1), 3.0))
    # parameters fitted in log space (they span decades) are drawn on a log scale too
    log_scale = {p.key: p.log for p in ALL_PARAMS}
    maps = [(dm.values[k], f"{label} ({unit})" if unit else label, "viridis", log_scale[k])
            for k, label, unit in DEVICE_PARAMS]
    maps.append((dm.rms_decades, "fit rms (decades)", "magma", False))
    for ax, (v, title, cmap, log) in zip(axes, maps, strict=True):
        shown = np.log10(v) if log else v
        im = ax.imshow(shown, cmap=cmap)
        ax.set_title(("log10 " if log else "") + title, fontsize=9)
        ax.set_xticks(range(v.shape[1]))
        ax.set_yticks(range(v.shape[0]))
        ax.set_xlabel("column", fontsize=8)
        ax.set_ylabel("row", fontsize=8)
        ax.tick_params(labelsize=7)
        if v.size <= 64:
            lo, hi = np.nanmin(shown), np.nanmax(shown)
            for (r, c), x in np.ndenumerate(v):
                light = (shown[r, c] - lo) < 0.5 * (hi - lo) if hi > lo else True
                ax.text(c, r, f"{x:.3g}", ha="center", va="center", fontsize=6.5,
                        color="white" if light else "black")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04).ax.tick_params(labelsize=7)
    fig.tight_layout()
    return png_uri(fig)


def ratio_scatter(points: Sequence[tuple[str, str, float, float]]) -> str:
    """Inference ratio against the processed share of the frame, one point per (scene, engine),
    with the diagonal a crop-proportional cost would sit on (the paper's Fig. 6c)."""
    fig, ax = plt.subplots(figsize=(4.6, 3.8))
    engines = sorted({e for _, e, _, _ in points})
    markers = "osD^v<>p*h"
    for k, engine in enumerate(engines):
        xs = [x for _, e, x, _ in points if e == engine]
        ys = [y for _, e, _, y in points if e == engine]
        ax.plot(xs, ys, markers[k % len(markers)], ms=6, label=engine, alpha=0.85)
    top = max([1e-3] + [max(x, y) for _, _, x, y in points]) * 1.1
    ax.plot([0, top], [0, top], "k--", lw=0.8, label="ratio = processed share")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_xlabel("processed share of the frame (ROIs)")
    ax.set_ylabel("inference time, neuromorphic / conventional")
    ax.grid(True, alpha=0.25)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return png_uri(fig)
