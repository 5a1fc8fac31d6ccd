"""Per-device parameters of an array, fitted from one run that measured every cell.

A variation run (Fig. 2l) drives the same pulse train on every device. Each device's points are
fitted on their own, with the whole-array calibration as the start, for the three parameters
that differ most from device to device: the neutral threshold voltage, the gate coupling ratio
(which sets the memory window) and the programming rate. The report draws them as heat maps
over the array and tabulates their spread, which is what device-to-device variation means for
a user of the array.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.characterization.fit import ALL_PARAMS, fit_calibration, make_target
from neuroflow_hil.characterization.store import PointArrays, RunRecord
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.physics.calibration import Calibration

F64 = NDArray[np.float64]

#: (parameter key, label, unit) of each per-device parameter.
DEVICE_PARAMS: tuple[tuple[str, str, str], ...] = (
    ("transfer.vt_neutral_v", "threshold V_T0", "V"),
    ("programming.coupling_ratio", "coupling ratio α_G", ""),
    ("programming.rate_ref_per_s", "programming rate", "1/s"),
)
#: Parameters with no natural zero (a threshold voltage), whose spread has no CV.
SIGNED_PARAMS = frozenset({"transfer.vt_neutral_v"})
#: Procedures whose runs hold every cell of the array.
ARRAY_PROCEDURES = ("variation",)


@dataclass
class DeviceMap:
    """Fitted per-device parameters of one run: values[key] is a [rows, cols] array."""

    run_id: int
    shape: tuple[int, int]
    values: dict[str, F64]
    rms_decades: F64  # [rows, cols] rms misfit of each device's fit, in decades of current

    def spread(self) -> list[dict[str, float | str]]:
        """Mean, standard deviation, coefficient of variation, min and max of each parameter."""
        out = []
        for key, label, unit in DEVICE_PARAMS:
            v = self.values[key]
            mean = float(np.mean(v))
            sd = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
            out.append(
                {
                    "key": key,
                    "label": label,
                    "unit": unit,
                    "mean": mean,
                    "sd": sd,
                    # CV only means something for a ratio-scale quantity, not for a threshold.
                    "cv": float("nan") if key in SIGNED_PARAMS else sd / mean,
                    "min": float(np.min(v)),
                    "max": float(np.max(v)),
                }
            )
        return out


def _cell_points(pts: PointArrays, cell: tuple[int, int]) -> PointArrays:
    m = pts.where(cell=cell)
    cols = (pts.seq, pts.step, pts.series, pts.row, pts.col, pts.x, pts.y, pts.t_wall)
    return PointArrays(list(zip(*(c[m] for c in cols), strict=True)))


def fit_devices(
    rec: RunRecord,
    pts: PointArrays,
    start: Calibration,
    max_evaluations: int = 60,
    progress: Callable[[int, int], None] | None = None,
) -> DeviceMap:
    """Fit each device of an array run (`variation`) on its own."""
    if rec.procedure not in ARRAY_PROCEDURES:
        raise ConfigError(f"run {rec.id} ({rec.procedure}) does not measure every device of the array")
    cells = pts.cells()
    if not cells:
        raise ConfigError(f"run {rec.id} has no points")
    rows = max(r for r, _ in cells) + 1
    cols = max(c for _, c in cells) + 1
    by_key = {p.key: p for p in ALL_PARAMS}
    params = [by_key[k] for k, _, _ in DEVICE_PARAMS]
    values = {k: np.full((rows, cols), np.nan) for k, _, _ in DEVICE_PARAMS}
    rms = np.full((rows, cols), np.nan)
    for n, cell in enumerate(cells):
        result = fit_calibration(
            [make_target(rec, _cell_points(pts, cell))], start, params, max_evaluations=max_evaluations
        )
        for key, (_, fitted) in result.params.items():
            values[key][cell] = fitted
        rms[cell] = result.quality[0].rms_decades
        if progress is not None:
            progress(n + 1, len(cells))
    return DeviceMap(rec.id, (rows, cols), values, rms)
