"""The host-port firmware with its analog bridge in the same process.

`firmware/build/host/libnf_host.so` is the host port built as a library whose bridge is a
function call (`nf_host_run`, firmware/ports/host/main.c); this module loads it with ctypes
and answers that call with a `BridgeSession` of the simulated chip (the same physics,
calibration and seed as `sim://`). Over the pty nothing changes: the same firmware speaks the
same protocol. What goes is the firmware-to-bridge socket: two hand-overs between processes
per frame (each 15-35 us of latency on a virtual machine), which otherwise bound a pipelined
stream.

    python -m neuroflow_hil.firmware.host_inproc --board qemu-mps2 --seed 1 -- --pty

`emulation(kind="host", bridge="inproc")` starts it on a pty master as stdin/stdout.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import click

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.firmware.bridge import BridgeServer, chip_options

_EXCHANGE = ctypes.CFUNCTYPE(
    ctypes.c_size_t, ctypes.POINTER(ctypes.c_uint8), ctypes.c_size_t,
    ctypes.POINTER(ctypes.c_uint8), ctypes.c_size_t,
)


def run(library: Path, server: BridgeServer, argv: list[str]) -> int:
    """Run the firmware (blocks until it stops: SIGTERM, SIGINT, SIGHUP or the host gone)."""
    lib = ctypes.CDLL(str(library))
    lib.nf_host_run.restype = ctypes.c_int
    lib.nf_host_run.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p), _EXCHANGE]
    feed = server.session().feed
    errors = server.errors

    def exchange(out, n, into, cap):  # noqa: ANN001 - ctypes pointers
        try:
            answer = feed(ctypes.string_at(out, n))
        except Exception as exc:  # noqa: BLE001 - must not unwind through C
            errors.append(f"{type(exc).__name__}: {exc}")
            print(f"analog bridge: {exc}", file=sys.stderr, flush=True)
            return 0  # no answer: the firmware reports a lost answer and goes safe
        if len(answer) > cap:
            errors.append("bridge answer larger than the firmware's buffer")
            return 0
        ctypes.memmove(into, answer, len(answer))
        return len(answer)

    callback = _EXCHANGE(exchange)  # kept alive for the whole call
    args = [b"nf_host", *(a.encode() for a in argv)]
    c_argv = (ctypes.c_char_p * (len(args) + 1))(*args, None)
    return int(lib.nf_host_run(len(args), c_argv, callback))


@click.command(context_settings={"ignore_unknown_options": True})
@chip_options
@click.option("--library", type=click.Path(dir_okay=False), required=True,
              help="the host port built as a library (libnf_host.so)")
@click.argument("firmware_args", nargs=-1, type=click.UNPROCESSED)
def main(board_name: str, seed: int, calibration: str | None, library: str,
         firmware_args: tuple[str, ...]) -> None:
    """Run the host-port firmware with the simulated chip's bridge in this process."""
    try:
        server = BridgeServer(load_board(board_name), seed, calibration)
    except (ChipError, OSError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    sys.exit(run(Path(library), server, list(firmware_args)))


if __name__ == "__main__":
    main()
