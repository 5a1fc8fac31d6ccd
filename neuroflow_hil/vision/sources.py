"""Frame sources behind one interface: `open_source(spec)` returns an iterable `FrameSource`.

Specs:
- `synthetic:KIND[?seed=N&frames=N&noise=S&drift=G&sway=P&objects=0..3]` with KIND one of
  vehicle, uav, pingpong, grasp (ground truth: flow, masks, boxes);
- `camera:N[?width=W&height=H&fps=F&buffer=B]` (OpenCV VideoCapture device N, requested
  mode, driver buffer of B frames, default 1);
- a video file (anything OpenCV reads);
- a folder of images, taken in sorted name order. A Middlebury-style folder (`frame10.png`,
  `frame11.png`, `flow10.flo`) gets its `.flo` ground truth attached to the matching frame.

`gt` adds ground truth to a video or folder source (`groundtruth.py`): a Middlebury `.flo`
file (the first frame's flow), a folder of PNG masks (nonzero = moving), a CDnet
`groundtruth/` folder (255 moving, 0 and 50 static, 85 and 170 not evaluated), a DAVIS
`Annotations/` folder, a KITTI `flow_occ/`/`flow_noc/` folder of 16-bit flow PNGs or a folder
of `.flo` files; a folder's files pair with the frames by stem, else by trailing number, else
in sorted order (a video's always in sorted order).

    with open_source("synthetic:vehicle?frames=30") as src:
        for frame in src:          # Frame: .image (grey uint8), .color, .gt, .index
            ...
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import parse_qs

import cv2
import numpy as np

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.frames import Frame, GroundTruth
from neuroflow_hil.vision.groundtruth import TruthSet, open_truth, read_flo_truth
from neuroflow_hil.vision.synthetic import KINDS, Nuisance, SyntheticScene

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


class FrameSource:
    """Iterate `Frame`s. `len()` is the frame count when known (None-like 0 for cameras)."""

    name: str = ""
    fps: float = 30.0

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __len__(self) -> int:
        return 0

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release whatever the source holds (a capture device, a file)."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _grey(img: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    if img.ndim == 2:
        return img, None
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), img


class SyntheticSource(FrameSource):
    def __init__(self, scene: SyntheticScene, name: str) -> None:
        self.scene = scene
        self.name = name

    def __iter__(self) -> Iterator[Frame]:
        return self.scene.frames()

    def __len__(self) -> int:
        return self.scene.n_frames


class VideoSource(FrameSource):
    """A video file or a camera through OpenCV's VideoCapture."""

    def __init__(self, target: str | int, name: str, max_frames: int | None = None,
                 settings: dict[int, float] | None = None,
                 truth: TruthSet | None = None) -> None:
        self.name = name
        self._gt_files = truth  # ground-truth files in frame order
        self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            what = f"camera {target}" if isinstance(target, int) else f"video {target}"
            raise ConfigError(f"cannot open {what}")
        for prop, value in (settings or {}).items():
            self._cap.set(prop, value)  # a camera may pick the nearest mode it supports
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 30.0
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self._count = max(count, 0) if isinstance(target, str) else 0
        if max_frames is not None:
            self._count = min(self._count, max_frames) if self._count else max_frames
        self._max = max_frames

    def __iter__(self) -> Iterator[Frame]:
        n = 0
        while self._max is None or n < self._max:
            ok, img = self._cap.read()
            if not ok:
                return
            grey, color = _grey(img)
            gt = GroundTruth()
            known = self._gt_files is not None and self._gt_files.fill(gt, n, grey.shape)
            yield Frame(index=n, image=grey, color=color, gt=gt if known else None,
                        time_s=n / self.fps)
            n += 1

    def __len__(self) -> int:
        return self._count

    def close(self) -> None:
        self._cap.release()


def _number(path: Path) -> str | None:
    m = re.search(r"(\d+)$", path.stem)
    return m.group(1) if m else None


class FolderSource(FrameSource):
    """Images of a folder in sorted order, with its Middlebury `.flo` files and the ground
    truth `gt` names (`groundtruth.open_truth`)."""

    def __init__(self, folder: Path, gt: str | None = None, max_frames: int | None = None):
        self.name = str(folder)
        self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        self.files = [p for p in self.files if not p.stem.lower().startswith("flow")]
        if not self.files:
            raise ConfigError(f"no images in folder {folder}")
        if max_frames is not None:
            self.files = self.files[:max_frames]
        self._flo: dict[int, Path] = {}
        for i, f in enumerate(self.files):  # Middlebury: flowNN.flo belongs to frameNN.png
            num = _number(f)
            cand = folder / f"flow{num}.flo" if num is not None else None
            if cand is not None and cand.is_file():
                self._flo[i] = cand
        self._gt_files = open_truth(gt, self.files) if gt else None
        if self._gt_files is not None and self._gt_files.gives_flow:
            self._flo = {}  # flow truth named with `gt` replaces the folder's own `.flo`

    def __iter__(self) -> Iterator[Frame]:
        for i, f in enumerate(self.files):
            img = cv2.imread(str(f), cv2.IMREAD_COLOR)
            if img is None:
                raise ConfigError(f"cannot read image {f}")
            grey, color = _grey(img)
            yield Frame(index=i, image=grey, color=color, gt=self._truth(i, grey.shape),
                        time_s=i / self.fps)

    def _truth(self, i: int, shape: tuple[int, ...]) -> GroundTruth | None:
        gt = GroundTruth()
        known = False
        if i in self._flo:
            gt.flow, gt.flow_valid = read_flo_truth(self._flo[i], shape)
            known = True
        if self._gt_files is not None:
            known = self._gt_files.fill(gt, i, shape) or known
        return gt if known else None

    def __len__(self) -> int:
        return len(self.files)


