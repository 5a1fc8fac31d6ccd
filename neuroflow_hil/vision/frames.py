"""What every frame source yields: a grey image, an optional colour image and ground truth.

Ground-truth flow follows the Middlebury convention: the flow attached to frame t is the forward
flow from frame t to frame t+1, on frame t's pixel grid (`flow10.flo` belongs to `frame10.png`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: A box as (x, y, w, h) in pixels.
Box = tuple[int, int, int, int]


@dataclass
class GroundTruth:
    """What is known about a frame: any field may be missing (None / empty)."""

    flow: NDArray[np.float32] | None = None  # H x W x 2 forward flow to the next frame (px)
    flow_valid: NDArray[np.bool_] | None = None  # where `flow` is known
    mask: NDArray[np.bool_] | None = None  # moving-object pixels in this frame
    # Where `mask` is evaluated (None: everywhere). CDnet leaves its "outside the region of
    # interest" and "unknown" (motion boundary) labels out of every score.
    mask_valid: NDArray[np.bool_] | None = None
    boxes: list[Box] = field(default_factory=list)  # moving-object boxes in this frame

    def moving_flow_mask(self, min_px: float = 0.5) -> NDArray[np.bool_] | None:
        """Pixels whose true motion is at least `min_px` (where the EPE "on moving pixels" counts)."""
        if self.flow is None:
            return None
        mag = np.hypot(self.flow[..., 0], self.flow[..., 1])
        moving = mag >= min_px
        if self.flow_valid is not None:
            moving &= self.flow_valid
        return moving


@dataclass
class Frame:
    """One frame from a source. `image` is always grey uint8 (H x W); `color` is BGR if known."""

    index: int
    image: NDArray[np.uint8]
    color: NDArray[np.uint8] | None = None
    gt: GroundTruth | None = None
    time_s: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape[0], self.image.shape[1]
