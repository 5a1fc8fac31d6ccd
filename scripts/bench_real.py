"""The conventional-vs-neuromorphic benchmark on real footage: every sequence of the data folder.

Runs `neuroflow-hil bench` (the same code, `vision.bench.run_bench`) on each real sequence of
the optional data folder and on any sequences named on the command line, for each flow engine,
and prints one table to stderr (a row per sequence and engine) and a compact JSON summary to
stdout; `--out FILE` writes the whole document (the summary and every sequence's full
benchmark result) to FILE.

    .venv/bin/python scripts/bench_real.py [--data DIR] [--flow farneback,dis-fast]
        [--frames N] [--chip URL] [--only NAME[,NAME...]] [--out FILE] [PATH[=GT] ...]

The data folder (`--data DIR`, else `NEUROFLOW_DATA`, else `../shared/data` beside the
repository; absent or empty means none) is read as laid out in the README's "Optional data":
- `middlebury/<Seq>/` (`frame10.png`, `frame11.png`, ground truth `flow10.flo`) as
  `middlebury/<Seq>`;
- `real/<name>/input/` with ground truth `real/<name>/groundtruth/` (CDnet) and
  `real/<name>/JPEGImages/` with `real/<name>/Annotations/` (DAVIS) as `real/<name>`;
- `videos/<clip>.avi` (or any video OpenCV reads; no ground truth) as `videos/<clip>`.

A PATH on the command line is a video, an image folder or a folder of one of those layouts
(a Middlebury folder, a CDnet or DAVIS sequence folder or its `input/`/`JPEGImages/`, or a
whole data folder); `PATH=GT` names its ground truth (as `neuroflow-hil bench --gt`).
`--only` keeps the data folder's sequences with that name, last name part (`RubberWhale`) or
group (`middlebury`, `real`, `videos`; a comma-separated list, or repeated); the sequences
given on the command line always run. A sequence that fails is reported (`errors` in the JSON) and
the others still run; the exit status is then 1. Nothing to run: a one-line error, exit 2.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
from tqdm import tqdm

from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.vision.bench import kernels, run_bench

ROOT = Path(__file__).resolve().parents[1]
#: The optional data folder when neither --data nor NEUROFLOW_DATA names one.
DEFAULT_DATA = ROOT.parent / "shared" / "data"
DEFAULT_FLOW = "farneback,dis-fast"
VIDEO_SUFFIXES = {".avi", ".mp4", ".m4v", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".wmv"}
#: Image folder / ground-truth folder pairs of a sequence folder (CDnet, DAVIS).
SEQUENCE_LAYOUTS = (("input", "groundtruth"), ("JPEGImages", "Annotations"))
MODES = ("conventional", "neuromorphic")
#: The software peer's numbers the summary keeps (when the bench has a peer).
PEER_KEYS = ("method", "cue_ms", "roi_fraction", "recall", "recall_min", "recall_pixels",
             "roi_precision", "inference_ratio", "processing_ratio")


class UsageError(Exception):
    """A one-line error about what to run (exit status 2)."""


@dataclass(frozen=True)
class Sequence:
    name: str
    source: str
    gt: str | None


def default_data_root(given: Path | None) -> Path | None:
    """`given` (it must exist), else `NEUROFLOW_DATA` (empty: none), else the `data` folder of
    a `shared` folder beside the repository; None when there is no such folder or it is
    empty."""
    if given is not None:
        if not given.is_dir():
            raise UsageError(f"--data {given}: no such folder")
        return given
    chosen = os.environ.get("NEUROFLOW_DATA")
    if chosen == "":
        return None
    root = Path(chosen).expanduser() if chosen is not None else DEFAULT_DATA
    return root if root.is_dir() and any(root.iterdir()) else None


def _is_data_root(folder: Path) -> bool:
    return any((folder / part).is_dir() for part in ("middlebury", "real", "videos"))


def _sequence_folder(folder: Path) -> tuple[Path, Path | None] | None:
    """The image folder and ground truth of a CDnet/DAVIS sequence folder (or of its image
    folder itself), else None."""
    for images, truth in SEQUENCE_LAYOUTS:
        if (folder / images).is_dir():
            gt = folder / truth
            return folder / images, gt if gt.is_dir() else None
        if folder.name == images:
            gt = folder.parent / truth
            return folder, gt if gt.is_dir() else None
    return None


def discover(root: Path) -> list[Sequence]:
    """Every real sequence of a data folder, in a fixed order (Middlebury, real, videos)."""
    out: list[Sequence] = []
    mb = root / "middlebury"
    if mb.is_dir():
        for seq in sorted(p for p in mb.iterdir() if (p / "frame10.png").is_file()):
            flo = seq / "flow10.flo"
            out.append(Sequence(f"middlebury/{seq.name}", str(seq),
                                str(flo) if flo.is_file() else None))
    real = root / "real"
    if real.is_dir():
        for seq in sorted(p for p in real.iterdir() if p.is_dir()):
            found = _sequence_folder(seq)
            if found is not None and found[0] != seq:
                images, gt = found
                out.append(Sequence(f"real/{seq.name}", str(images),
                                    None if gt is None else str(gt)))
    videos = root / "videos"
    if videos.is_dir():
        for clip in sorted(p for p in videos.iterdir()
                           if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES):
            out.append(Sequence(f"videos/{clip.stem}", str(clip), None))
    return out


def from_argument(arg: str) -> list[Sequence]:
    """The sequence(s) a command-line PATH or PATH=GT names."""
    gt: str | None = None
    if not Path(arg).exists() and "=" in arg:
        arg, gt = arg.rsplit("=", 1)
        if not Path(gt).exists():
            raise UsageError(f"ground truth {gt}: no such file or folder")
    path = Path(arg)
    if not path.exists():
        raise UsageError(f"{arg}: no such file or folder")
    if path.is_file():
        return [Sequence(path.stem, str(path), gt)]
    if gt is None and _is_data_root(path):
        found = discover(path)
        if not found:
            raise UsageError(f"{arg}: a data folder without any sequence")
        return found
    if gt is None and (path / "frame10.png").is_file():
        flo = path / "flow10.flo"
        return [Sequence(path.name, str(path), str(flo) if flo.is_file() else None)]
    seq = _sequence_folder(path)
    if seq is not None:
        images, truth = seq
        name = path.name if images != path else path.parent.name
        return [Sequence(name, str(images), gt if gt is not None else
                         (None if truth is None else str(truth)))]
    return [Sequence(path.name, str(path), gt)]


def _unique(seqs: Iterable[Sequence]) -> list[Sequence]:
    """The same name twice gets `#2`, `#3` (the same source twice runs once)."""
    out: list[Sequence] = []
    names: set[str] = set()
    sources: set[tuple[str, str | None]] = set()
    for s in seqs:
        if (s.source, s.gt) in sources:
            continue
        name, n = s.name, 1
        while name in names:
            n += 1
            name = f"{s.name}#{n}"
        names.add(name)
        sources.add((s.source, s.gt))
        out.append(Sequence(name, s.source, s.gt))
    return out


def pick(found: list[Sequence], given: list[Sequence], only: list[str] | None) -> list[Sequence]:
    """The data folder's sequences `--only` names (by name, last part of the name, or group),
    then every sequence given on the command line."""
    if not only:
        return _unique(found + given)
    wanted = [w for item in only for w in item.split(",") if w]

    def hit(s: Sequence, w: str) -> bool:
        return s.name == w or s.name.rsplit("/", 1)[-1] == w or s.name.startswith(w.rstrip("/") + "/")

    unknown = [w for w in wanted if not any(hit(s, w) for s in found + given)]
    if unknown:
        known = ", ".join(s.name for s in found + given) or "none"
        raise UsageError(f"--only {','.join(unknown)}: no such sequence (known: {known})")
    return _unique([s for s in found if any(hit(s, w) for w in wanted)] + given)


def add_sequence_args(ap: argparse.ArgumentParser) -> None:
    """The options that choose the real sequences (shared with bench_arrays.py)."""
    ap.add_argument("paths", nargs="*", metavar="PATH[=GT]",
                    help="more sequences: a video, an image folder, a Middlebury, CDnet or DAVIS "
                         "sequence folder, or a data folder; =GT names the ground truth")
    ap.add_argument("--data", type=Path, default=None,
                    help="the data folder (default: $NEUROFLOW_DATA, else ../shared/data beside "
                         "the repository, when there)")
    ap.add_argument("--only", action="append", default=None, metavar="NAME[,NAME...]",
                    help="run only these sequences of the data folder (name, last name part, "
                         "or group); those given as PATH always run")


def sequences(args: argparse.Namespace, use_data: bool = True) -> tuple[Path | None, list[Sequence]]:
    """The data folder used (None: none) and the sequences to run, after `--only`."""
    root = default_data_root(args.data) if use_data else None
    found = discover(root) if root is not None else []
    given = [s for arg in args.paths for s in from_argument(arg)]
    return root, pick(found, given, args.only)


def fail(prog: str, message: str) -> None:
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(2)


def fmt(v: Any, spec: str = ".3f") -> str:
    return "-" if not isinstance(v, (int, float)) or isinstance(v, bool) else format(v, spec)


def pct(v: Any) -> Any:
    return 100.0 * v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def rounded(v: Any, digits: int = 4) -> Any:
    """Floats rounded for the compact summary, through dicts and lists."""
    if isinstance(v, float):
        return round(v, digits)
    if isinstance(v, dict):
        return {k: rounded(x, digits) for k, x in v.items()}
    if isinstance(v, list):
        return [rounded(x, digits) for x in v]
    return v


SHORT_FRAMES = 3
SHORT_REPEATS = 9


def repeat_ratios(result: dict, more: list[dict]) -> None:
    """One measured frame gives one noisy time ratio: the ratios (and the cue time) of a
    short sequence become medians over repeated runs, the accuracies being the same in
    every run (the loop is deterministic)."""
    result["repeats"] = 1 + len(more)
    for name, e in result["engines"].items():
        for key in ("inference_ratio", "processing_ratio", "cue_ms"):
            runs = [e.get(key)] + [r["engines"][name].get(key) for r in more]
            known = [v for v in runs if v is not None]
            if known:
                e[key] = float(statistics.median(known))
                e[f"{key}_runs"] = known


def _peer(e: dict) -> dict:
    peer = e.get("peer")
    return peer if isinstance(peer, dict) else {}


def engine_summary(result: dict, e: dict) -> dict:
    """The key numbers of one engine on one sequence (missing keys stay None)."""
    conv, neuro = e.get("conventional") or {}, e.get("neuromorphic") or {}

    def both(key: str) -> dict:
        return {m: (conv if m == "conventional" else neuro).get(key) for m in MODES}

    out = {
        "frames": result.get("frames"),
        "frames_measured": e.get("frames_measured"),
        "frame": result.get("frame"),
        "cue_ms": e.get("cue_ms"),
        "roi_fraction": e.get("roi_fraction"),
        "recall": e.get("recall"),
        "recall_min": e.get("recall_min"),
        "recall_pixels": e.get("recall_pixels"),
        "roi_precision": e.get("roi_precision"),
        "inference_ratio": e.get("inference_ratio"),
        "processing_ratio": e.get("processing_ratio"),
        "epe_moving": both("epe_moving"),
        "epe_all": both("epe_all"),
        "fl_all": both("fl_all"),
        "f_measure": both("f_measure"),
        "pa": both("pa"),
        # The PA of a mask saying nothing moves, on the same frames and pixels as either mode.
        "pa_background": conv.get("pa_background", neuro.get("pa_background")),
        "iou": both("iou"),
    }
    if "camera_motion" in e and not isinstance(e["camera_motion"], list):
        out["camera_motion"] = e["camera_motion"]
    peer = _peer(e)
    if peer:
        out["peer"] = {k: peer.get(k) for k in PEER_KEYS if k in peer}
    return rounded(out)


COLUMNS = (  # header, width, value of (result, engine entry)
    ("frames", 7, lambda r, e: fmt(r.get("frames"), "d")),
    ("cue ms", 8, lambda r, e: fmt(e.get("cue_ms"))),
    ("ROI %", 7, lambda r, e: fmt(pct(e.get("roi_fraction")), ".1f")),
    ("recall", 7, lambda r, e: fmt(e.get("recall"))),
    ("rec px", 7, lambda r, e: fmt(e.get("recall_pixels"))),
    ("ROI prec", 9, lambda r, e: fmt(e.get("roi_precision"))),
    ("inf r", 7, lambda r, e: fmt(e.get("inference_ratio"))),
    ("proc r", 7, lambda r, e: fmt(e.get("processing_ratio"))),
    ("EPE c", 7, lambda r, e: fmt((e.get("conventional") or {}).get("epe_moving"))),
    ("EPE n", 7, lambda r, e: fmt((e.get("neuromorphic") or {}).get("epe_moving"))),
    ("F c", 7, lambda r, e: fmt((e.get("conventional") or {}).get("f_measure"))),
    ("F n", 7, lambda r, e: fmt((e.get("neuromorphic") or {}).get("f_measure"))),
    ("PA c", 7, lambda r, e: fmt((e.get("conventional") or {}).get("pa"))),
    ("PA n", 7, lambda r, e: fmt((e.get("neuromorphic") or {}).get("pa"))),
    ("PA bg", 7, lambda r, e: fmt((e.get("conventional") or {}).get(
        "pa_background", (e.get("neuromorphic") or {}).get("pa_background")))),
    ("IoU c", 7, lambda r, e: fmt((e.get("conventional") or {}).get("iou"))),
    ("IoU n", 7, lambda r, e: fmt((e.get("neuromorphic") or {}).get("iou"))),
    ("peer ROI%", 10, lambda r, e: fmt(pct(_peer(e).get("roi_fraction")), ".1f")),
    ("peer rec", 9, lambda r, e: fmt(_peer(e).get("recall"))),
    ("peer proc", 10, lambda r, e: fmt(_peer(e).get("processing_ratio"))),
)


def format_rows(results: dict[str, dict], errors: dict[str, str]) -> str:
    """One row per sequence and engine (then the sequences that failed)."""
    names = list(results) + list(errors)
    width = max([len("sequence")] + [len(n) for n in names]) + 2
    engines = [name for r in results.values() for name in r.get("engines", {})]
    ewidth = max([len("engine")] + [len(n) for n in engines]) + 2
    head = f"{'sequence':<{width}}{'engine':<{ewidth}}" + "".join(
        f"{h:>{w}}" for h, w, _ in COLUMNS)
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        for engine, e in r.get("engines", {}).items():
            lines.append(f"{name:<{width}}{engine:<{ewidth}}"
                         + "".join(f"{get(r, e):>{w}}" for _, w, get in COLUMNS))
    for name, message in errors.items():
        lines.append(f"{name:<{width}}failed: {message}")
    lines.append("c = conventional (whole frame), n = neuromorphic (ROIs); ratios neuromorphic/"
                 "conventional (median per frame); recall = the ROIs' share of the moving "
                 "pixels, mean over frames (rec px: over the sequence's pixels); EPE on moving "
                 "pixels; F = segmentation F-measure; PA bg = PA of an all-background mask; "
                 "IoU = tracking; peer = the software peer; - = not known for the sequence")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_sequence_args(ap)
    ap.add_argument("--flow", default=DEFAULT_FLOW, help=f"flow engines (default {DEFAULT_FLOW})")
    ap.add_argument("--frames", type=int, default=None, help="at most N frames per sequence "
                    "(default: all)")
    ap.add_argument("--stride", type=int, default=1, metavar="N",
                    help="every N-th frame of each sequence: a lower frame rate, so everything "
                         "moves N times as far between frames (flow truth is left out; "
                         "default 1)")
    ap.add_argument("--chip", default="sim://")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1)")
    ap.add_argument("--out", type=Path, default=None,
                    help="also write the whole JSON document (every full result) here")
    ap.add_argument("--repeat-short", type=int, default=SHORT_REPEATS, metavar="N",
                    help="a sequence of at most 3 frames (a Middlebury pair: one measured "
                         "frame) is run N times, its ratios the medians over the runs "
                         f"(default {SHORT_REPEATS})")
    args = ap.parse_args()
    prog = Path(sys.argv[0]).name
    if args.frames is not None and args.frames < 2:
        fail(prog, "--frames must be at least 2")
    if args.stride < 1:
        fail(prog, "--stride must be at least 1")
    engines = [e for e in args.flow.split(",") if e]
    if not engines:
        fail(prog, "--flow names no engine")
    try:
        root, seqs = sequences(args)
    except UsageError as e:
        fail(prog, str(e))
    if not seqs:
        where = f"in {root}" if root is not None else "(no data folder: --data DIR or NEUROFLOW_DATA)"
        fail(prog, f"no real sequence to run {where} and none given")

    results: dict[str, dict] = {}
    errors: dict[str, str] = {}
    with tqdm(seqs, desc="sequences", unit="seq", file=sys.stderr) as bar:
        for seq in bar:
            bar.set_postfix_str(seq.name)
            try:
                result = run_bench(seq.source, engines, gt=seq.gt, chip_url=args.chip,
                                   frames=args.frames, threads=args.threads, progress=True,
                                   stride=args.stride)
                if result["frames"] <= SHORT_FRAMES and args.repeat_short > 1:
                    more = [run_bench(seq.source, engines, gt=seq.gt, chip_url=args.chip,
                                      frames=args.frames, threads=args.threads,
                                      progress=False, stride=args.stride)
                            for _ in range(args.repeat_short - 1)]
                    repeat_ratios(result, more)
            except (ChipError, OSError, ValueError, cv2.error) as e:
                errors[seq.name] = str(e).splitlines()[0] if str(e) else type(e).__name__
                tqdm.write(f"{seq.name}: failed: {errors[seq.name]}", file=sys.stderr)
                continue
            result["gt"] = seq.gt
            results[seq.name] = result

    print(format_rows(results, errors), file=sys.stderr, flush=True)
    summary: dict[str, Any] = {
        "data": None if root is None else str(root),
        "chip": args.chip,
        "flow": engines,
        "frames_cap": args.frames,
        "stride": args.stride,
        "kernels": kernels(),
        "sequences": {name: {engine: engine_summary(r, e) for engine, e in r["engines"].items()}
                      for name, r in results.items()},
    }
    if errors:
        summary["errors"] = errors
    print(json.dumps(summary, indent=2))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        doc = {"summary": summary, "sequences": results}
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"whole document in {args.out}", file=sys.stderr)
    if errors:
        sys.exit(1)


if __name__ == "__main__":
    main()