_SYNTH_OPTS = {"seed": int, "frames": int, "noise": float, "drift": float, "sway": float,
               "objects": int}


def _synthetic(spec: str, max_frames: int | None) -> SyntheticSource:
    body = spec.split(":", 1)[1]
    kind, _, query = body.partition("?")
    if kind not in KINDS:
        raise ConfigError(f"unknown synthetic scene {kind!r}; known: {', '.join(KINDS)}")
    opts: dict[str, float] = {}
    for key, vals in parse_qs(query, keep_blank_values=True).items():
        if key not in _SYNTH_OPTS:
            raise ConfigError(f"unknown option {key!r} in {spec!r}; allowed: "
                              + ", ".join(sorted(_SYNTH_OPTS)))
        try:
            opts[key] = _SYNTH_OPTS[key](vals[-1])
        except ValueError:
            raise ConfigError(f"option {key!r} in {spec!r} must be a number") from None
    base = Nuisance()
    nuisance = Nuisance(
        noise_sigma=float(opts.get("noise", base.noise_sigma)),
        gain_drift=float(opts.get("drift", base.gain_drift)),
        offset_drift=base.offset_drift if "drift" not in opts else 0.0,
        sway_px=float(opts.get("sway", base.sway_px)),
    )
    n = int(opts.get("frames", max_frames or 60))
    if max_frames is not None:
        n = min(n, max_frames)
    scene = SyntheticScene(kind, seed=int(opts.get("seed", 0)), n_frames=n, nuisance=nuisance,
                           objects=int(opts.get("objects", 1)))
    return SyntheticSource(scene, spec)


_CAMERA_OPTS = {"width": cv2.CAP_PROP_FRAME_WIDTH, "height": cv2.CAP_PROP_FRAME_HEIGHT,
                "fps": cv2.CAP_PROP_FPS, "buffer": cv2.CAP_PROP_BUFFERSIZE}


def _camera_settings(spec: str, query: str) -> dict[int, float]:
    """`camera:N?width=W&height=H&fps=F&buffer=B` -> VideoCapture properties to request.

    The driver's frame buffer defaults to one frame: every frame queued in the driver is a
    frame of latency before the loop even sees it."""
    out: dict[int, float] = {cv2.CAP_PROP_BUFFERSIZE: 1.0}
    for key, vals in parse_qs(query, keep_blank_values=True).items():
        if key not in _CAMERA_OPTS:
            raise ConfigError(f"unknown option {key!r} in {spec!r}; allowed: "
                              + ", ".join(sorted(_CAMERA_OPTS)))
        try:
            value = float(vals[-1])
        except ValueError:
            raise ConfigError(f"option {key!r} in {spec!r} must be a number") from None
        if value <= 0:
            raise ConfigError(f"option {key!r} in {spec!r} must be positive")
        out[_CAMERA_OPTS[key]] = value
    return out


def open_source(spec: str, gt: str | None = None, max_frames: int | None = None) -> FrameSource:
    """Open a frame source by spec (see the module docstring). Errors are `ConfigError`s."""
    if max_frames is not None and max_frames < 1:
        raise ConfigError("the number of frames must be at least 1")
    if spec.startswith("synthetic:"):
        if gt:
            raise ConfigError("synthetic scenes bring their own ground truth; drop --gt")
        return _synthetic(spec, max_frames)
    if spec.startswith("camera:"):
        num, _, query = spec.split(":", 1)[1].partition("?")
        if not num.isdigit():
            raise ConfigError(f"camera spec must be camera:N with a device number, got {spec!r}")
        return VideoSource(int(num), spec, max_frames, _camera_settings(spec, query))
    path = Path(spec).expanduser()
    if path.is_dir():
        return FolderSource(path, gt, max_frames)
    if path.is_file():
        truth = open_truth(gt, None) if gt else None  # a video's frames have no names
        return VideoSource(str(path), spec, max_frames, truth=truth)
    raise ConfigError(f"frame source not found: {spec!r} (a video, an image folder, camera:N "
                      f"or synthetic:{'|'.join(KINDS)})")
