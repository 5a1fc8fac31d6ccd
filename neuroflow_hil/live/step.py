"""What the live loop needs from one pipeline step, whatever pipeline produced it."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

# (x, y, w, h) in pixels
Rect = tuple[int, int, int, int]


@dataclass
class StepView:
    """The parts of a step result the overlay, the log and the accounting use."""

    rois: Sequence[Rect]
    roi_fraction: float
    timings_ms: dict[str, float]  # grid, pulses, read, cues, flow, task (any subset)
    array_state: NDArray[np.generic] | None = None  # rows x cols temporal image (uint8)
    flow: NDArray[np.float32] | None = None  # H x W x 2, zero outside the ROIs
    mask: NDArray[np.bool_] | None = None
    boxes: Sequence[Rect] = ()
    extra: dict[str, Any] = field(default_factory=dict)  # task scores etc., logged as is


Step = Callable[[Any], StepView]
