"""`neuroflow-hil bench`: conventional vs neuromorphic optical flow on the same frames."""

from __future__ import annotations

import json

import click

from neuroflow_hil.cli.info import CHIP_OPTION_HELP
from neuroflow_hil.cli.vision_options import cues_option, encoder_option
from neuroflow_hil.vision.bench import PASSES, format_table, run_bench
from neuroflow_hil.vision.cues import parse_cue_settings
from neuroflow_hil.vision.encoder import EncoderParams


@click.command()
@click.option("--source", required=True,
              help="Frames: synthetic:vehicle|uav|pingpong|grasp, a video, an image folder, camera:N.")
@click.option("--gt", default=None,
              help="Ground truth: a .flo file, or a folder of PNG masks (nonzero = moving), "
                   "CDnet groundtruth/, DAVIS Annotations/, KITTI flow_occ/ or .flo files.")
@click.option("--chip", "chip_url", default="sim://", show_default=True, help=CHIP_OPTION_HELP)
@click.option("--flow", "flow", default="farneback,dis-fast", show_default=True,
              help="Comma-separated engines: farneback, dis-ultrafast, dis-fast, dis-medium, "
                   "tvl1, deepflow (opencv-contrib), raft:WEIGHTS.pt.")
@click.option("--frames", default=30, show_default=True, type=click.IntRange(2, None),
              help="Frames to read from the source.")
@click.option("--stride", default=1, show_default=True, type=click.IntRange(1, None),
              help="Every N-th frame of the source: a lower frame rate, so everything moves "
                   "N times as far between frames (flow truth is then left out). --frames "
                   "counts the frames taken.")
@click.option("--threads", default=1, show_default=True, type=click.IntRange(1, None),
              help="OpenCV threads (both modes).")
@click.option("--roi-workers", default=1, show_default=True, type=click.IntRange(1, None),
              help="ROIs computed concurrently in the neuromorphic mode.")
@encoder_option
@cues_option
@click.option("--passes", type=click.Choice(PASSES), default="interleaved", show_default=True,
              help="interleaved: both modes frame by frame; blocks: each mode five frames "
                   "in a row, in turn; separate: all frames through the neuromorphic loop, "
                   "then all through the conventional one.")
@click.option("--overlap", is_flag=True,
              help="Also run the neuromorphic mode as a two-stage pipeline: the next frame's "
                   "cue stage on a Python worker thread (on a second chip of the same URL) "
                   "beside this frame's flow; adds cue_ms_overlapped, cue_wait_ms, wall_ms.")
@click.option("--peer/--no-peer", default=True, show_default=True,
              help="Also run the software peer: host-only frame differencing (no chip) with "
                   "the cue stage's ROI rules, timed and scored beside the chip's cues; "
                   "--no-peer leaves it out (each engine's peer is then null).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def bench(source: str, gt: str | None, chip_url: str, flow: str, frames: int, stride: int,
          threads: int,
          roi_workers: int, encoder: str, cues: str, passes: str, overlap: bool, peer: bool,
          as_json: bool) -> None:
    """Run both modes per flow engine and report times, ROI fraction, accuracy and ratios."""
    engines = [e.strip() for e in flow.split(",") if e.strip()]
    result = run_bench(source, engines, gt=gt, chip_url=chip_url, frames=frames,
                       threads=threads, roi_workers=roi_workers, progress=not as_json,
                       encoder_params=EncoderParams.parse(encoder), passes=passes,
                       overlap=overlap, cue_settings=parse_cue_settings(cues), peer=peer,
                       stride=stride)
    if encoder:
        result["encoder"] = encoder
    if cues:
        result["cues"] = cues
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        click.echo(format_table(result))
