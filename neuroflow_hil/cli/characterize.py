"""`neuroflow-hil characterize PROCEDURE --chip URL [--cell I,J] [params] [--db FILE] [--resume RUN]`.

One sub-command per procedure, its parameters as options (`characterize transfer --help`).
Every point goes into the run store as it is measured (default `./neuroflow-runs.db` or
`$NEUROFLOW_DB`). Ctrl-C or SIGTERM puts the chip in the safe state, marks the run aborted
and keeps every point; `--resume RUN` continues it.
"""

from __future__ import annotations

import contextlib
import json
import shlex
import signal
import sys
from collections.abc import Iterator
from typing import Any

import click

from neuroflow_hil import __version__
from neuroflow_hil.characterization.figures import check_targets, extract
from neuroflow_hil.characterization.procedures import ALL_SEQUENCE, PROCEDURES, Procedure, run_procedure
from neuroflow_hil.characterization.store import DB_ENV, RunStore, interrupt_handler
from neuroflow_hil.cli.info import CHIP_OPTION_HELP
from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip

DB_HELP = f"Run database (SQLite). Default: ${DB_ENV}, else ./neuroflow-runs.db."


def parse_cell(raw: str | None) -> tuple[int, int] | None:
    if raw is None:
        return None
    try:
        i, j = (int(s) for s in raw.split(","))
    except ValueError:
        raise ConfigError(f"--cell must be ROW,COL (e.g. 0,0), got {raw!r}") from None
    return i, j


