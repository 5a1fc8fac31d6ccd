"""`neuroflow-hil runs list|show|export|plot`: look at stored characterisation runs.

RUNS arguments take a run id (`5`), a list (`3,4,7`), a range (`2-6`) or a group of runs
started together by `characterize all` (`g1`).
"""

from __future__ import annotations

import json

import click

from neuroflow_hil.characterization.figures import check_targets, extract
from neuroflow_hil.characterization.store import RunStore, iter_runs_arg
from neuroflow_hil.cli.characterize import DB_HELP
from neuroflow_hil.driver.errors import ConfigError

_db = click.option("--db", "db_path", default=None, help=DB_HELP)


@click.group()
def runs() -> None:
    """List, show, export and plot stored characterisation runs."""


@runs.command("list")
@_db
@click.option("--procedure", default=None, help="Only runs of this procedure.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def list_(db_path: str | None, procedure: str | None, as_json: bool) -> None:
    """One line per run: id, group, procedure, status, progress, start time, chip."""
    with RunStore(db_path, must_exist=True) as store:
        recs = store.list_runs(procedure)
    if as_json:
        click.echo(json.dumps([r.as_dict() for r in recs], indent=2, sort_keys=True))
        return
    if not recs:
        click.echo(f"no runs in {store.path}")
        return
    click.echo(
        f"{'id':>4} {'group':>5} {'procedure':<11} {'status':<11} {'points':>7}  {'started':<23}  chip"
    )
    for r in recs:
        group = f"g{r.group_id}" if r.group_id else ""
        click.echo(
            f"{r.id:>4} {group:>5} {r.procedure:<11} {r.display_status:<11} {r.n_points:>7}"
            f"  {r.started_at[:23]:<23}  {r.chip_url}"
        )


@runs.command()
@click.argument("run")
@_db
@click.option("--json", "as_json", is_flag=True, help="Print metadata and extracted figures as JSON.")
def show(run: str, db_path: str | None, as_json: bool) -> None:
    """Metadata, extracted figures (e.g. memory_window_v) and Fig. 2 target checks of RUN."""
    with RunStore(db_path, must_exist=True) as store:
        out = []
        for rec in iter_runs_arg(store, run):
            fig = extract(rec, store.points(rec.id))
            checks = check_targets(rec, fig)
            out.append(
                {
                    **rec.as_dict(),
                    "figures": fig,
                    "targets": [c.__dict__ for c in checks],
                    "events": [{"at": a, "event": e, "detail": d} for a, e, d in store.events(rec.id)],
                }
            )
    if as_json:
        click.echo(json.dumps(out[0] if len(out) == 1 else out, indent=2, sort_keys=True))
        return
    for d in out:
        click.echo(f"run {d['id']}  {d['procedure']}  {d['status']}")
        for key in ("chip_url", "instrument", "firmware_version", "calibration", "started_at", "ended_at"):
            if d[key]:
                click.echo(f"  {key:<17} {d[key]}")
        click.echo(f"  {'points':<17} {d['n_points']} ({d['steps_done']} of {d['total_steps']} steps)")
        if d["error"]:
            click.echo(f"  {'error':<17} {d['error']}")
        click.echo(f"  {'parameters':<17} {json.dumps(d['params']['procedure'], sort_keys=True)}")
        for k, v in d["figures"].items():
            if not isinstance(v, (list, dict)):
                click.echo(f"  {k:<30} {v:.6g}" if isinstance(v, float) else f"  {k:<30} {v}")
        for c in d["targets"]:
            click.echo(
                f"  Fig. {c['figure']:<3} {'PASS' if c['ok'] else 'FAIL'}  {c['what']}: {c['measured']}"
            )


@runs.command()
@click.argument("run")
@_db
@click.option("-o", "--out", "out", required=True, help="Output file: .csv or .nc (NetCDF).")
def export(run: str, db_path: str | None, out: str) -> None:
    """Write the points of RUN(S) to CSV (pandas) or NetCDF (xarray)."""
    from neuroflow_hil.characterization.export import export_runs

    with RunStore(db_path, must_exist=True) as store:
        data = [(rec, store.points(rec.id)) for rec in iter_runs_arg(store, run)]
    path = export_runs(data, out)
    click.echo(f"wrote {sum(len(p) for _, p in data)} points of {len(data)} run(s) to {path}")


@runs.command()
@click.argument("run")
@_db
@click.option("-o", "--out", "out", required=True, help="Output file: .png, .svg or .pdf.")
def plot(run: str, db_path: str | None, out: str) -> None:
    """Draw RUN(S) as Fig. 2-style panels, one per run."""
    from neuroflow_hil.characterization.plots import save_plot

    with RunStore(db_path, must_exist=True) as store:
        data = [(rec, store.points(rec.id)) for rec in iter_runs_arg(store, run)]
    if not data:
        raise ConfigError(f"no runs match {run!r}")
    path = save_plot(data, out)
    click.echo(f"wrote {path}")
