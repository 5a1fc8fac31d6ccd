"""Array-size study: ROI share, recall, inference ratio and cue time against the array size.

Runs `neuroflow-hil bench` (the same code, `vision.bench.run_bench`) with the simulated chip
at each array size (`sim://?rows=N&cols=N`), once with the chip alone (the ROIs are the
flagged cells, `--cues tighten=false`) and once with the default cue stage (boxes tightened
to the changed pixels inside the flagged cells), on the four synthetic scenes and the real
sequences of the data folder (found as `scripts/bench_real.py` finds them).

    .venv/bin/python scripts/bench_arrays.py [--sizes 4,8,16,32,64] [--flow dis-fast]
        [--frames 20] [--scenes vehicle,uav,pingpong,grasp] [--no-real] [--data DIR]
        [--only NAME] [--out FILE] [--plot [FILE]] [PATH[=GT] ...]

Per case: `roi_fraction` (mean ROI share of the frame), `recall_min` and `recall` (worst and
mean share of the truly moving pixels inside the ROIs), `roi_precision`, `inference_ratio`
and `cue_ms` (the cue stage in the loop). A table goes to stderr, the summary JSON to stdout;
`--out FILE` writes the whole document (with every full benchmark result). `--plot` draws ROI
share, recall and cue time against the array size (one colour per scene, the chip alone
solid, tightened dashed) to FILE, default `docs/array_sizes.png`. A frame smaller than an
array (or any other failure of a case) is reported under `errors` and the other cases still
run; the exit status is then 1. The benchmark's software peer (host-only change detection)
does not depend on the array and is left out here (`scripts/bench_real.py` reports it).
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
from pathlib import Path
from typing import Any

import cv2
from bench_real import (
    ROOT,
    UsageError,
    add_sequence_args,
    fail,
    fmt,
    pct,
    rounded,
    sequences,
)
from tqdm import tqdm

from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.vision.bench import kernels, run_bench
from neuroflow_hil.vision.synthetic import KINDS

DEFAULT_SIZES = "4,8,16,32,64"
DEFAULT_PLOT = ROOT / "docs" / "array_sizes.png"
#: The two cue stages compared: the chip's cells alone, and tightened (the default settings).
VARIANTS = {"chip_alone": {"tighten": False}, "tightened": None}
KEYS = ("roi_fraction", "recall_min", "recall", "roi_precision", "inference_ratio", "cue_ms")
#: The software peer (host-only change detection) does not depend on the array: left out.
NO_PEER = {"peer": False} if "peer" in inspect.signature(run_bench).parameters else {}


def chip_url(base: str, size: int) -> str:
    return f"{base}{'&' if '?' in base else '?'}rows={size}&cols={size}"


def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise UsageError(f"--sizes {text}: not a list of integers") from None
    if not sizes or any(s < 1 for s in sizes):
        raise UsageError(f"--sizes {text}: give array sizes of at least 1")
    return sizes


def parse_scenes(text: str) -> list[str]:
    kinds = [s.strip().removeprefix("synthetic:") for s in text.split(",") if s.strip()]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise UsageError(f"--scenes {','.join(unknown)}: unknown (known: {', '.join(KINDS)})")
    return kinds


def case_row(result: dict, engine: str) -> dict:
    e = result["engines"][engine]
    return rounded({"frames": result.get("frames"), **{k: e.get(k) for k in KEYS}})


def format_rows(summary: dict) -> str:
    """A row per scene and array size: the chip alone, then tightened."""
    scenes = summary["scenes"]
    width = max([len("scene")] + [len(s) for s in scenes]) + 2
    cols = (("ROI %", 7, lambda c: fmt(pct(c.get("roi_fraction")), ".1f")),
            ("rec min", 8, lambda c: fmt(c.get("recall_min"))),
            ("recall", 7, lambda c: fmt(c.get("recall"))),
            ("inf r", 7, lambda c: fmt(c.get("inference_ratio"))),
            ("cue ms", 8, lambda c: fmt(c.get("cue_ms"))))
    part = sum(w for _, w, _ in cols)
    top = f"{'':<{width}}{'':>8}  {'chip alone':^{part}}  {'tightened':^{part}}"
    head = f"{'scene':<{width}}{'array':>8}" + "".join(
        "  " + "".join(f"{h:>{w}}" for h, w, _ in cols) for _ in VARIANTS)
    lines = [top, head, "-" * len(head)]
    for scene, by_variant in scenes.items():
        for size in summary["sizes"]:
            key = f"{size}x{size}"
            cells = []
            for variant in VARIANTS:
                case = by_variant.get(variant, {}).get(key)
                cells.append("".join(f"{get(case):>{w}}" for _, w, get in cols) if case
                             else f"{'-':>{part}}")
            lines.append(f"{scene:<{width}}{key:>8}" + "".join("  " + c for c in cells))
    for case, message in summary.get("errors", {}).items():
        lines.append(f"{case}: failed: {message}")
    lines.append(f"engine {summary['engine']}, {summary['frames']} frames per case; ROI % = mean "
                 "share of the frame in ROIs; rec min / recall = worst / mean share of moving "
                 "pixels inside the ROIs; inf r = inference ratio neuromorphic/conventional")
    return "\n".join(lines)


def plot(summary: dict, path: Path) -> None:
    """ROI share, recall and cue ms against the array size; solid = chip alone, dashed =
    tightened, one colour per scene."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    sizes = summary["sizes"]
    scenes = list(summary["scenes"])
    cmap = plt.get_cmap("tab10" if len(scenes) <= 10 else "tab20")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    panels = (("roi_fraction", "ROI share of the frame"), ("recall", "ROI recall (mean)"),
              ("cue_ms", "cue stage in the loop (ms)"))
    styles = {"chip_alone": "-", "tightened": "--"}
    for ax, (key, title) in zip(axes, panels, strict=True):
        for i, scene in enumerate(scenes):
            for variant, style in styles.items():
                cases = summary["scenes"][scene].get(variant, {})
                pts = [(s, cases[f"{s}x{s}"][key]) for s in sizes
                       if f"{s}x{s}" in cases and cases[f"{s}x{s}"].get(key) is not None]
                if pts:
                    xs, ys = zip(*pts, strict=True)
                    ax.plot(xs, ys, style, marker="o", markersize=3, color=cmap(i % cmap.N),
                            label=scene if variant == "chip_alone" else None)
        ax.set_xscale("log", base=2)
        ax.set_xticks(sizes, [f"{s}×{s}" for s in sizes])
        ax.minorticks_off()
        ax.set_xlabel("array size")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        if key != "cue_ms":
            ax.set_ylim(-0.02, 1.02)
    scene_legend = axes[0].legend(fontsize=7, loc="best", title="scene", title_fontsize=7)
    axes[0].add_artist(scene_legend)
    axes[1].legend(handles=[Line2D([], [], color="k", linestyle="-", label="chip alone"),
                            Line2D([], [], color="k", linestyle="--", label="tightened")],
                   fontsize=7, loc="best")
    fig.suptitle(f"Array size: {summary['engine']}, {summary['frames']} frames per case, "
                 f"chip {summary['chip']}", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_sequence_args(ap)
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help=f"array sizes N (N x N; default "
                    f"{DEFAULT_SIZES})")
    ap.add_argument("--flow", default="dis-fast", help="the flow engine (default dis-fast)")
    ap.add_argument("--frames", type=int, default=20, help="frames per case (default 20)")
    ap.add_argument("--scenes", default=",".join(KINDS),
                    help=f"synthetic scenes (default {','.join(KINDS)}; empty: none)")
    ap.add_argument("--no-real", action="store_true", help="leave out the real sequences")
    ap.add_argument("--chip", default="sim://",
                    help="the simulated chip; rows and cols are added (default sim://)")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1)")
    ap.add_argument("--out", type=Path, default=None,
                    help="also write the whole JSON document (every full result) here")
    ap.add_argument("--plot", type=Path, nargs="?", const=DEFAULT_PLOT, default=None,
                    metavar="FILE", help=f"draw the plot (default file {DEFAULT_PLOT.relative_to(ROOT)})")
    args = ap.parse_args()
    prog = Path(sys.argv[0]).name
    if args.frames < 2:
        fail(prog, "--frames must be at least 2")
    engine = args.flow
    if not engine or "," in engine:
        fail(prog, "--flow names one engine")
    try:
        sizes = parse_sizes(args.sizes)
        kinds = parse_scenes(args.scenes)
        root, real = sequences(args, use_data=not args.no_real)
    except UsageError as e:
        fail(prog, str(e))
    cases = [(kind, f"synthetic:{kind}", None) for kind in kinds]
    cases += [(s.name, s.source, s.gt) for s in real]
    if not cases:
        fail(prog, "no scene and no real sequence to run")

    summary: dict[str, Any] = {"engine": engine, "frames": args.frames, "sizes": sizes,
                               "chip": args.chip, "data": None if root is None else str(root),
                               "kernels": kernels(), "scenes": {}}
    errors: dict[str, str] = {}
    whole: dict[str, dict] = {}
    runs = [(c, size, variant) for c in cases for size in sizes for variant in VARIANTS]
    with tqdm(runs, desc="arrays", unit="case", file=sys.stderr) as bar:
        for (name, source, gt), size, variant in bar:
            key = f"{size}x{size}"
            bar.set_postfix_str(f"{name} {key} {variant}")
            try:
                result = run_bench(source, [engine], gt=gt, chip_url=chip_url(args.chip, size),
                                   frames=args.frames, threads=args.threads, progress=False,
                                   cue_settings=VARIANTS[variant], **NO_PEER)
            except (ChipError, OSError, ValueError, cv2.error) as e:
                errors[f"{name} {key} {variant}"] = str(e).splitlines()[0] if str(e) else \
                    type(e).__name__
                continue
            summary["scenes"].setdefault(name, {}).setdefault(variant, {})[key] = \
                case_row(result, engine)
            whole.setdefault(name, {}).setdefault(variant, {})[key] = result
    if errors:
        summary["errors"] = errors

    print(format_rows(summary), file=sys.stderr, flush=True)
    print(json.dumps(summary, indent=2))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"summary": summary, "runs": whole}, indent=2) + "\n")
        print(f"whole document in {args.out}", file=sys.stderr)
    if args.plot is not None:
        plot(summary, args.plot)
        print(f"plot in {args.plot}", file=sys.stderr)
    if errors:
        sys.exit(1)


if __name__ == "__main__":
    main()
