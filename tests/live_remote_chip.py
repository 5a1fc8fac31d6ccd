"""A chip whose transport can really die, for the live loop's fault tests.

The array is a `SimChip` inside a child process, reached over a TCP socket with one JSON line
per call. Killing the child (or letting it exit after `--die-after N` frame steps) breaks the
socket exactly as an unplugged board breaks its link, and the client then raises
`ChipConnectionError` like every real transport. The server logs each call it served, so a test
can see whether the safe-state command reached the chip. (A stand-in only because no board is
attached here; the loop under test is the real one.)
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.driver.chip import Chip, ChipInfo
from neuroflow_hil.driver.errors import ChipConnectionError


def serve(port_file: Path, log_file: Path, die_after: int | None) -> None:
    from neuroflow_hil.backends.sim import SimChip

    chip = SimChip("sim://?seed=3", seed=3)
    srv = socket.create_server(("127.0.0.1", 0))
    port_file.write_text(str(srv.getsockname()[1]))
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    rfile = conn.makefile("r", encoding="utf-8")
    log = open(log_file, "a", buffering=1, encoding="utf-8")  # noqa: SIM115
    steps = 0
    for line in rfile:
        req = json.loads(line)
        op = req["op"]
        log.write(op + "\n")
        if op == "pulse_and_read":
            steps += 1
            if die_after is not None and steps > die_after:
                os._exit(17)  # the board vanishes mid-run
            cur = chip.pulse_and_read(np.array(req["amps"]), np.array(req["widths"]))
            reply = {"currents": cur.tolist()}
        elif op == "read":
            reply = {"currents": chip.read_currents(req["vds"], req["vgs"]).tolist()}
        elif op == "apply":
            chip.apply_pulses(np.array(req["amps"]), np.array(req["widths"]))
            reply = {}
        elif op == "wait":
            chip.wait(req["s"])
            reply = {}
        else:  # safe
            reply = {}
        conn.sendall((json.dumps(reply) + "\n").encode())


class RemoteChip(Chip):
    scheme = "remote"

    def __init__(self, port: int) -> None:
        super().__init__(f"remote://127.0.0.1:{port}", load_board("sim"))
        self._sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._rfile = self._sock.makefile("r", encoding="utf-8")

    @classmethod
    def from_url(cls, url: str) -> RemoteChip:
        return cls(int(url.rsplit(":", 1)[1]))

    def _call(self, **req: object) -> dict:
        try:
            self._sock.sendall((json.dumps(req) + "\n").encode())
            line = self._rfile.readline()
        except OSError as exc:
            raise ChipConnectionError(f"link to {self.url} broke: {exc}") from None
        if not line:
            raise ChipConnectionError(f"{self.url} closed the link")
        return json.loads(line)

    def _info(self) -> ChipInfo:
        return ChipInfo("remote", self.url, *self.shape, self.board.name, self.limits)

    def _apply_pulses(self, amps: NDArray[np.float64], widths: NDArray[np.float64]) -> None:
        self._call(op="apply", amps=amps.tolist(), widths=widths.tolist())

    def _read_currents(self, vds_v: float, vgs_v: float) -> NDArray[np.float64]:
        return np.array(self._call(op="read", vds=vds_v, vgs=vgs_v)["currents"])

    def _pulse_and_read(self, amps, widths, vds_v, vgs_v):  # type: ignore[no-untyped-def]
        return np.array(
            self._call(op="pulse_and_read", amps=amps.tolist(), widths=widths.tolist())["currents"]
        )

    def _sweep_transfer(self, cell, vgs, vds_v, dwell_s):  # type: ignore[no-untyped-def]
        raise NotImplementedError

    def _wait(self, seconds: float) -> None:
        self._call(op="wait", s=seconds)

    def _safe(self) -> None:
        self._call(op="safe")

    def _close(self) -> None:
        self._sock.close()


def start_server(tmp: Path, die_after: int | None = None) -> tuple[subprocess.Popen, int, Path]:
    """Start the chip process; returns (process, port, call log)."""
    port_file, log_file = tmp / "port", tmp / "calls.log"
    cmd = [sys.executable, __file__, str(port_file), str(log_file)]
    if die_after is not None:
        cmd += ["--die-after", str(die_after)]
    proc = subprocess.Popen(cmd)
    for _ in range(600):
        if port_file.exists() and port_file.read_text():
            return proc, int(port_file.read_text()), log_file
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError("chip server did not start")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("port_file", type=Path)
    ap.add_argument("log_file", type=Path)
    ap.add_argument("--die-after", type=int)
    a = ap.parse_args()
    serve(a.port_file, a.log_file, a.die_after)
