"""`neuroflow-hil` command line. Each sub-command lives in its own module of this package.

User mistakes (bad URL, bad file, out-of-limit request) end with one `error:` line and exit
code 2, never a traceback.
"""

from __future__ import annotations

import sys
from importlib import import_module

import click

from neuroflow_hil import __version__
from neuroflow_hil.driver.errors import ChipError

# module name -> attribute names of click commands/groups it provides
_COMMAND_MODULES: dict[str, tuple[str, ...]] = {
    "neuroflow_hil.cli.info": ("info",),
    "neuroflow_hil.cli.demo": ("demo",),
    "neuroflow_hil.cli.bench": ("bench",),
    "neuroflow_hil.cli.characterize": ("characterize",),
    "neuroflow_hil.cli.runs": ("runs",),
    "neuroflow_hil.cli.calibrate": ("calibrate",),
    "neuroflow_hil.cli.report": ("report",),
    "neuroflow_hil.cli.instrument": ("instrument",),
    "neuroflow_hil.cli.firmware": ("firmware",),
}


class _Group(click.Group):
    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except (ChipError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
            click.echo(f"error: {exc}", err=True)
            ctx.exit(2)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            ctx.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="neuroflow-hil")
def cli() -> None:
    """Driver, firmware tools and vision loop for a floating-gate synaptic transistor array."""


def _register() -> None:
    for module, names in _COMMAND_MODULES.items():
        mod = import_module(module)
        for name in names:
            cli.add_command(getattr(mod, name))


_register()


def main() -> None:
    cli.main(prog_name="neuroflow-hil", standalone_mode=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
