"""Ground truth on disk for a video or an image folder (`open_source(spec, gt=...)`).

Kinds, told apart by what the path holds:
- a Middlebury `.flo` file: the flow of the first frame;
- a folder of `.flo` files (Sintel style), paired with the frames as masks are;
- KITTI flow (`flow_occ/`, `flow_noc/`): 16-bit RGB PNGs, u = (R - 2^15)/64,
  v = (G - 2^15)/64, known where B > 0;
- a CDnet `groundtruth/` folder (the files are `gt*.png`, or the folder is `groundtruth`, and
  the labels are CDnet's; or any folder whose labels are CDnet's and include 50, 85 or 170):
  255 moving; 0 static and 50 (hard shadow) static; 85 (outside the region of interest) and
  170 (unknown: motion boundaries) left out of every score (`GroundTruth.mask_valid`);
- a DAVIS `Annotations/` folder (or any folder of palette PNGs that are not CDnet's): 0/255
  PNGs or palette PNGs, any nonzero index is object;
- any other folder of PNG masks: nonzero = moving.

Flow follows the Middlebury convention (`frames.py`): the flow file of frame t is its flow to
frame t+1 (KITTI's `000000_10.png` belongs to frame `000000_10.png`).

Pairing with the frames of a folder: by file stem where any stem matches (`00012.jpg` with
`00012.png`); else by the trailing number when every name on both sides ends in one and some
agree (CDnet `in000680.jpg` with `gt000680.png`); else in sorted order. Paired by stem or
number, a frame without its file has no ground truth. A video's frames take the files in
sorted order.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.frames import Box, GroundTruth
from neuroflow_hil.vision.middlebury import read_flo

KINDS = ("flo", "kitti", "cdnet", "davis", "mask")
#: CDnet 2012/2014 labels: static, hard shadow, outside the ROI, unknown, moving.
CDNET_LABELS = (0, 50, 85, 170, 255)
CDNET_MOVING = 255
CDNET_EXCLUDED = (85, 170)
#: Labels only CDnet uses: a folder holding them (and nothing but CDnet's) is CDnet.
CDNET_ONLY = (50, 85, 170)
KITTI_FOLDERS = ("flow_occ", "flow_noc")
#: Connected moving regions smaller than this are no object box (label speckle).
MIN_BOX_AREA_PX = 20

Shape = tuple[int, ...]


@dataclass(frozen=True)
class PngHeader:
    bit_depth: int
    color_type: int  # 0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA
    palette0: tuple[int, int, int] | None  # colour of palette index 0 (palette PNGs)


def png_header(path: Path) -> PngHeader:
    """Bit depth, colour type and palette entry 0, from the PNG's own chunks (OpenCV expands
    palettes and 16-bit files on reading, so this is where those are told apart)."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"cannot read ground-truth file {path}: {e.strerror}") from None
    if raw[:8] != b"\x89PNG\r\n\x1a\n" or raw[12:16] != b"IHDR":
        raise ConfigError(f"ground-truth file {path} is not a PNG")
    depth, ctype = raw[24], raw[25]
    palette0 = None
    pos = 8
    while ctype == 3 and pos + 8 <= len(raw):
        length, kind = struct.unpack(">I4s", raw[pos:pos + 8])
        if kind == b"PLTE" and length >= 3:
            palette0 = (raw[pos + 8], raw[pos + 9], raw[pos + 10])
            break
        if kind == b"IDAT":
            break
        pos += 12 + length
    return PngHeader(depth, ctype, palette0)


def _imread(path: Path, flags: int) -> NDArray:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise ConfigError(f"cannot read ground-truth file {path}")
    return img


def _check_size(path: Path, got: Shape, shape: Shape) -> None:
    if tuple(got[:2]) != tuple(shape[:2]):
        raise ConfigError(f"ground-truth file {path} is {got[1]}x{got[0]}, "
                          f"the frame is {shape[1]}x{shape[0]}")


def read_object_mask(path: Path, shape: Shape) -> NDArray[np.bool_]:
    """A plain or DAVIS mask: nonzero (any colour channel; a palette index other than 0) is
    object."""
    head = png_header(path) if path.suffix.lower() == ".png" else None
    if head is not None and head.color_type == 3:
        # OpenCV gives the palette's colours, not the indices: index 0 is the pixels of its
        # colour (DAVIS's palette gives no other index the colour of index 0, black).
        img = _imread(path, cv2.IMREAD_COLOR)
        _check_size(path, img.shape, shape)
        r, g, b = head.palette0 or (0, 0, 0)
        return np.any(img != np.array([b, g, r], np.uint8), axis=2)
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    _check_size(path, img.shape, shape)
    if img.ndim == 3:
        return np.any(img[..., :3] != 0, axis=2)  # an alpha channel says nothing of motion
    return img != 0


