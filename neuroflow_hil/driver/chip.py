"""The one interface every chip backend implements.

Callers use the public methods; backends implement the `_`-prefixed hooks. The public methods
check the board limits and the open/closed state *before* anything reaches a backend, so an
out-of-range request raises `LimitError` and changes nothing, whatever the transport.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from neuroflow_hil import native
from neuroflow_hil.driver.boards import Board, Limits
from neuroflow_hil.driver.errors import ChipClosedError, LimitError

_F64 = np.dtype(np.float64)


def _compiled_peak_abs() -> Callable[[NDArray[np.float64]], float] | None:
    """`peak_abs` of the compiled amplitude check (native/limits_module.c: the largest |value|
    of a C-contiguous float64 array, NaN if any is not finite), or None where it cannot be
    built; `Chip._check_pulses` then uses numpy, with the same outcome."""
    module = native.extension("limits_module")
    return None if module is None else module.peak_abs


@dataclass(frozen=True)
class ChipInfo:
    """What a chip says about itself (`neuroflow-hil info`)."""

    backend: str
    url: str
    rows: int
    cols: int
    board: str
    limits: Limits
    firmware_version: str = ""
    model_version: str = ""
    serial: str = ""
    calibration: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["limits"] = self.limits.as_dict()
        return d


class Chip(abc.ABC):
    """A rows x cols array of floating-gate synaptic transistors behind some transport.

    Units are SI throughout: volts, seconds, amperes. Negative gate pulses potentiate (raise
    I_ds), positive pulses depress it; 0 V in an amplitude matrix means "no pulse here".
    """

    #: URL scheme the backend registers under (`sim`, `serial`, `usb`, `visa`, ...).
    scheme: str = ""

    def __init__(self, url: str, board: Board) -> None:
        self.url = url
        self.board = board
        self.limits = board.limits
        self.shape: tuple[int, int] = (board.rows, board.cols)
        self._closed = False
        self._last_width = float("nan")
        self._last_widths: NDArray[np.float64] = np.zeros(self.shape)
        self._peak_abs = _compiled_peak_abs()

    # ----- construction -------------------------------------------------------------------
    @classmethod
    @abc.abstractmethod
    def from_url(cls, url: str) -> Chip:
        """Open the backend described by `url` (the registry calls this)."""

    # ----- public API ---------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def info(self) -> ChipInfo:
        self._check_open()
        return self._info()

    def apply_pulses(self, amplitudes_v: ArrayLike, width_s: ArrayLike) -> None:
        """Apply one gate pulse per cell, all in parallel. `width_s` is a scalar or per cell."""
        self._check_open()
        amps, widths = self._check_pulses(amplitudes_v, width_s)
        self._apply_pulses(amps, widths)

    def read_currents(self, vds_v: float = 1.0, vgs_v: float = 0.0) -> NDArray[np.float64]:
        """Read every cell's drain current (A) at the given drain and gate read bias."""
        self._check_open()
        self._check_read_bias(vds_v, vgs_v)
        return self._read_currents(float(vds_v), float(vgs_v))

    def pulse_and_read(
        self,
        amplitudes_v: ArrayLike,
        width_s: ArrayLike,
        vds_v: float = 1.0,
        vgs_v: float = 0.0,
    ) -> NDArray[np.float64]:
        """One frame step: the pulses, then a read of the whole array, in one round trip."""
        self._check_open()
        amps, widths = self._check_pulses(amplitudes_v, width_s)
        self._check_read_bias(vds_v, vgs_v)
        return self._pulse_and_read(amps, widths, float(vds_v), float(vgs_v))

    def pulse_and_read_many(
        self,
        amplitudes_seq: ArrayLike,
        width_s: ArrayLike,
        vds_v: float = 1.0,
        vgs_v: float = 0.0,
    ) -> NDArray[np.float64]:
        """N frame steps in a row: `amplitudes_seq` is [N, rows, cols], `width_s` a scalar or
        per cell (the same for every frame); returns the N readouts, [N, rows, cols].

        Equivalent to N `pulse_and_read` calls, but every frame is checked against the limits
        before the first is sent, and a backend may keep several frames in flight (the board
        link pipelines them). If frame k fails, frames 0..k-1 have been applied and nothing
        after k; the exception says why."""
        self._check_open()
        amps = np.asarray(amplitudes_seq, dtype=np.float64)
        if amps.ndim != 3 or amps.shape[1:] != self.shape:
            raise LimitError(
                f"amplitude sequence has shape {amps.shape}, expected (N, {self.shape[0]}, "
                f"{self.shape[1]})"
            )
        if amps.shape[0] == 0:
            return np.empty(amps.shape)
        # One check for all frames: the envelope holds each cell's largest |amplitude| (so the
        # peak of every frame) and is non-zero wherever any frame pulses (so the shared widths
        # of every pulsed cell are checked).
        lo, hi = amps.min(axis=0), amps.max(axis=0)
        envelope = np.where(np.isnan(lo) | np.isnan(hi), np.nan, np.where(hi > -lo, hi, lo))
        _, widths = self._check_pulses(envelope, width_s)
        self._check_read_bias(vds_v, vgs_v)
        return self._pulse_and_read_many(amps, widths, float(vds_v), float(vgs_v))

    def sweep_transfer(
        self,
        cell: tuple[int, int],
        vgs_v: ArrayLike,
        vds_v: float = 1.0,
        dwell_s: float = 5e-3,
    ) -> NDArray[np.float64]:
        """Step one cell's gate through `vgs_v` (holding each point `dwell_s`) reading I_ds.

        The sweep itself programs the device (that is the hysteresis); other cells are idle.
        """
        self._check_open()
        i, j = self._check_cell(cell)
        v = np.asarray(vgs_v, dtype=np.float64).ravel()
        if v.size == 0:
            raise LimitError("sweep needs at least one gate voltage")
        if not np.all(np.isfinite(v)):
            raise LimitError("sweep gate voltages must be finite numbers")
        vmax = float(np.abs(v).max())
        if vmax > self.limits.vgs_max_abs_v:
            raise LimitError(
                f"sweep reaches |V_gs| = {vmax:g} V, above the board limit "
                f"{self.limits.vgs_max_abs_v:g} V"
            )
        self._check_vds(vds_v)
        self._check_width(np.asarray(dwell_s, dtype=np.float64), "dwell")
        return self._sweep_transfer((i, j), v, float(vds_v), float(dwell_s))

    def wait(self, seconds: float) -> None:
        """Let time pass with all gates at 0 V (retention). Simulated backends skip ahead."""
        self._check_open()
        if not np.isfinite(seconds) or seconds < 0:
            raise LimitError(f"wait time must be a finite, non-negative number, got {seconds!r}")
        self._wait(float(seconds))

    def safe(self) -> None:
        """Return every gate to 0 V and stop any pulse in progress."""
        self._check_open()
        self._safe()

    def close(self) -> None:
        """Leave the chip in the safe state and release the transport. Idempotent."""
        if self._closed:
            return
        try:
            self._safe()
        finally:
            self._closed = True
            self._close()

    def __enter__(self) -> Chip:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.url} {self.shape[0]}x{self.shape[1]} {state}>"

    # ----- validation ---------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ChipClosedError(f"chip {self.url} is closed")

    def _check_cell(self, cell: tuple[int, int]) -> tuple[int, int]:
        try:
            i, j = (int(c) for c in cell)
        except (TypeError, ValueError):
            raise LimitError(f"cell must be a pair of integers (row, col), got {cell!r}") from None
        if not (0 <= i < self.shape[0] and 0 <= j < self.shape[1]):
            raise LimitError(f"cell {cell!r} is outside the {self.shape[0]}x{self.shape[1]} array")
        return i, j

    def _check_width(self, widths: NDArray[np.float64], what: str = "pulse width") -> None:
        lim = self.limits
        if not np.all(np.isfinite(widths)):
            raise LimitError(f"{what} must be finite")
        wmin, wmax = float(widths.min()), float(widths.max())
        if wmin < lim.pulse_width_min_s or wmax > lim.pulse_width_max_s:
            raise LimitError(
                f"{what} {wmin:g}..{wmax:g} s is outside the board range "
                f"{lim.pulse_width_min_s:g}..{lim.pulse_width_max_s:g} s"
            )

    def _check_pulses(
        self, amplitudes_v: ArrayLike, width_s: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # This runs once per frame in the live loop: keep it to a few cheap steps.
        if type(amplitudes_v) is np.ndarray and amplitudes_v.dtype is _F64:
            amps = amplitudes_v  # what np.asarray returns, without its conversion machinery
        else:
            amps = np.asarray(amplitudes_v, dtype=np.float64)
        if amps.shape != self.shape:
            raise LimitError(f"amplitude matrix has shape {amps.shape}, the array is {self.shape}")
        lim = self.limits
        # Right after a flow call has had the caches, two numpy reductions cost ~115 us, the
        # compiled pass a fraction of that.
        peak = math.nan
        if self._peak_abs is not None:
            try:  # noqa: SIM105 - contextlib.suppress costs a Python-level context manager
                peak = self._peak_abs(amps)  # NaN if any value is NaN or infinite
            except TypeError:  # not C-contiguous: numpy below
                pass
        if peak != peak:  # NaN: not checked yet, or a value that is not finite
            peak = max(-float(amps.min()), float(amps.max()))
            if not math.isfinite(peak):
                raise LimitError("pulse amplitudes must be finite numbers")
        if not peak <= lim.vgs_max_abs_v:
            raise LimitError(
                f"pulse amplitude |V_gs| = {peak:g} V exceeds the board limit "
                f"{lim.vgs_max_abs_v:g} V"
            )
        # a tuple: `float | int` would build a union object on every call
        if isinstance(width_s, (float, int)) or np.ndim(width_s) == 0:  # noqa: UP038
            w = float(width_s)  # type: ignore[arg-type]
            if not lim.pulse_width_min_s <= w <= lim.pulse_width_max_s and peak > 0:
                self._check_width(np.asarray(w, dtype=np.float64))
            if w != self._last_width:
                self._last_width = w
                self._last_widths = np.broadcast_to(np.float64(w), self.shape)
            return amps, self._last_widths
        widths = np.asarray(width_s, dtype=np.float64)
        if widths.shape != self.shape:
            raise LimitError(f"width matrix has shape {widths.shape}, the array is {self.shape}")
        active = widths[amps != 0]
        if active.size:
            self._check_width(active)
        return amps, widths

    def _check_vds(self, vds_v: float) -> None:
        lim = self.limits
        # math, not numpy: a float check per frame, and numpy's scalar path costs ~1 us warm
        # and tens of us right after a flow call has had the caches
        if not math.isfinite(vds_v) or not lim.vds_min_v <= vds_v <= lim.vds_max_v:
            raise LimitError(
                f"V_ds = {vds_v!r} V is outside the board range {lim.vds_min_v:g}..{lim.vds_max_v:g} V"
            )

    def _check_read_bias(self, vds_v: float, vgs_v: float) -> None:
        self._check_vds(vds_v)
        lim = self.limits
        if not math.isfinite(vgs_v) or abs(vgs_v) > lim.read_vgs_max_abs_v:
            raise LimitError(
                f"read gate bias {vgs_v!r} V exceeds the board read limit "
                f"{lim.read_vgs_max_abs_v:g} V"
            )

    # ----- backend hooks ------------------------------------------------------------------
    @abc.abstractmethod
    def _info(self) -> ChipInfo: ...

    @abc.abstractmethod
    def _apply_pulses(self, amps: NDArray[np.float64], widths: NDArray[np.float64]) -> None: ...

    @abc.abstractmethod
    def _read_currents(self, vds_v: float, vgs_v: float) -> NDArray[np.float64]: ...

    def _pulse_and_read(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> NDArray[np.float64]:
        """Backends with a combined command override this to save a round trip."""
        self._apply_pulses(amps, widths)
        return self._read_currents(vds_v, vgs_v)

    def _pulse_and_read_many(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> NDArray[np.float64]:
        """Frames one after the other; backends that can keep several in flight override it."""
        out = np.empty(amps.shape)
        for k in range(amps.shape[0]):
            out[k] = self._pulse_and_read(amps[k], widths, vds_v, vgs_v)
        return out

    @abc.abstractmethod
    def _sweep_transfer(
        self, cell: tuple[int, int], vgs: NDArray[np.float64], vds_v: float, dwell_s: float
    ) -> NDArray[np.float64]: ...

    @abc.abstractmethod
    def _wait(self, seconds: float) -> None: ...

    @abc.abstractmethod
    def _safe(self) -> None: ...

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release the transport; the default has nothing to release."""
