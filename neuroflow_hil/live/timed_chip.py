"""A `Chip` proxy that times the frame step the pipeline makes through it.

For the simulator the combined pulse-and-read is split into its two calls, which shows the
pulse and the read as separate stages for the cost of a second limit check and kernel call
(tens of microseconds on a 4 x 4 array). A hardware backend keeps its single round
trip (splitting would double the link latency); its time is reported as `chip` and, because it
is dominated by the transport, also as the link latency.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.chip import Chip, ChipInfo

# Backends without a transport: the split into pulse and read is free there.
LINKLESS_SCHEMES = frozenset({"sim"})


class TimedChip(Chip):
    """Forwards every call to `inner` (limits are checked by both); the owner closes `inner`."""

    def __init__(self, inner: Chip) -> None:
        super().__init__(inner.url, inner.board)
        # A board backend may narrow its limits to what the firmware reports at open.
        self.limits = inner.limits
        self.inner = inner
        self.scheme = inner.scheme
        self.shape = inner.shape
        self.split = inner.scheme in LINKLESS_SCHEMES
        self.last_ms: dict[str, float] = {}

    @classmethod
    def from_url(cls, url: str) -> Chip:
        raise NotImplementedError("wrap an open chip instead")

    def take_timings(self) -> dict[str, float]:
        """The chip-call times since the last call of this method."""
        out, self.last_ms = self.last_ms, {}
        return out

    def _add(self, key: str, t0: int) -> None:
        self.last_ms[key] = self.last_ms.get(key, 0.0) + (time.perf_counter_ns() - t0) / 1e6

    def _info(self) -> ChipInfo:
        return self.inner.info

    def _apply_pulses(self, amps: NDArray[np.float64], widths: NDArray[np.float64]) -> None:
        t0 = time.perf_counter_ns()
        self.inner.apply_pulses(amps, widths)
        self._add("pulses", t0)

    def _read_currents(self, vds_v: float, vgs_v: float) -> NDArray[np.float64]:
        t0 = time.perf_counter_ns()
        out = self.inner.read_currents(vds_v, vgs_v)
        self._add("read", t0)
        return out

    def _pulse_and_read(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> NDArray[np.float64]:
        if self.split:
            self._apply_pulses(amps, widths)
            return self._read_currents(vds_v, vgs_v)
        t0 = time.perf_counter_ns()
        out = self.inner.pulse_and_read(amps, widths, vds_v, vgs_v)
        self._add("chip", t0)
        return out

    def _sweep_transfer(
        self, cell: tuple[int, int], vgs: NDArray[np.float64], vds_v: float, dwell_s: float
    ) -> NDArray[np.float64]:
        return self.inner.sweep_transfer(cell, vgs, vds_v, dwell_s)

    def _wait(self, seconds: float) -> None:
        self.inner.wait(seconds)

    def _safe(self) -> None:
        if not self.inner.closed:
            self.inner.safe()

    def _close(self) -> None:
        """The wrapped chip belongs to whoever opened it."""
