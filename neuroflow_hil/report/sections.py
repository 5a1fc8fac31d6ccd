"""The report's sections, gathered from a run store, a calibration and benchmark files.

Each section is a plain mapping the template lays out. A section whose inputs are missing is
`None` with a line in `missing` saying what would fill it, so the page never shows an empty
plot or an empty table.
"""

from __future__ import annotations

import platform
import shlex
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from statistics import fmean, median
from typing import Any

from neuroflow_hil import __version__
from neuroflow_hil.characterization.device_fit import ARRAY_PROCEDURES, fit_devices
from neuroflow_hil.characterization.figures import check_targets, extract
from neuroflow_hil.characterization.fit import FITTABLE, make_target, quality
from neuroflow_hil.characterization.procedures import ALL_SEQUENCE, PROCEDURES
from neuroflow_hil.characterization.store import PointArrays, RunRecord, RunStore, iter_runs_arg
from neuroflow_hil.physics.calibration import Calibration
from neuroflow_hil.report import images, seed
from neuroflow_hil.report.bench_inputs import BenchDoc

#: Which Fig. 2 panel each procedure draws (pulse trains: 2c short, 2f long).
PANEL_LETTER = {
    "transfer": "b",
    "amplitude": "d",
    "width": "d",
    "switching": "e",
    "endurance": "g",
    "retention": "h",
    "variation": "l",
}


@dataclass
class Report:
    title: str
    generated_at: str
    identity: dict[str, Any]
    fig2: dict[str, Any] | None
    array_map: dict[str, Any] | None
    benchmark: dict[str, Any] | None
    missing: dict[str, str] = field(default_factory=dict)


def _panel_letter(rec: RunRecord) -> str:
    if rec.procedure == "pulse-train":
        return "c" if rec.params.get("procedure", {}).get("n_pulses", 0) <= 32 else "f"
    return PANEL_LETTER.get(rec.procedure, "")


