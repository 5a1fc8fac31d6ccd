"""`neuroflow-hil demo`: run a source through the chip and the ROI flow pipeline."""

from __future__ import annotations

import click
from tqdm import tqdm

from neuroflow_hil.cli.info import CHIP_OPTION_HELP
from neuroflow_hil.vision.demo import run_demo
from neuroflow_hil.vision.flow import make_engine


@click.command()
@click.option("--source", default="synthetic:vehicle", show_default=True,
              help="Frames: synthetic:vehicle|uav|pingpong|grasp, a video, an image folder, camera:N.")
@click.option("--chip", "chip_url", default="sim://", show_default=True, help=CHIP_OPTION_HELP)
@click.option("--out", "out_dir", default="out/demo", show_default=True, help="Output folder.")
@click.option("--frames", default=20, show_default=True, type=click.IntRange(2, None))
@click.option("--flow", "engine", default="farneback", show_default=True, help="Flow engine.")
def demo(source: str, chip_url: str, out_dir: str, frames: int, engine: str) -> None:
    """Run a scene through the chip and the ROI pipeline; write an annotated video + summary."""
    make_engine(engine).close()  # a bad engine name fails before any work
    with tqdm(total=frames, desc="demo", unit="frame", leave=False, delay=1.0) as bar:
        summary = run_demo(source, chip_url, out_dir, frames, engine,
                           on_frame=lambda _res: bar.update())

    def fmt(v: object, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    click.echo(f"{summary['frames']} frames of {source} on {chip_url} with {engine}")
    click.echo(f"cue detection {fmt(summary['cue_ms'], '.3f')} ms, flow "
               f"{fmt(summary['inference_ms'], '.2f')} ms, processing "
               f"{fmt(summary['processing_ms'], '.2f')} ms (medians)")
    click.echo(f"ROI area {fmt(summary['roi_fraction'] and 100 * summary['roi_fraction'], '.1f')}%"
               f" of the frame, in {summary['frames_with_roi']} frames; recall "
               f"{fmt(summary['recall'], '.3f')}")
    click.echo(f"wrote {summary['video']} and {out_dir}/summary.json")
