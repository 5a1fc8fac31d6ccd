"""`neuroflow-hil info`: what a chip says about itself."""

from __future__ import annotations

import json

import click

from neuroflow_hil import __version__, native
from neuroflow_hil.driver.registry import open_chip

CHIP_OPTION_HELP = "Chip URL: sim://, serial:///dev/ttyACM0, socket://HOST:PORT, usb://VID:PID, visa://RES"


@click.command()
@click.option("--chip", "chip_url", default="sim://", show_default=True, help=CHIP_OPTION_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def info(chip_url: str, as_json: bool) -> None:
    """Show the array shape, limits, versions and calibration of a chip, and which compiled
    kernels this installation runs (native, or the Python path and why)."""
    with open_chip(chip_url) as chip:
        data = chip.info.as_dict()
    data["software_version"] = __version__
    data["kernels"] = native.kernels()
    if as_json:
        click.echo(json.dumps(data, indent=2, sort_keys=True))
        return
    click.echo(f"chip        {data['url']}  ({data['backend']} backend)")
    click.echo(f"array       {data['rows']} x {data['cols']}")
    click.echo(f"board       {data['board']}")
    for key in ("firmware_version", "model_version", "serial", "calibration"):
        if data[key]:
            click.echo(f"{key.replace('_', ' '):<11} {data[key]}")
    click.echo("limits")
    for key, value in data["limits"].items():
        click.echo(f"  {key:<20} {value:g}")
    click.echo(f"software    neuroflow-hil {__version__}")
    click.echo("kernels")
    for key, value in data["kernels"].items():
        click.echo(f"  {key:<20} {value}")
