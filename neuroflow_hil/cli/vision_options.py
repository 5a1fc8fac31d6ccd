"""Command-line options shared by `bench` and `demo`: the encoder's and the cue stage's
settings as `KEY=VALUE,...`."""

from __future__ import annotations

import click

encoder_option = click.option(
    "--encoder", "encoder", default="", metavar="KEY=VALUE,...",
    help="Eq. 1-3 settings: a, vth, plus1, bia1, plus2, bia2, width_s, change, row_step, "
         "reference (camera: the previous frame moved with the camera, the default; previous: "
         "the frame difference), noise_z, tolerance_px, open_px, join_share (a moving camera: "
         "weak cells touching strong ones join them; 0: off), speck_z, speck_level, "
         "speck_px, speck_frames (small things on a still camera; speck_z=0: off), "
         "common_mode_quantile (reference=previous).")

cues_option = click.option(
    "--cues", "cues", default="", metavar="KEY=VALUE,...",
    help="Cue settings over the flow engine's defaults, e.g. min_long_side_px (DIS takes its "
         "scales from a crop's longer side), pad_px, min_side_px, connectivity, task_pad_px, "
         "tighten, full_frame_share (the break-even rule), dense_cells_share, "
         "dense_pixels_share, dense_tracks_share (the dense-motion rule).")
