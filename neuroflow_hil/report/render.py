"""The report page: the sections laid out by a Jinja2 template."""

from __future__ import annotations

from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape

from neuroflow_hil.report import seed
from neuroflow_hil.report.sections import Report


def fmt_number(v: object) -> str:
    """A number as a table cell: four significant figures, '—' for none."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, float)):
        return "—" if v != v else f"{v:.4g}"
    return str(v)


def _environment() -> Environment:
    env = Environment(
        loader=PackageLoader("neuroflow_hil.report", "templates"),
        autoescape=select_autoescape(default=True, default_for_string=True),
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.globals.update(g=fmt_number, pct=seed.pct, seed_paper=seed.PAPER)
    return env


def render_html(report: Report) -> str:
    return _environment().get_template("report.html.j2").render(r=report)

