"""Full-frame outputs of the neuromorphic mode that cost in proportion to the ROIs.

A flow field or mask that is zero outside the ROIs would otherwise be allocated and zeroed
whole every frame (an 800 x 800 x 2 float32 field is 5 MB). `ZeroPool` keeps a few of them: one
is handed out again only once nothing outside the pool references it (no result, view or slice
of it is alive), and then only the rectangles it carried last time that the new ROIs do not
cover are zeroed. Whoever keeps an output keeps it intact; the pool then allocates a new one.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import DTypeLike, NDArray

from neuroflow_hil.vision.cues import Roi


def minus(a: Roi, b: Roi) -> list[Roi]:
    """The parts of rectangle `a` outside rectangle `b` (at most four rectangles)."""
    if not a.overlaps(b):
        return [a]
    out = []
    if a.y0 < b.y0:
        out.append(Roi(a.x0, a.y0, a.x1, b.y0))
    if b.y1 < a.y1:
        out.append(Roi(a.x0, b.y1, a.x1, a.y1))
    y0, y1 = max(a.y0, b.y0), min(a.y1, b.y1)
    if a.x0 < b.x0:
        out.append(Roi(a.x0, y0, b.x0, y1))
    if b.x1 < a.x1:
        out.append(Roi(b.x1, y0, a.x1, y1))
    return out


class ZeroPool:
    """Zero H x W (x channels) arrays of one dtype for data that lives only inside ROIs."""

    def __init__(self, dtype: DTypeLike, channels: int | None = None, size: int = 8) -> None:
        self.dtype = np.dtype(dtype)
        self.tail = () if channels is None else (channels,)
        self.size = size
        self._arrays: list[NDArray] = []
        self._written: list[list[Roi]] = []
        self._free_refs: int | None = None  # the reference count of an array only we hold

    def _refs(self, i: int) -> int:
        return sys.getrefcount(self._arrays[i])

    def take(self, shape: tuple[int, int], rois: list[Roi]) -> NDArray:
        """An array that is zero outside `rois` (inside them it is to be overwritten)."""
        full = (*shape, *self.tail)
        for i in range(len(self._arrays)):
            if self._arrays[i].shape == full and self._refs(i) == self._free_refs:
                out = self._arrays[i]
                stale = self._written[i]
                for new in rois:
                    stale = [part for old in stale for part in minus(old, new)]
                for r in stale:
                    out[r.y0 : r.y1, r.x0 : r.x1] = 0
                self._written[i] = list(rois)
                return out
        if len(self._arrays) >= self.size:
            return np.zeros(full, self.dtype)
        self._arrays.append(np.zeros(full, self.dtype))
        self._written.append(list(rois))
        if self._free_refs is None:
            self._free_refs = self._refs(len(self._arrays) - 1)
        return self._arrays[-1]

    def __len__(self) -> int:
        return len(self._arrays)

    def holds(self, a: NDArray) -> bool:
        """Whether `a` is (a view of) one of the pool's arrays."""
        return any(np.shares_memory(a, b) for b in self._arrays)
