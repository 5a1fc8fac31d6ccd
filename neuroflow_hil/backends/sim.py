"""`sim://` — the calibrated simulated chip, the default backend for CI and development.

URL options: `seed` (int), `calibration` (TOML file), `rows`/`cols` (array size, default from
the board), `board` (board name or file for the limits, default `sim`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.boards import Board, load_board
from neuroflow_hil.driver.chip import Chip, ChipInfo
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import query_params
from neuroflow_hil.physics.calibration import Calibration, load_calibration
from neuroflow_hil.physics.fgt import FloatingGateArray

MODEL_VERSION = "fgt-1"
MAX_CELLS = 1024 * 1024


#: A gate held at 0 V (not "no pulse"): float32 keeps it non-zero, and it is 0 V to any sum.
_HELD_ZERO_V = 1e-30


class SimChip(Chip):
    scheme = "sim"

    def __init__(
        self,
        url: str = "sim://",
        board: Board | None = None,
        calibration: Calibration | None = None,
        seed: int = 0,
        rows: int | None = None,
        cols: int | None = None,
        calibration_path: str | None = None,
        native: bool | None = None,
    ) -> None:
        board = board or load_board("sim")
        rows = board.rows if rows is None else rows
        cols = board.cols if cols is None else cols
        if rows < 1 or cols < 1 or rows * cols > MAX_CELLS:
            raise ConfigError(f"array size {rows}x{cols} is not supported (1..{MAX_CELLS} cells)")
        if (rows, cols) != (board.rows, board.cols):
            board = Board(board.name, board.description, rows, cols, board.limits, board.path, board.raw)
        super().__init__(url, board)
        self.calibration = calibration or load_calibration(calibration_path)
        self.calibration_path = calibration_path
        self.seed = seed
        self.model = FloatingGateArray(self.calibration, rows, cols, seed, native=native)
        self._compliance = board.limits.compliance_a

    @classmethod
    def from_url(cls, url: str) -> SimChip:
        opts = query_params(
            url, {"seed": int, "calibration": str, "rows": int, "cols": int, "board": str}
        )
        board = load_board(str(opts.get("board", "sim")))
        cal_path = opts.get("calibration")
        if cal_path is not None:
            cal_path = str(Path(str(cal_path)).expanduser())
        return cls(
            url=url,
            board=board,
            seed=int(opts.get("seed", 0)),
            rows=opts.get("rows"),  # type: ignore[arg-type]
            cols=opts.get("cols"),  # type: ignore[arg-type]
            calibration_path=cal_path,
        )

    # ----- hooks --------------------------------------------------------------------------
    def _info(self) -> ChipInfo:
        return ChipInfo(
            backend="sim",
            url=self.url,
            rows=self.shape[0],
            cols=self.shape[1],
            board=self.board.name,
            limits=self.limits,
            firmware_version="",
            model_version=MODEL_VERSION,
            serial=f"SIM-{self.seed}",
            calibration=self.calibration.name,
            extra={"seed": self.seed, "clock_s": self.model.clock_s},
        )

    def _apply_pulses(self, amps: NDArray[np.float64], widths: NDArray[np.float64]) -> None:
        self.model.pulse(amps, widths)

    def _read_currents(self, vds_v: float, vgs_v: float) -> NDArray[np.float64]:
        return self.model.read(vds_v, vgs_v, ceiling_a=self._compliance)

    def _pulse_and_read(
        self, amps: NDArray[np.float64], widths: NDArray[np.float64], vds_v: float, vgs_v: float
    ) -> NDArray[np.float64]:
        # The frame step of the vision loop: straight to the model, one call. A scalar width
        # reaches here as the checks' broadcast view of `_last_width`: hand the model the float.
        if widths is self._last_widths:
            return self.model.pulse_and_read(amps, self._last_width, vds_v, vgs_v,
                                             ceiling_a=self._compliance)
        return self.model.pulse_and_read(amps, widths, vds_v, vgs_v, ceiling_a=self._compliance)

    def _sweep_transfer(
        self, cell: tuple[int, int], vgs: NDArray[np.float64], vds_v: float, dwell_s: float
    ) -> NDArray[np.float64]:
        m = self.model
        amps = np.zeros(self.shape)
        widths = np.full(self.shape, dwell_s)
        out = np.empty(vgs.size)
        for n, v in enumerate(vgs):
            # 0 V is "no pulse" to the model, but a staircase holds its gate at 0 V too, and the
            # stored charge still drives the floating gate there (V_fg = -alpha * x).
            amps[cell] = v if v != 0.0 else _HELD_ZERO_V
            # A staircase is one held bias, not a train of separate programming events: its
            # steps draw no pulse-to-pulse noise (the reads keep theirs).
            m.pulse(amps, widths, noisy=False)
            out[n] = m.current(float(v), vds_v)[cell]
        return np.minimum(out, self._compliance)

    def _wait(self, seconds: float) -> None:
        self.model.advance(seconds)

    def _safe(self) -> None:
        """The simulated gates are at 0 V whenever no call is running."""
