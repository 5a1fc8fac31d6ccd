"""A simulated Keysight B2201A switch matrix (auto-config mode, card 0) routing the devices
of a simulated array to a `SimulatedB1500` (wiring in `wiring.py`).

SCPI subset: *IDN?, *RST, *CLS, *ESR?, *OPC?, :SYST:ERR?, [:ROUT]:CLOS/:OPEN (@CIIOO,...),
:OPEN:CARD, :CLOS:CARD?, :CLOS? (@...), :CONN:RULE, :CONN:RULE?, :FUNC, :FUNC?. Long or short
mnemonics, any case. Errors go to the queue that :SYST:ERR? reads.
"""

from __future__ import annotations

import re
from collections import deque

import numpy as np

from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500
from neuroflow_hil.instruments.b2200.wiring import DRAIN_IN, GATE_IN, SOURCE_IN, ArrayWiring

IDN = "Agilent Technologies,B2201A,SIM0002,1.0"
NO_ERROR = '+0,"No error"'
_LONG = {"ROUTE": "ROUT", "CLOSE": "CLOS", "SYSTEM": "SYST", "ERROR": "ERR",
         "CONNECTION": "CONN", "FUNCTION": "FUNC"}


class SimulatedB2201:
    reply_end = b"\n"

    def __init__(self, analyzer: SimulatedB1500) -> None:
        self.analyzer = analyzer
        rows, cols = analyzer.model.shape
        self.wiring = ArrayWiring(rows, cols)
        self.closed: set[tuple[int, int]] = set()
        self.rule = "FREE"
        self.esr = 0
        self.errors: deque[str] = deque(maxlen=30)
        self.commands: list[str] = []
        #: relay changes made while the gate or drain line was not at 0 V (a diagnostic only
        #: the simulator can give: hot switching wears relays and can pulse a device)
        self.hot_switches = 0
        self._apply()

    def _apply(self) -> None:
        """Tell the analyzer which devices its gate and drain lines now reach."""
        shape = self.analyzer.model.shape
        gate, drain = np.zeros(shape, bool), np.zeros(shape, bool)
        for i in range(shape[0]):
            for j in range(shape[1]):
                g, d, s = self.wiring.pins((i, j))
                gate[i, j] = (GATE_IN, g) in self.closed
                drain[i, j] = (DRAIN_IN, d) in self.closed and (SOURCE_IN, s) in self.closed
        self.analyzer.set_wiring(gate, drain)

    def _lines_live(self) -> bool:
        a = self.analyzer
        return a.gate_v() != 0.0 or a.node_v(a.drain) != 0.0

    def _error(self, code: int, text: str) -> None:
        self.errors.append(f'{code:+d},"{text}"')
        self.esr |= 32 if code in (-100, -102, -109, -113) else 16

    @staticmethod
    def _header(raw: str) -> str:
        parts = [p.upper() for p in raw.lstrip(":").split(":") if p]
        parts = [_LONG.get(p.rstrip("?"), p.rstrip("?")) + ("?" if p.endswith("?") else "")
                 for p in parts]
        if parts and parts[0] == "ROUT":
            parts = parts[1:]
        return ":".join(parts)

    def _paths(self, arg: str) -> list[tuple[int, int]] | None:
        m = re.fullmatch(r"\(@([\d,\s]+)\)", arg.strip())
        if m is None:
            self._error(-102, "Syntax error; channel list expected")
            return None
        out = []
        for item in m[1].replace(" ", "").split(","):
            if not re.fullmatch(r"[0-4]\d{4}", item):
                self._error(-222, f"Data out of range; channel {item}")
                return None
            inp, outp = int(item[1:3]), int(item[3:5])
            if not (1 <= inp <= 14 and 1 <= outp <= 48):
                self._error(-222, f"Data out of range; channel {item}")
                return None
            out.append((inp, outp))
        return out

    def handle(self, line: str) -> str | None:
        replies = []
        with self.analyzer.lock:
            for cmd in line.split(";"):
                cmd = cmd.strip()
                if cmd:
                    self.commands.append(cmd)
                    before = set(self.closed)
                    reply = self._one(cmd)
                    if self.closed != before and self._lines_live():
                        self.hot_switches += 1
                    if reply is not None:
                        replies.append(reply)
            self._apply()
        return ";".join(replies) if replies else None

    def _one(self, cmd: str) -> str | None:
        head, _, arg = cmd.partition(" ")
        h = self._header(head)
        if h == "*IDN?":
            return IDN
        if h == "*RST":
            self.closed.clear()
            self.rule = "FREE"
            return None
        if h == "*CLS":
            self.errors.clear()
            self.esr = 0
            return None
        if h == "*ESR?":
            esr, self.esr = self.esr, 0
            return str(esr)
        if h == "*OPC?":
            return "1"
        if h == "SYST:ERR?":
            return self.errors.popleft() if self.errors else NO_ERROR
        if h in ("CLOS", "OPEN"):
            paths = self._paths(arg)
            if paths is None:
                return None
            if h == "OPEN":
                self.closed -= set(paths)
                return None
            for p in paths:
                if self.rule == "SROU":  # single route: one path per input and per output
                    self.closed = {c for c in self.closed if c[0] != p[0] and c[1] != p[1]}
                self.closed.add(p)
            return None
        if h == "CLOS?":
            paths = self._paths(arg)
            return None if paths is None else ",".join(str(int(p in self.closed)) for p in paths)
        if h == "OPEN:CARD":
            self.closed.clear()
            return None
        if h == "CLOS:CARD?":
            chans = ",".join(f"0{i:02d}{o:02d}" for i, o in sorted(self.closed))
            return f"(@{chans})"
        if h == "CONN:RULE":
            _, _, rule = arg.partition(",")
            if rule.strip().upper() not in ("FREE", "SROU"):
                self._error(-224, "Illegal parameter value")
                return None
            self.rule = rule.strip().upper()
            return None
        if h == "CONN:RULE?":
            return self.rule
        if h == "FUNC":
            if arg.strip().upper() != "ACON":
                self._error(-224, "Illegal parameter value; only ACON is simulated")
            return None
        if h == "FUNC?":
            return "ACON"
        self._error(-113, f"Undefined header; {cmd}")
        return None
