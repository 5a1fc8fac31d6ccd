"""Export stored runs to CSV (pandas.read_csv) and NetCDF (xarray.open_dataset).

NetCDF is written as the classic format with scipy, which the project already depends on, so
no HDF5 library is needed; xarray opens it with its built-in scipy engine. One row/element per
point: run id, step, series, cell, the procedure's independent variable `x` and I_ds.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.io import netcdf_file

from neuroflow_hil.characterization.procedures import PROCEDURES
from neuroflow_hil.characterization.store import PointArrays, RunRecord
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.outputs import output_path

FORMATS = {".csv": "csv", ".nc": "netcdf"}
COLUMNS = ("run_id", "procedure", "seq", "step", "series", "row", "col", "x", "x_name", "ids_a", "t_wall")


def _x_name(rec: RunRecord) -> str:
    proc = PROCEDURES.get(rec.procedure)
    return proc.x_name if proc else "x"


def export_runs(runs: Sequence[tuple[RunRecord, PointArrays]], out: str | Path) -> Path:
    path = output_path(out, FORMATS, "export")
    kind = FORMATS[path.suffix.lower()]
    if not runs:
        raise ConfigError("nothing to export: no runs given")
    tmp = path.with_name(path.name + ".part")
    (_write_csv if kind == "csv" else _write_netcdf)(runs, tmp)
    tmp.replace(path)  # never leave a half-written file under the final name
    return path


def _write_csv(runs: Sequence[tuple[RunRecord, PointArrays]], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for rec, pts in runs:
            xn = _x_name(rec)
            for k in range(len(pts)):
                w.writerow(
                    (
                        rec.id,
                        rec.procedure,
                        int(pts.seq[k]),
                        int(pts.step[k]),
                        pts.series[k],
                        int(pts.row[k]),
                        int(pts.col[k]),
                        repr(float(pts.x[k])),
                        xn,
                        repr(float(pts.y[k])),
                        repr(float(pts.t_wall[k])),
                    )
                )


def _chars(values: Sequence[str], width: int) -> np.ndarray:
    """Fixed-width byte strings as the (n, width) char array classic NetCDF stores text in."""
    fixed = np.array([v.encode()[:width] for v in values], dtype=f"S{width}")
    return fixed.view("S1").reshape(len(values), width)


def _write_netcdf(runs: Sequence[tuple[RunRecord, PointArrays]], path: Path) -> None:
    run_id = np.concatenate([np.full(len(p), r.id, np.int32) for r, p in runs])
    cols = {
        name: np.concatenate([getattr(p, name) for _, p in runs])
        for name in ("seq", "step", "row", "col", "x", "y", "t_wall")
    }
    series = [str(s) for _, p in runs for s in p.series.tolist()]
    x_names = [_x_name(r) for r, p in runs for _ in range(len(p))]
    width = max([len(s.encode()) for s in series + x_names] + [1])
    meta = [r.as_dict() for r, _ in runs]
    with netcdf_file(str(path), "w", version=2) as nc:
        nc.title = "neuroflow-hil characterisation runs"
        nc.runs_json = json.dumps(meta, sort_keys=True, default=str)
        nc.createDimension("point", run_id.size)
        nc.createDimension("strlen", width)

        def var(name: str, data: np.ndarray, dtype: str, **attrs: str) -> None:
            v = nc.createVariable(name, dtype, ("point",))
            v[:] = data
            for k, a in attrs.items():
                setattr(v, k, a)

        var("run_id", run_id, "i4", long_name="run id")
        var("seq", cols["seq"].astype(np.int32), "i4", long_name="measurement order within the run")
        var("step", cols["step"].astype(np.int32), "i4", long_name="procedure step")
        var("row", cols["row"].astype(np.int32), "i4", long_name="cell row")
        var("col", cols["col"].astype(np.int32), "i4", long_name="cell column")
        var("x", cols["x"], "f8", long_name="independent variable (see runs_json: procedure)")
        var("ids", cols["y"], "f8", long_name="drain current", units="A")
        var("t_wall", cols["t_wall"], "f8", long_name="host time", units="seconds since 1970-01-01")
        for name, values, long_name in (
            ("series", series, "which curve of the run the point belongs to"),
            ("x_name", x_names, "what x is, with its unit suffix (vgs_v, time_s, cycle, ...)"),
        ):
            v = nc.createVariable(name, "S1", ("point", "strlen"))
            v[:] = _chars(values, width)
            v._Encoding = "utf-8"
            v.long_name = long_name
