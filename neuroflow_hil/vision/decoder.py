"""Eq. 4: the logarithmic mapping of read currents to an 8-bit "temporal image".

s = -3366 / log10(I_ds) - 306, clipped to 0..255, with I_ds in amperes: 1e-11 A maps to 0 and
1e-6 A to 255, so the chip's ~1e-9 A (depressed) and ~1e-5 A (potentiated) states land far apart.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

SCALE = -3366.0
OFFSET = -306.0
#: Currents at or below this are treated as this (log10 of zero or noise-negative reads).
FLOOR_A = 1e-15


def decode_float(currents_a: ArrayLike) -> NDArray[np.float64]:
    """Eq. 4 without rounding: the temporal value of each current, clipped to 0..255."""
    i = np.maximum(np.asarray(currents_a, dtype=np.float64), FLOOR_A)
    # log10(I) < 0 for every current below 1 A; above that Eq. 4 has no meaning, clip to 255.
    lg = np.minimum(np.log10(i), -1e-9)
    return np.clip(SCALE / lg + OFFSET, 0.0, 255.0)


def decode(currents_a: ArrayLike) -> NDArray[np.uint8]:
    """Eq. 4 as the paper uses it: an 8-bit image, one pixel per cell."""
    return np.rint(decode_float(currents_a)).astype(np.uint8)


def current_for_level(level: ArrayLike) -> NDArray[np.float64]:
    """The inverse of Eq. 4 inside 0..255: the current (A) that decodes to `level`."""
    s = np.asarray(level, dtype=np.float64)
    return 10.0 ** (SCALE / (s - OFFSET))