def _arg(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(_arg(v) for v in value)
    if isinstance(value, float):
        return f"{value:.12g}"
    return str(value)


def run_command(rec: RunRecord, db: str) -> str:
    """The `characterize` command that measures this run again, with its stored parameters."""
    proc = PROCEDURES.get(rec.procedure)
    words = ["neuroflow-hil", "characterize", rec.procedure, "--chip", rec.chip_url or "sim://"]
    if proc is not None and proc.single_cell:
        cell = rec.params.get("cell", [0, 0])
        words += ["--cell", f"{int(cell[0])},{int(cell[1])}"]
    for name, value in rec.params.get("procedure", {}).items():
        words += [f"--{name.replace('_', '-')}", _arg(value)]
    words += ["--db", db]
    return shlex.join(words)


def _versions() -> dict[str, str]:
    out = {"neuroflow-hil": __version__, "python": platform.python_version()}
    for dist in ("numpy", "scipy", "opencv-python-headless", "matplotlib", "jinja2"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return out


def identity(
    runs: Sequence[tuple[RunRecord, PointArrays]],
    db: Path,
    calibration: Calibration,
    calibration_label: str,
) -> dict[str, Any]:
    chips: dict[tuple, dict[str, Any]] = {}
    for rec, _ in runs:
        info = rec.chip_info
        row = {
            "url": rec.chip_url,
            "backend": info.get("backend", ""),
            "board": info.get("board", ""),
            "serial": info.get("serial", ""),
            "array": f"{info.get('rows', '?')}×{info.get('cols', '?')}",
            "model": info.get("model_version", ""),
            "firmware": rec.firmware_version or info.get("firmware_version", "") or "—",
            "instrument": rec.instrument or "—",
            "limits": info.get("limits", {}),
        }
        chips.setdefault(tuple(str(v) for k, v in row.items() if k != "limits"), row)
    fittable = [(r, p) for r, p in runs if r.procedure in FITTABLE and len(p)]
    fit_rows = [q.as_dict() for q in quality(calibration, [make_target(r, p) for r, p in fittable])]
    for q, (rec, _) in zip(fit_rows, fittable, strict=True):
        q["run"] = rec.id
    groups = sorted({r.group_id for r, _ in runs if r.group_id is not None})
    db_arg = str(db)
    return {
        "database": db_arg,
        "chips": list(chips.values()),
        "calibration": calibration_label,
        "calibration_runs_recorded": sorted({r.calibration for r, _ in runs}),
        "fit_quality": fit_rows,
        "fit_rms_median": _median([q["rms_decades"] for q in fit_rows]),
        "versions": _versions(),
        "run_software_versions": sorted({r.software_version for r, _ in runs if r.software_version}),
        "runs": [
            {
                "id": r.id,
                "group": r.group_id,
                "procedure": r.procedure,
                "status": r.display_status,
                "points": r.n_points,
                "started": r.started_at,
                "command": run_command(r, db_arg),
            }
            for r, _ in runs
        ],
        "group_commands": [
            shlex.join(
                ["neuroflow-hil", "characterize", "all", "--chip", _group_chip(runs, g), "--db", db_arg]
            )
            for g in groups
        ],
    }


def _group_chip(runs: Sequence[tuple[RunRecord, PointArrays]], group: int) -> str:
    return next((r.chip_url for r, _ in runs if r.group_id == group), "sim://")


def _median(xs: Sequence[float]) -> float | None:
    """The median of the finite values, None when there are none."""
    vals = [x for x in xs if x == x]
    return median(vals) if vals else None


def fig2(runs: Sequence[tuple[RunRecord, PointArrays]], db: Path) -> tuple[dict[str, Any] | None, str]:
    """The Fig. 2 panels and target checks; (None, what would fill it) when there are none."""
    panels, checks = [], []
    for rec, pts in runs:
        fig = extract(rec, pts)
        found = check_targets(rec, fig)
        image = images.fig2_panel(rec, pts)
        panels.append(
            {
                "run": rec.id,
                "procedure": rec.procedure,
                "panel": _panel_letter(rec),
                "status": rec.display_status,
                "image": image,
                "why_no_image": "" if image else f"run {rec.id} has too few points to draw ({len(pts)})",
                "checks": found,
            }
        )
        checks += [(rec.id, c) for c in found]
    present = {r.procedure for r, _ in runs}
    absent = list(dict.fromkeys(name for name, _ in ALL_SEQUENCE if name not in present))
    hint = ""
    if absent:
        hint = "not measured: " + ", ".join(absent) + " — measure with " + "; ".join(
            f"`neuroflow-hil characterize {n} --db {shlex.quote(str(db))}`" for n in absent
        )
    if not panels:
        return None, f"no runs; run `neuroflow-hil characterize all --db {shlex.quote(str(db))}`"
    return {
        "panels": panels,
        "checks": [{"run": run_id, **c.__dict__} for run_id, c in checks],
        "all_met": all(c.ok for _, c in checks) if checks else None,
        "not_measured": hint,
    }, ""


def array_map(
    runs: Sequence[tuple[RunRecord, PointArrays]],
    calibration: Calibration,
    db: Path,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any] | None, str]:
    """Per-device parameters of the last array-wide run; (None, what would fill it) if none."""
    array_runs = [(r, p) for r, p in runs if r.procedure in ARRAY_PROCEDURES and len(p)]
    if not array_runs:
        return None, (
            "no run measured every device; run "
            f"`neuroflow-hil characterize variation --db {shlex.quote(str(db))}`"
        )
    rec, pts = array_runs[-1]
    dm = fit_devices(rec, pts, calibration, progress=progress)
    return {
        "run": rec.id,
        "shape": f"{dm.shape[0]}×{dm.shape[1]}",
        "image": images.device_heat_maps(dm),
        "spread": dm.spread(),
        "rms_max": float(dm.rms_decades.max()),
        "rms_median": float(_median(dm.rms_decades.ravel().tolist()) or 0.0),
    }, ""


def benchmark(docs: Sequence[BenchDoc]) -> tuple[dict[str, Any] | None, str]:
    """STable 2/3-style tables of every bench file; (None, what would fill it) if none."""
    if not docs:
        return None, (
            "no benchmark given; add `--bench FILE.json` from `scripts/bench_scenes.py --out FILE.json` "
            "or `neuroflow-hil bench SOURCE --json > FILE.json`"
        )
    tables, scatter = [], []
    by_case: dict[tuple[str, str], list[dict[str, Any]]] = {}  # (scene, engine) -> results
    for doc in docs:
        speed, accuracy = [], []
        for scene, result in doc.scenes.items():
            for engine, e in result["engines"].items():
                conv, neuro = e.get("conventional", {}), e.get("neuromorphic", {})
                paper = seed.paper_inference(scene, engine)
                speed.append(
                    {
                        "scene": scene,
                        "engine": engine,
                        "frames": e.get("frames_measured", result.get("frames")),
                        "roi_fraction": e.get("roi_fraction"),
                        "processed_fraction": e.get("processed_fraction"),
                        "inference_ratio": e.get("inference_ratio"),
                        "processing_ratio": e.get("processing_ratio"),
                        "conv_inference_ms": conv.get("inference_ms"),
                        "neuro_inference_ms": neuro.get("inference_ms"),
                        "cue_ms": e.get("cue_ms"),
                        "paper_inference": paper.text() if paper else "",
                    }
                )
                if e.get("processed_fraction") is not None and e.get("inference_ratio") is not None:
                    scatter.append((scene, engine, e["processed_fraction"], e["inference_ratio"]))
                by_case.setdefault((scene, engine), []).append(e)
                accuracy.append(
                    {
                        "scene": scene,
                        "engine": engine,
                        **{
                            f"{k}_{m}": d.get(k)
                            for m, d in (("conv", conv), ("neuro", neuro))
                            for k in ("epe_moving", "ssim", "pa", "f_measure", "iou")
                        },
                    }
                )
        means = []
        for engine in dict.fromkeys(r["engine"] for r in speed):
            rows = [r for r in speed if r["engine"] == engine]
            whole = seed.paper_whole(engine)
            means.append(
                {
                    "engine": engine,
                    "inference_ratio": fmean(r["inference_ratio"] for r in rows),
                    "processing_ratio": fmean(r["processing_ratio"] for r in rows),
                    "paper_whole": whole.text() if whole else "",
                }
            )
        tables.append(
            {
                "file": doc.path.name,
                "kind": doc.kind,
                "speed": speed,
                "means": means,
                "overall_processing_ratio": fmean(r["processing_ratio"] for r in speed),
                "accuracy": accuracy,
                "targets": [v.__dict__ for v in doc.targets],
            }
        )
    return {
        "tables": tables,
        "paper_overall": seed.OVERALL.text(),
        "paper_vs_measured": _paper_vs_measured(by_case),
        "scatter": images.ratio_scatter(scatter) if scatter else None,
    }, ""


def _paper_vs_measured(by_case: dict[tuple[str, str], list[dict[str, Any]]]) -> list[dict[str, str]]:
    """Each published ratio beside ours, for the same scene and engine where we ran it."""
    rows = []
    for s in seed.INFERENCE:
        got = by_case.get((str(s.scene), seed.PAPER_TO_ENGINE[s.engine]))
        rows.append(
            {
                "what": f"{s.what}, {s.engine} ({s.where})",
                "paper": s.text(),
                "measured": seed.pct(fmean(e["inference_ratio"] for e in got)) if got else "not run",
            }
        )
    for s in seed.WHOLE_PROCESSING:
        engine = seed.PAPER_TO_ENGINE[s.engine]
        got = [e for (_, en), es in by_case.items() if en == engine for e in es]
        rows.append(
            {
                "what": f"{s.what}, {s.engine} ({s.where})",
                "paper": s.text(),
                "measured": seed.pct(fmean(e["processing_ratio"] for e in got)) if got else "not run",
            }
        )
    every = [e for es in by_case.values() for e in es]
    rows.append(
        {
            "what": f"{seed.OVERALL.what} ({seed.OVERALL.where}); ours: every scene and engine given",
            "paper": seed.OVERALL.text(),
            "measured": seed.pct(fmean(e["processing_ratio"] for e in every)) if every else "not run",
        }
    )
    return rows


def select_runs(store: RunStore, spec: str | None) -> list[RunRecord]:
    """`--runs SPEC`, else the latest group of `characterize all`, else every run."""
    if spec:
        return list(iter_runs_arg(store, spec))
    recs = store.list_runs()
    groups = [r.group_id for r in recs if r.group_id is not None]
    if groups:
        return store.group_runs(max(groups))
    return recs


def build_report(
    db: Path,
    runs: Sequence[tuple[RunRecord, PointArrays]],
    calibration: Calibration,
    calibration_label: str,
    bench: Sequence[BenchDoc],
    progress: Callable[[int, int], None] | None = None,
) -> Report:
    missing: dict[str, str] = {}
    fig, why = fig2(runs, db)
    if why:
        missing["fig2"] = why
    amap, why = array_map(runs, calibration, db, progress)
    if why:
        missing["array_map"] = why
    bm, why = benchmark(bench)
    if why:
        missing["benchmark"] = why
    return Report(
        title="neuroflow-hil reproduction report",
        generated_at=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        identity=identity(runs, db, calibration, calibration_label),
        fig2=fig,
        array_map=amap,
        benchmark=bm,
        missing=missing,
    )
