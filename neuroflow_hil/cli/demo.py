"""`neuroflow-hil demo`: run a source through the chip and the ROI flow pipeline."""

from __future__ import annotations

import signal

import click

from neuroflow_hil.cli.info import CHIP_OPTION_HELP
from neuroflow_hil.cli.vision_options import cues_option, encoder_option
from neuroflow_hil.live.runner import TASK_CHOICES, RunConfig, run_configured
from neuroflow_hil.vision.flow import make_engine

# Exit codes after a stop that is not a success: shells' 128 + signal number, 1 for a lost
# source or chip.
_EXIT = {"interrupted": 128 + signal.SIGINT, "terminated": 128 + signal.SIGTERM,
         "source-failed": 1, "chip-failed": 1, "error": 1}


def _exit_code(reason: str, signal_name: str | None) -> int:
    if signal_name and hasattr(signal, signal_name):
        return 128 + int(getattr(signal, signal_name))
    return _EXIT[reason]


@click.command()
@click.option("--source", default="synthetic:vehicle", show_default=True,
              help="Frames: synthetic:vehicle|uav|pingpong|grasp, a video, an image folder, camera:N.")
@click.option("--gt", default=None,
              help="Ground truth of a file or folder source, as bench --gt takes it (PNG "
                   "masks, CDnet groundtruth/, DAVIS Annotations/, KITTI flow_occ/, .flo); "
                   "with --score each frame is scored against it.")
@click.option("--chip", "chip_url", default="sim://", show_default=True, help=CHIP_OPTION_HELP)
@click.option("--out", "out_dir", default="out/demo", show_default=True, help="Output folder.")
@click.option("--frames", default=None, type=click.IntRange(2, None),
              help="Frames to process [default: 20; a camera runs until Ctrl-C].")
@click.option("--flow", "engine", default="farneback", show_default=True, help="Flow engine.")
@click.option("--task", default="all", show_default=True, type=click.Choice(TASK_CHOICES),
              help="Task run on the ROI flow.")
@click.option("--realtime", is_flag=True,
              help="Play files and synthetic scenes at their frame rate (drops counted).")
@click.option("--fps", type=click.FloatRange(0.1, 1000), default=None,
              help="Source rate for --realtime and the video [default: the source's own].")
@click.option("--show", is_flag=True, help="Open a live window when a display exists.")
@click.option("--score/--no-score", default=True, show_default=True,
              help="Score each frame against ground truth where the source has it.")
@encoder_option
@cues_option
@click.option("--snapshot", type=click.IntRange(0, None), default=None,
              help="Also save annotated frame N as frame_NNNNN.png in --out.")
@click.option("--serve", metavar="[HOST:]PORT", default=None,
              help="A live view in the browser on this port (127.0.0.1 unless a host is "
                   "given; elsewhere its URL carries a token, printed at start).")
@click.option("--record-every", type=click.IntRange(1, None), default=1, show_default=True,
              help="Draw and record every N-th frame only.")
@click.option("--record-scale", type=click.FloatRange(0.05, 1.0), default=1.0,
              show_default=True, help="Draw and record at this share of the frame's size.")
def demo(source: str, gt: str | None, chip_url: str, out_dir: str, frames: int | None,
         engine: str, task: str, realtime: bool, fps: float | None, show: bool, score: bool,
         encoder: str, cues: str,
         snapshot: int | None, serve: str | None, record_every: int,
         record_scale: float) -> None:
    """Stream a source through the chip and the ROI pipeline: annotated MP4, per-frame JSONL
    log and summary.json in --out; per-stage latency, drops and fps. Ctrl-C stops cleanly.
    With --realtime the loop never waits for the scores (a thread scores a sample of the
    frames) or for the recording (frames it has no room for are counted as recording drops)."""
    make_engine(engine).close()  # a bad engine name fails before any work
    if frames is None and not source.startswith("camera:"):
        frames = 20
    report = run_configured(
        RunConfig(source=source, gt=gt, chip_url=chip_url, engine=engine, task=task,
                      out_dir=out_dir, frames=frames, realtime=realtime, fps=fps, show=show,
                      score=score, snapshot=snapshot, encoder=encoder, cues=cues,
                      record_every=record_every, record_scale=record_scale, serve=serve),
        say=lambda msg: click.echo(msg, err=True),
    )
    summary = report.summary

    def fmt(v: object, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    click.echo(f"{summary['frames']} frames of {source} on {chip_url} with {engine}")
    click.echo(f"cue detection {fmt(summary['cue_ms'], '.3f')} ms, flow "
               f"{fmt(summary['inference_ms'], '.2f')} ms, processing "
               f"{fmt(summary['processing_ms'], '.2f')} ms (medians)")
    click.echo(f"ROI area {fmt(summary['roi_fraction'] and 100 * summary['roi_fraction'], '.1f')}%"
               f" of the frame, in {summary['frames_with_roi']} frames; recall "
               f"{fmt(summary['recall'], '.3f')}")
    st = summary["stage_ms_median"]
    click.echo("stage medians (ms): " + ", ".join(
        f"{k} {v:.2f}" for k, v in st.items() if v is not None and not k.startswith("task_")))
    if summary.get("scoring") == "off the loop (a sample)":
        click.echo(f"scored {summary['scored']} of {summary['offered']} frames off the loop")
    if summary.get("recording_drops"):
        click.echo(f"{summary['recording_drops']} frames not recorded (the recording fell "
                   "behind; --record-scale or --record-every lighten it)")
    click.echo(f"wrote {summary['video']} and {out_dir}/summary.json")
    if report.reason in _EXIT:
        click.echo(("error: " if report.failed else "") + report.message, err=True)
        raise SystemExit(_exit_code(report.reason, summary.get("signal")))
    click.echo(report.message)
