"""Latency accounting of a live run: per-stage times per frame and the end-of-run summary."""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# The stages every frame reports, in the order they happen.
STAGES: tuple[str, ...] = ("capture", "grid", "pulses", "read", "cues", "flow", "task", "draw")


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _p99(values: list[float]) -> float | None:
    return float(np.percentile(values, 99)) if values else None


class RateMeter:
    """Frames per second over the last `window` frames (what the overlay shows)."""

    def __init__(self, window: int = 30) -> None:
        self._times: collections.deque[int] = collections.deque(maxlen=window + 1)

    def tick(self, t_ns: int) -> float | None:
        self._times.append(t_ns)
        if len(self._times) < 2:
            return None
        span = (self._times[-1] - self._times[0]) / 1e9
        return (len(self._times) - 1) / span if span > 0 else None


@dataclass
class Accounting:
    """Collects what the summary needs while the loop runs; `summary()` at the end."""

    stage_ms: dict[str, list[float]] = field(
        default_factory=lambda: collections.defaultdict(list)
    )
    latency_ms: list[float] = field(default_factory=list)
    display_latency_ms: list[float] = field(default_factory=list)
    roi_fraction: list[float] = field(default_factory=list)
    link_ms: list[float] = field(default_factory=list)
    frames: int = 0
    t_first_ns: int | None = None
    t_last_ns: int | None = None

    def add(
        self,
        stages: dict[str, float],
        latency_ms: float,
        display_latency_ms: float,
        roi_fraction: float,
        t_done_ns: int,
        t_capture_ns: int,
        link_ms: float | None = None,
    ) -> None:
        self.frames += 1
        for name, ms in stages.items():
            self.stage_ms[name].append(float(ms))
        self.latency_ms.append(latency_ms)
        self.display_latency_ms.append(display_latency_ms)
        self.roi_fraction.append(roi_fraction)
        if link_ms is not None:
            self.link_ms.append(link_ms)
        if self.t_first_ns is None:
            self.t_first_ns = t_capture_ns
        self.t_last_ns = t_done_ns

    def fps(self) -> float | None:
        """Sustained rate: processed frames over the time from the first capture to the last
        result (the first frame's own latency is part of that time, so this is conservative)."""
        if self.frames < 2 or self.t_first_ns is None or self.t_last_ns is None:
            return None
        span = (self.t_last_ns - self.t_first_ns) / 1e9
        return (self.frames - 1) / span if span > 0 else None

    def summary(self, drops: int) -> dict[str, Any]:
        stages = {name: _median(self.stage_ms.get(name, [])) for name in STAGES}
        for name, values in self.stage_ms.items():
            stages.setdefault(name, _median(values))
        return {
            "frames": self.frames,
            "fps": self.fps(),
            "latency_ms_median": _median(self.latency_ms),
            "latency_ms_p99": _p99(self.latency_ms),
            "display_latency_ms_median": _median(self.display_latency_ms),
            "display_latency_ms_p99": _p99(self.display_latency_ms),
            "drops": drops,
            "roi_fraction": float(np.mean(self.roi_fraction)) if self.roi_fraction else None,
            "roi_fraction_median": _median(self.roi_fraction),
            "stage_ms_median": stages,
            "link_ms_median": _median(self.link_ms),
            "link_ms_p99": _p99(self.link_ms),
        }