@contextlib.contextmanager
def _interrupts_deferred_during_writes() -> Iterator[None]:
    """Ctrl-C and SIGTERM (e.g. a job scheduler stopping us) take the same clean abort path,
    and never land in the middle of a store write."""
    old = {sig: signal.signal(sig, interrupt_handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def next_commands(db_path: str | None, runs: str, plot_name: str) -> list[str]:
    """The commands that look at what was just measured, with the same `--db` (so following
    them reads this run's database, not the default one)."""
    db = f" --db {shlex.quote(db_path)}" if db_path else ""
    return [
        f"plot:   neuroflow-hil runs plot {runs}{db} -o {plot_name}",
        f"report: neuroflow-hil report{db} -o report.html",
    ]


def _report(store: RunStore, run_id: int, as_json: bool) -> bool:
    rec = store.get_run(run_id)
    fig = extract(rec, store.points(run_id))
    checks = check_targets(rec, fig)
    if as_json:
        click.echo(
            json.dumps(
                {
                    "run": rec.id,
                    "procedure": rec.procedure,
                    "status": rec.display_status,
                    "figures": fig,
                    "targets": [c.__dict__ for c in checks],
                },
                sort_keys=True,
            )
        )
    else:
        click.echo(f"run {rec.id} {rec.procedure}: {rec.display_status}, {rec.n_points} points")
        for c in checks:
            click.echo(f"  Fig. {c.figure:<3} {'PASS' if c.ok else 'FAIL'}  {c.what}: {c.measured}")
    return all(c.ok for c in checks)


def _run_one(
    chip: Chip,
    store: RunStore,
    name: str,
    params: dict[str, Any],
    cell: tuple[int, int],
    resume: int | None,
    group: int | None,
    progress: bool,
) -> int:
    try:
        return run_procedure(
            chip,
            store,
            name,
            params,
            cell,
            resume=resume,
            group_id=group,
            progress=progress,
            software_version=__version__,
        ).run_id
    except KeyboardInterrupt as exc:
        run_id = getattr(exc, "run_id", None)
        if run_id is None:
            click.echo("aborted before the run started; nothing was stored", err=True)
            sys.exit(130)
        last = store.get_run(run_id)
        click.echo(
            f"aborted: chip left safe; run {last.id} keeps {last.n_points} points"
            f" (continue with --resume {last.id})",
            err=True,
        )
        sys.exit(130)


def _common(f: Any) -> Any:
    for opt in reversed(
        (
            click.option("--chip", "chip_url", default=None, help=CHIP_OPTION_HELP + " [default: sim://]"),
            click.option(
                "--cell", "cell_raw", default=None, help="Device ROW,COL for one-device procedures."
            ),
            click.option("--db", "db_path", default=None, help=DB_HELP),
            click.option("--resume", "resume", type=int, default=None, help="Continue interrupted run RUN."),
            click.option("--json", "as_json", is_flag=True, help="Print the result as JSON."),
            click.option("--no-progress", is_flag=True, help="No progress bar."),
        )
    ):
        f = opt(f)
    return f


def _make_command(proc: Procedure) -> click.Command:
    def callback(
        chip_url: str | None,
        cell_raw: str | None,
        db_path: str | None,
        resume: int | None,
        as_json: bool,
        no_progress: bool,
        **raw: Any,
    ) -> None:
        given = {k: v for k, v in raw.items() if v is not None}
        if resume is not None and (given or cell_raw is not None):
            raise ConfigError("--resume continues a run with its stored parameters; give no others")
        with RunStore(db_path, must_exist=resume is not None) as store:
            if resume is not None:
                rec = store.get_run(resume)
                chip_url = chip_url or rec.chip_url
            if cell_raw is not None and not proc.single_cell:
                raise ConfigError(f"{proc.name} measures every cell of the array; --cell does not apply")
            cell = parse_cell(cell_raw) or (0, 0)
            with open_chip(chip_url or "sim://") as chip, _interrupts_deferred_during_writes():
                run_id = _run_one(chip, store, proc.name, given, cell, resume, None, not no_progress)
            _report(store, run_id, as_json)
        if not as_json:
            for line in next_commands(db_path, str(run_id), f"{proc.name}.png"):
                click.echo(line)

    params = [
        click.Option(
            [f"--{p.name.replace('_', '-')}"],
            default=None,
            help=f"{p.help} [{p.unit + ', ' if p.unit else ''}default: {p.default}]",
        )
        for p in proc.params
    ]
    cmd = click.command(proc.name, help=proc.summary, short_help=proc.summary)(_common(callback))
    cmd.params.extend(params)
    return cmd


@click.group()
def characterize() -> None:
    """Run a Fig. 2 characterisation procedure on a chip, storing every point as it goes."""


for _proc in PROCEDURES.values():
    characterize.add_command(_make_command(_proc))


@characterize.command("all")
@click.option("--chip", "chip_url", default="sim://", show_default=True, help=CHIP_OPTION_HELP)
@click.option("--cell", "cell_raw", default=None, help="Device ROW,COL for one-device procedures.")
@click.option("--db", "db_path", default=None, help=DB_HELP)
@click.option("--resume", "resume", type=int, default=None, help="Continue interrupted group G.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as JSON lines.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def all_(
    chip_url: str,
    cell_raw: str | None,
    db_path: str | None,
    resume: int | None,
    as_json: bool,
    no_progress: bool,
) -> None:
    """Every procedure in turn (the whole of Fig. 2), as one group of runs; exit 1 if a target fails."""
    cell = parse_cell(cell_raw) or (0, 0)
    ok = True
    with RunStore(db_path, must_exist=resume is not None) as store:
        if resume is None:
            group = store.new_group_id()
            existing: list = []
        else:
            group = resume
            existing = store.group_runs(group)
            if not existing:
                raise ConfigError(f"no runs in group {group} of {store.path}")
        if not as_json:
            click.echo(f"group g{group} ({store.path})")
        with open_chip(chip_url) as chip, _interrupts_deferred_during_writes():
            for k, (name, params) in enumerate(ALL_SEQUENCE):
                rec = existing[k] if k < len(existing) else None
                if rec is not None and rec.status == "completed":
                    run_id = rec.id
                else:
                    run_id = _run_one(
                        chip,
                        store,
                        name,
                        {} if rec else params,
                        cell,
                        rec.id if rec else None,
                        group,
                        not no_progress,
                    )
                ok &= _report(store, run_id, as_json)
    if not as_json:
        click.echo(f"all targets met: {'yes' if ok else 'NO'}")
        for line in next_commands(db_path, f"g{group}", "fig2.png"):
            click.echo(line)
    if not ok:
        sys.exit(1)
