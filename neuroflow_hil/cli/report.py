"""`neuroflow-hil report --db RUNS.db [--bench FILE.json ...] -o report.html [--pdf report.pdf]`.

One self-contained page (figures embedded) with the chip's identity, its Fig. 2 panels beside
the seed's values, the per-device array map, and the benchmark tables of the bench files given.
"""

from __future__ import annotations

import click
from tqdm import tqdm

from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.cli.characterize import DB_HELP
from neuroflow_hil.outputs import output_path, write_atomically
from neuroflow_hil.physics.calibration import DEFAULT_CALIBRATION, load_calibration


@click.command()
@click.option("--db", "db_path", default=None, help=DB_HELP)
@click.option(
    "--runs",
    "runs_spec",
    default=None,
    help="Runs to show: 5 | 3,4,7 | 2-6 | g1 [default: the latest group].",
)
@click.option(
    "--bench",
    "bench_files",
    multiple=True,
    help="Benchmark JSON (bench --json, bench_scenes.py/bench_real.py --out); repeatable.",
)
@click.option(
    "--calibration",
    "calibration_path",
    default=None,
    help="Calibration TOML to judge the fit of and start the array map from [default: built-in].",
)
@click.option("-o", "--out", "out", default="report.html", show_default=True, help="HTML file to write.")
@click.option("--pdf", "pdf_out", default=None, help="Also print the page to this PDF (needs Chromium).")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def report(
    db_path: str | None,
    runs_spec: str | None,
    bench_files: tuple[str, ...],
    calibration_path: str | None,
    out: str,
    pdf_out: str | None,
    no_progress: bool,
) -> None:
    """Write the reproduction report: Fig. 2, the array map and the benchmark, as one page."""
    from neuroflow_hil.report.bench_inputs import load_bench
    from neuroflow_hil.report.pdf import print_pdf
    from neuroflow_hil.report.render import render_html
    from neuroflow_hil.report.sections import build_report, select_runs

    html_path = output_path(out, (".html",), "-o")
    pdf_path = output_path(pdf_out, (".pdf",), "--pdf") if pdf_out else None
    bench = [load_bench(f) for f in bench_files]
    calibration = load_calibration(calibration_path)
    label = calibration_path or f"built-in ({DEFAULT_CALIBRATION.name})"
    with RunStore(db_path, must_exist=True) as store:
        db = store.path
        recs = select_runs(store, runs_spec)
        runs = [(r, store.points(r.id)) for r in recs]
    bar = tqdm(desc="array map", unit="device", leave=False, disable=True if no_progress else None)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        doc = build_report(db, runs, calibration, label, bench, progress)
    finally:
        bar.close()
    write_atomically(html_path, render_html(doc))
    click.echo(f"wrote {html_path} ({len(runs)} runs, {len(bench)} bench files)")
    for section, why in doc.missing.items():
        click.echo(f"  {section}: missing: {why}")
    if pdf_path is not None:
        print_pdf(html_path, pdf_path)
        click.echo(f"wrote {pdf_path}")
