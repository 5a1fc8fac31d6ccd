"""Keysight B2200A/B2201A switch matrix over pyvisa (auto-config mode, card 0): route one
device, or the gates of several, to the analyzer (`wiring.py`). Every command is followed by
`:SYST:ERR?`; an error raises `InstrumentError`."""

from __future__ import annotations

import contextlib
import re
from collections.abc import Sequence

import pyvisa
import pyvisa.errors

from neuroflow_hil.driver.errors import LimitError
from neuroflow_hil.instruments.b1500.driver import SIM_YAML, InstrumentError
from neuroflow_hil.instruments.b2200.wiring import ArrayWiring
from neuroflow_hil.instruments.visa_io import open_instrument, visa_call

CARD = 0  # auto-config mode: all installed cards act as one


def channel_list(paths: Sequence[tuple[int, int]]) -> str:
    """SCPI channel list `(@CIIOO,...)` for (input, output) paths."""
    for inp, out in paths:
        if not (1 <= inp <= 14 and 1 <= out <= 48):
            raise LimitError(f"matrix path ({inp}, {out}) is outside inputs 1..14, outputs 1..48")
    return "(@" + ",".join(f"{CARD}{i:02d}{o:02d}" for i, o in paths) + ")"


class SwitchMatrix:
    def __init__(self, resource: pyvisa.resources.MessageBasedResource, wiring: ArrayWiring):
        self.resource = resource
        self.wiring = wiring
        self.routed: tuple[str, tuple] | None = None  # what is connected now
        self.identity = self._io(resource.query, "*IDN?").strip()
        self.write("*RST")
        self.write(":ROUT:FUNC ACON")
        self.write(f":ROUT:CONN:RULE {CARD},FREE")  # several gates share the gate line

    @classmethod
    def open(cls, resource_name: str, visa_library: str, wiring: ArrayWiring,
             timeout_s: float = 10.0) -> SwitchMatrix:
        return open_instrument(
            resource_name, visa_library, SIM_YAML, "\n", timeout_s, "switch matrix",
            lambda res: cls(res, wiring),  # type: ignore[arg-type]
        )

    def _io(self, fn, *args):  # noqa: ANN001, ANN202 - thin wrapper
        return visa_call("switch matrix", self.resource.resource_name, fn, *args)

    def write(self, command: str) -> None:
        self._io(self.resource.write, command)
        reply = self._io(self.resource.query, ":SYST:ERR?").strip()
        m = re.match(r"^\s*([+-]?\d+)\s*,\s*\"?(.*?)\"?\s*$", reply)
        if m is None or int(m[1]) != 0:
            raise InstrumentError(f"switch matrix error after {command!r}: {reply}")

    def open_all(self) -> None:
        self.write(f":ROUT:OPEN:CARD {CARD}")
        self.routed = None

    def route(self, kind: str, cells: Sequence[tuple[int, int]]) -> bool:
        """Connect one device for measuring (`kind="measure"`) or the gates of `cells` for a
        shared pulse (`kind="gates"`). Returns False when that routing is already in place."""
        key = (kind, tuple(cells))
        if self.routed == key:
            return False
        paths = (self.wiring.measure_paths(cells[0]) if kind == "measure"
                 else self.wiring.gate_paths(list(cells)))
        lst = channel_list(paths)
        self.write(f":ROUT:OPEN:CARD {CARD}")
        self.routed = None
        self.write(f":ROUT:CLOS {lst}")
        self.routed = key
        return True

    def close(self) -> None:
        try:
            self.open_all()
        finally:
            with contextlib.suppress(pyvisa.errors.Error, OSError):
                self.resource.close()
