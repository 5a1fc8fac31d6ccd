"""`neuroflow-hil calibrate --db FILE --runs RUNS -o calibration.toml`.

Fits the simulated chip's physical parameters to measured runs and writes a calibration file;
`sim://?calibration=calibration.toml` then behaves like the measured device.
"""

from __future__ import annotations

import json

import click
from tqdm import tqdm

from neuroflow_hil.characterization.fit import ALL_PARAMS, fit_calibration, make_target, params_for
from neuroflow_hil.characterization.store import RunStore, iter_runs_arg
from neuroflow_hil.cli.characterize import DB_HELP
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.outputs import output_path
from neuroflow_hil.physics.calibration import load_calibration


@click.command()
@click.option("--db", "db_path", default=None, help=DB_HELP)
@click.option("--runs", "runs_spec", required=True, help="Runs to fit: 5 | 3,4,7 | 2-6 | g1.")
@click.option("-o", "--out", "out", required=True, help="Calibration TOML to write.")
@click.option("--start", "start_path", default=None, help="Starting calibration [default: built-in].")
@click.option(
    "--params",
    "params_spec",
    default=None,
    help="Comma list of section.name to fit [default: what the runs inform]; known: "
    + ", ".join(p.key for p in ALL_PARAMS),
)
@click.option("--board", default="sim", show_default=True, help="Board whose limits the replay uses.")
@click.option("--max-evaluations", default=400, show_default=True, type=click.IntRange(10, None))
@click.option("--json", "as_json", is_flag=True, help="Print the fit report as JSON.")
def calibrate(
    db_path: str | None,
    runs_spec: str,
    out: str,
    start_path: str | None,
    params_spec: str | None,
    board: str,
    max_evaluations: int,
    as_json: bool,
) -> None:
    """Fit a simulated-chip calibration to measured runs; report the fit quality per run."""
    out_path = output_path(out, (".toml",), "calibration")
    start = load_calibration(start_path)
    with RunStore(db_path, must_exist=True) as store:
        recs = list(iter_runs_arg(store, runs_spec))
        targets = [make_target(r, store.points(r.id)) for r in recs]
    if params_spec:
        by_key = {p.key: p for p in ALL_PARAMS}
        wanted = [s.strip() for s in params_spec.split(",") if s.strip()]
        unknown = [w for w in wanted if w not in by_key]
        if unknown:
            raise ConfigError(f"cannot fit {', '.join(unknown)}; known: {', '.join(by_key)}")
        params = [by_key[w] for w in wanted]
    else:
        params = list(params_for([r.procedure for r in recs]))

    bar = tqdm(total=max_evaluations, desc="fit", unit="eval", leave=False, disable=True if as_json else None)

    def progress(n: int, cost: float) -> None:
        bar.update(1)
        bar.set_postfix(cost=f"{cost:.3g}")

    try:
        result = fit_calibration(targets, start, params, board, max_evaluations, progress)
    finally:
        bar.close()
    tmp = out_path.with_name(out_path.name + ".part")
    result.calibration.save(tmp)
    tmp.replace(out_path)

    if as_json:
        click.echo(
            json.dumps(
                {
                    "output": str(out_path),
                    "success": result.success,
                    "message": result.message,
                    "evaluations": result.evaluations,
                    "cost": result.cost,
                    "params": {k: {"start": a, "fitted": b} for k, (a, b) in result.params.items()},
                    "quality": [q.as_dict() for q in result.quality],
                },
                indent=2,
                sort_keys=True,
            )
        )
        return
    click.echo(f"fit: {result.message} ({result.evaluations} evaluations, cost {result.cost:.3g})")
    click.echo(f"{'parameter':<32} {'start':>12} {'fitted':>12}")
    for key, (a, b) in result.params.items():
        click.echo(f"{key:<32} {a:>12.5g} {b:>12.5g}")
    click.echo(
        f"{'target':<24} {'points':>6} {'rms (dec)':>10} {'max (dec)':>10} {'R² log':>8}  figure: run / model"
    )
    for q in result.quality:
        fig = f"{q.figure}: {_g(q.measured)} / {_g(q.model)}" if q.figure else ""
        click.echo(
            f"{q.label:<24} {q.points:>6} {q.rms_decades:>10.4f} {q.max_decades:>10.4f}"
            f" {q.r2_log:>8.5f}  {fig}"
        )
    click.echo(f"wrote {out_path}; use it with --chip 'sim://?calibration={out_path}'")


def _g(v: float | None) -> str:
    return "-" if v is None else f"{v:.4g}"