def read_cdnet_labels(path: Path, shape: Shape | None = None) -> NDArray[np.uint8]:
    """The label image of a CDnet ground-truth file (grey, equal RGB, or a palette of grey
    entries, as CDnet's own files are: the label is the entry's value, not its index)."""
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if shape is not None:
        _check_size(path, img.shape, shape)
    if img.dtype != np.uint8:
        raise ConfigError(f"CDnet label image {path} is not 8-bit")
    if img.ndim == 3:
        if not (np.array_equal(img[..., 0], img[..., 1])
                and np.array_equal(img[..., 0], img[..., 2])):
            raise ConfigError(f"CDnet label image {path} is in colour; its labels are grey")
        img = img[..., 0]
    return img


def cdnet_truth(labels: NDArray[np.uint8], path: Path) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """CDnet's rules: the moving mask (255) and the evaluated pixels (all but 85 and 170);
    0 and 50 (shadow) are static."""
    foreign = ~np.isin(labels, CDNET_LABELS)
    if foreign.any():
        odd = sorted({int(v) for v in labels[foreign][:1000]})[:5]
        raise ConfigError(f"CDnet label image {path} holds labels {odd} "
                          f"(CDnet's are {', '.join(map(str, CDNET_LABELS))})")
    return labels == CDNET_MOVING, ~np.isin(labels, CDNET_EXCLUDED)


def read_kitti_flow(path: Path, shape: Shape | None = None) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """A KITTI flow PNG: the H x W x 2 flow (0 where unknown) and where it is known."""
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint16 or img.ndim != 3 or img.shape[2] != 3:
        raise ConfigError(f"KITTI flow file {path} is not a 16-bit RGB PNG")
    if shape is not None:
        _check_size(path, img.shape, shape)
    # OpenCV orders the channels B, G, R.
    valid = img[..., 0] > 0
    flow = (np.dstack((img[..., 2], img[..., 1])).astype(np.float32) - 2.0 ** 15) / 64.0
    flow[~valid] = 0.0
    return flow, valid


def read_flo_truth(path: Path, shape: Shape) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    flow, valid = read_flo(path)
    _check_size(path, flow.shape, shape)
    return flow, valid


def mask_boxes(mask: NDArray[np.bool_]) -> list[Box]:
    """Boxes (x, y, w, h) of the mask's 8-connected regions of at least `MIN_BOX_AREA_PX`."""
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return [(int(stats[k, 0]), int(stats[k, 1]), int(stats[k, 2]), int(stats[k, 3]))
            for k in range(1, n) if stats[k, 4] >= MIN_BOX_AREA_PX]


def _trailing_number(path: Path) -> int | None:
    m = re.search(r"(\d+)$", path.stem)
    return int(m.group(1)) if m else None


def pair_files(frames: Sequence[Path] | None, truth: Sequence[Path]) -> list[Path | None]:
    """The ground-truth file of each frame (see the module docstring); a video (`frames`
    None) takes them in sorted order."""
    ordered = sorted(truth)
    if frames is None:
        return list(ordered)
    by_stem = {p.stem: p for p in ordered}
    if any(f.stem in by_stem for f in frames):
        return [by_stem.get(f.stem) for f in frames]
    f_nums = _numbers(frames)
    t_nums = _numbers(ordered)
    if f_nums is not None and t_nums is not None:
        by_num = dict(zip(t_nums, ordered, strict=True))
        if any(n in by_num for n in f_nums):
            return [by_num.get(n) for n in f_nums]
    return [ordered[i] if i < len(ordered) else None for i in range(len(frames))]


def _numbers(paths: Sequence[Path]) -> list[int] | None:
    """The trailing number of each name, if every name has one and no two share it."""
    nums = [_trailing_number(p) for p in paths]
    known = [n for n in nums if n is not None]
    return known if len(known) == len(nums) and len(set(known)) == len(known) else None


