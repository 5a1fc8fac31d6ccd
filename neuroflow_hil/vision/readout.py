"""The chip step: apply Eq. 3's pulses through any `Chip`, read I_ds, decode Eq. 4, threshold.

The threshold on the temporal image is not hard-coded: `calibrate()` measures, per cell, what
the chip reads after the weakest "strong change" pulse the encoder can emit (from the depressed
state) and after the weakest "mild change" pulse (from the potentiated state, i.e. the worst
case of forgetting), and puts the threshold halfway between them. A recalibrated or different
chip therefore keeps working without touching any current value here. Eq. 4 rises
monotonically with the current, so per frame the threshold is applied to the currents directly
(its inverse is computed once) and the 8-bit image is decoded only when someone asks for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.vision.decoder import current_for_level, decode, decode_float
from neuroflow_hil.vision.encoder import Encoder

#: Pulses used to put every cell in a known state before measuring (V, s, count).
FULL_PULSE_V = 15.0
FULL_PULSE_S = 1e-3
FULL_PULSE_COUNT = 3
#: Minimum separation (Eq. 4 levels) between "changed" and "forgotten" for a usable setup.
MIN_MARGIN = 8.0


@dataclass
class ChipCalibration:
    """Per-cell Eq. 4 levels measured on the chip, and the threshold derived from them."""

    rest: NDArray[np.float64]  # after a full depress
    weak_strong: NDArray[np.float64]  # after the weakest strong-change pulse from rest
    weak_forget: NDArray[np.float64]  # after the weakest mild-change pulse from potentiated
    threshold: NDArray[np.float64]

    @property
    def margin(self) -> float:
        return float(np.min(self.weak_strong - np.maximum(self.rest, self.weak_forget)))


@dataclass
class ChipStep:
    currents: NDArray[np.float64]  # A
    active: NDArray[np.bool_]  # cells above the calibrated threshold

    @cached_property
    def temporal(self) -> NDArray[np.uint8]:
        """Eq. 4 of the currents (decoded when asked: the threshold works on currents)."""
        return decode(self.currents)


class TemporalArray:
    """The synapse array as the pipeline sees it: pulses in, a thresholded temporal image out."""

    def __init__(self, chip: Chip, encoder: Encoder, vds_v: float = 1.0) -> None:
        if chip.shape != encoder.grid.grid_shape:
            raise ConfigError(f"the chip is {chip.shape[0]}x{chip.shape[1]} but the encoder "
                              f"grid is {encoder.grid.grid_shape[0]}x{encoder.grid.grid_shape[1]}")
        self.chip = chip
        self.encoder = encoder
        self.vds_v = vds_v
        # A numpy scalar: `Chip` asks np.ndim of the width every frame, which for a Python
        # float goes through an exception and an array conversion (measured 38 -> 19 us
        # right after a flow call).
        self.width_s = np.float64(encoder.params.width_s)
        self.calibration: ChipCalibration | None = None

    def _full(self, sign: float) -> NDArray[np.float64]:
        amps = np.full(self.chip.shape, sign * min(FULL_PULSE_V, self.chip.limits.vgs_max_abs_v))
        for _ in range(FULL_PULSE_COUNT):
            cur = self.chip.pulse_and_read(amps, FULL_PULSE_S, vds_v=self.vds_v)
        return decode_float(cur)

    def calibrate(self) -> ChipCalibration:
        """Measure the chip's response to the encoder's weakest pulses; leave it depressed."""
        p = self.encoder.params
        shape = self.chip.shape
        at_threshold = np.full(shape, p.vth * (1 + 1e-9))
        strong = self.encoder.pulses_for(at_threshold)
        mild = self.encoder.pulses_for(np.full(shape, p.vth))
        if not (np.all(strong < 0) and np.all(mild > 0)):
            raise ConfigError("encoder parameters must map strong change to negative pulses and "
                              "mild change to positive ones (check plus1/bia1/plus2/bia2/vth)")
        rest = self._full(+1.0)
        weak_strong = decode_float(self.chip.pulse_and_read(strong, self.width_s, self.vds_v))
        self._full(-1.0)
        weak_forget = decode_float(self.chip.pulse_and_read(mild, self.width_s, self.vds_v))
        self._full(+1.0)
        low = np.maximum(rest, weak_forget)
        cal = ChipCalibration(rest, weak_strong, weak_forget, 0.5 * (low + weak_strong))
        if cal.margin < MIN_MARGIN:
            raise ConfigError(
                f"with these encoder settings the chip does not separate changed from quiet "
                f"cells (margin {cal.margin:.1f} Eq. 4 levels < {MIN_MARGIN:g}); use longer "
                f"pulses or larger amplitudes"
            )
        self.calibration = cal
        # Eq. 4 rises monotonically with the current, so the threshold on the decoded value
        # is a threshold on the current itself: one comparison per frame.
        self._threshold_a = current_for_level(cal.threshold)
        return cal

    @property
    def threshold_a(self) -> NDArray[np.float64]:
        """Per cell, the current above which a cell counts as changed (A)."""
        if self.calibration is None:
            self.calibrate()
        return self._threshold_a

    def read(self, pulses: NDArray[np.float64]) -> NDArray[np.float64]:
        """One frame's chip step without the threshold: every cell's pulse, one read at V_ds
        (the currents, A). The vision loop thresholds them with the cue stage."""
        if self.calibration is None:
            self.calibrate()
        return self.chip.pulse_and_read(pulses, self.width_s, vds_v=self.vds_v)

    def step(self, pulses: NDArray[np.float64]) -> ChipStep:
        """One frame: every cell's pulse, one read at V_ds, Eq. 4, threshold."""
        cur = self.read(pulses)
        return ChipStep(cur, cur > self._threshold_a)
