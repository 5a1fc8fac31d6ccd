"""The Middlebury `.flo` optical-flow file format (Baker et al., IJCV 2011).

Layout: float32 tag 202021.25, int32 width, int32 height, then height*width (u, v) float32
pairs in row order, little endian. Components with |value| > 1e9 mark unknown flow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError

TAG = 202021.25
UNKNOWN = 1e9


def read_flo(path: str | Path) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Read a `.flo` file: the H x W x 2 flow (unknown set to 0) and the mask of known pixels."""
    raw = Path(path).read_bytes()
    if len(raw) < 12 or np.frombuffer(raw[:4], "<f4")[0] != np.float32(TAG):
        raise ConfigError(f"{path} is not a Middlebury .flo file (bad tag)")
    w, h = (int(v) for v in np.frombuffer(raw[4:12], "<i4"))
    if w <= 0 or h <= 0 or len(raw) != 12 + 8 * w * h:
        raise ConfigError(f"{path}: header says {w}x{h} but the file holds {len(raw) - 12} bytes")
    flow = np.frombuffer(raw[12:], "<f4").reshape(h, w, 2).astype(np.float32)
    valid = np.all(np.abs(flow) <= UNKNOWN, axis=2) & np.all(np.isfinite(flow), axis=2)
    flow[~valid] = 0.0
    return flow, valid


def write_flo(path: str | Path, flow: NDArray[np.floating]) -> None:
    """Write an H x W x 2 flow field as a `.flo` file."""
    h, w = flow.shape[:2]
    with open(path, "wb") as f:
        f.write(np.float32(TAG).astype("<f4").tobytes())
        f.write(np.array([w, h], "<i4").tobytes())
        f.write(np.ascontiguousarray(flow, dtype="<f4").tobytes())