def _sample(files: Sequence[Path]) -> list[Path]:
    return sorted({files[0], files[len(files) // 2], files[-1]})


def _is_cdnet(folder: Path, pngs: Sequence[Path]) -> bool:
    """CDnet by its names (`gt*.png`, a `groundtruth` folder) with labels that fit, or by
    labels only CDnet uses; a few files are looked at, every file is checked when read."""
    named = folder.name.lower() == "groundtruth" or all(p.name.lower().startswith("gt")
                                                        for p in pngs)
    seen: set[int] = set()
    for p in _sample(pngs):
        if png_header(p).bit_depth != 8:
            return False
        # CDnet's own files are palette PNGs of grey entries: OpenCV gives the entries' values
        img = _imread(p, cv2.IMREAD_UNCHANGED)
        seen |= {int(v) for v in np.unique(img)}
    fits = seen <= set(CDNET_LABELS)
    return fits and (named or bool(seen & set(CDNET_ONLY)))


def _png_kind(folder: Path, pngs: Sequence[Path]) -> str:
    head = png_header(pngs[0])
    if head.bit_depth == 16 and head.color_type == 2:
        return "kitti"
    if folder.name.lower() in KITTI_FOLDERS:
        raise ConfigError(f"KITTI flow file {pngs[0]} is not a 16-bit RGB PNG")
    if "annotations" in (part.lower() for part in folder.parts):
        return "davis"
    if _is_cdnet(folder, pngs):
        return "cdnet"
    return "davis" if head.color_type == 3 else "mask"


@dataclass(frozen=True)
class TruthSet:
    """Ground-truth files of one kind (`KINDS`), one (or None) per frame index."""

    kind: str
    source: Path
    files: tuple[Path | None, ...]

    @property
    def gives_flow(self) -> bool:
        return self.kind in ("flo", "kitti")

    def file(self, i: int) -> Path | None:
        return self.files[i] if 0 <= i < len(self.files) else None

    def fill(self, gt: GroundTruth, i: int, shape: Shape) -> bool:
        """Put frame `i`'s ground truth into `gt`; False when frame `i` has none."""
        path = self.file(i)
        if path is None:
            return False
        if self.kind == "flo":
            gt.flow, gt.flow_valid = read_flo_truth(path, shape)
        elif self.kind == "kitti":
            gt.flow, gt.flow_valid = read_kitti_flow(path, shape)
        elif self.kind == "cdnet":
            gt.mask, gt.mask_valid = cdnet_truth(read_cdnet_labels(path, shape), path)
            gt.boxes = mask_boxes(gt.mask)
        else:
            gt.mask = read_object_mask(path, shape)
            gt.boxes = mask_boxes(gt.mask)
        return True


def open_truth(spec: str | Path, frames: Sequence[Path] | None) -> TruthSet:
    """The ground truth at `spec` for `frames` (a folder's images, or None for a video)."""
    g = Path(spec).expanduser()
    if g.is_file():
        if g.suffix.lower() != ".flo":
            raise ConfigError(f"ground truth must be a .flo file or a folder (PNG masks, CDnet "
                              f"groundtruth/, DAVIS Annotations/, KITTI flow_occ/): {g}")
        return TruthSet("flo", g, (g,))  # Middlebury: the flow of the first frame
    if not g.is_dir():
        raise ConfigError(f"ground truth not found: {g}")
    pngs = sorted(p for p in g.iterdir() if p.suffix.lower() == ".png" and p.is_file())
    if pngs:
        kind = _png_kind(g, pngs)
        return TruthSet(kind, g, tuple(pair_files(frames, pngs)))
    flos = sorted(p for p in g.iterdir() if p.suffix.lower() == ".flo" and p.is_file())
    if flos:
        return TruthSet("flo", g, tuple(pair_files(frames, flos)))
    raise ConfigError(f"no PNG masks, KITTI flow PNGs or .flo files in ground-truth folder {g}")


def roi_truth(prev: GroundTruth | None,
              cur: GroundTruth | None) -> tuple[NDArray[np.bool_], NDArray[np.bool_] | None] | None:
    """What the ROIs of the pair (t-1, t) must hold: the moving pixels of frame t-1 (its mask,
    else its pixels moving >= 0.5 px) and of frame t where known, with the pixels evaluated:
    known static in both frames, or known moving in either. None without ground truth on t-1."""
    first = _motion(prev)
    if first is None:
        return None
    second = _motion(cur)
    if second is None:
        return first
    moving = first[0] | second[0]
    if first[1] is None and second[1] is None:
        return moving, None
    both = _all(first[1], moving.shape) & _all(second[1], moving.shape)
    return moving, both | moving


def _motion(gt: GroundTruth | None) -> tuple[NDArray[np.bool_], NDArray[np.bool_] | None] | None:
    if gt is None:
        return None
    if gt.mask is not None:
        valid = gt.mask_valid
        return (gt.mask if valid is None else gt.mask & valid), valid
    moving = gt.moving_flow_mask()  # already only where the flow is known
    return None if moving is None else (moving, gt.flow_valid)


def _all(valid: NDArray[np.bool_] | None, shape: Shape) -> NDArray[np.bool_]:
    return np.ones(shape[:2], bool) if valid is None else valid
