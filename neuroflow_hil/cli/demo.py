"""`neuroflow-hil demo`: run a scene through the chip and the ROI flow pipeline."""

from __future__ import annotations

import click
import numpy as np

from neuroflow_hil.cli.info import CHIP_OPTION_HELP
from neuroflow_hil.driver.registry import open_chip


@click.command()
@click.option("--source", default="synthetic:vehicle", show_default=True, help="Frame source.")
@click.option("--chip", "chip_url", default="sim://", show_default=True, help=CHIP_OPTION_HELP)
@click.option("--out", "out_dir", default="out/demo", show_default=True, help="Output folder.")
@click.option("--frames", default=20, show_default=True, type=click.IntRange(1, None))
def demo(source: str, chip_url: str, out_dir: str, frames: int) -> None:
    """Run a scene through the chip and report what the array saw."""
    with open_chip(chip_url) as chip:
        rows, cols = chip.shape
        for n in range(frames):
            amps = np.zeros(chip.shape)
            amps[n % rows, n % cols] = -7.5
            cur = chip.pulse_and_read(amps, 1e-4)
            where = np.unravel_index(cur.argmax(), cur.shape)
            click.echo(f"frame {n:3d}: max I_ds {cur.max():.3e} A at {where}")
