"""How the devices of an array reach the analyzer through a Keysight B2200A/B2201A matrix.

Matrix inputs: 1 = gate line (gate SMU, and the SPGU through the SMU/PG selector), 2 = drain
SMU, 3 = ground unit (sources). Outputs: device (i, j), numbered k = i * cols + j, has its gate
on output 3k+1, drain on 3k+2 and source on 3k+3 — 16 devices fill the 48 outputs of a card.
"""

from __future__ import annotations

from dataclasses import dataclass

from neuroflow_hil.driver.errors import ConfigError

GATE_IN, DRAIN_IN, SOURCE_IN = 1, 2, 3
MAX_OUTPUTS = 48


@dataclass(frozen=True)
class ArrayWiring:
    rows: int
    cols: int

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1 or 3 * self.rows * self.cols > MAX_OUTPUTS:
            raise ConfigError(
                f"a {self.rows}x{self.cols} array needs {3 * self.rows * self.cols} matrix "
                f"outputs; one card has {MAX_OUTPUTS}"
            )

    def pins(self, cell: tuple[int, int]) -> tuple[int, int, int]:
        """(gate, drain, source) output ports of one device."""
        k = cell[0] * self.cols + cell[1]
        return 3 * k + 1, 3 * k + 2, 3 * k + 3

    def measure_paths(self, cell: tuple[int, int]) -> list[tuple[int, int]]:
        """(input, output) paths that put one device on the gate, drain and ground lines."""
        g, d, s = self.pins(cell)
        return [(GATE_IN, g), (DRAIN_IN, d), (SOURCE_IN, s)]

    def gate_paths(self, cells: list[tuple[int, int]]) -> list[tuple[int, int]]:
        """Gates of several devices in parallel on the gate line (sources grounded), for one
        shared pulse; their drains stay open."""
        out = []
        for cell in cells:
            g, _, s = self.pins(cell)
            out += [(GATE_IN, g), (SOURCE_IN, s)]
        return out
