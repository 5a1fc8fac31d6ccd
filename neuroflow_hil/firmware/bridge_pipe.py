"""The analog bridge over a pair of pipes (or one inherited socket) instead of a TCP connection.

The firmware under QEMU can reach the bridge through semihosting file calls on two pipes
QEMU inherited (`firmware/ports/qemu-mps2/semihost.c`): one host system call per message,
where the emulated UART1 costs a trip through QEMU's I/O loop per byte. The bridge itself
(`BridgeServer.serve_connection`) is unchanged; `PipeConnection` gives it the two calls of a
socket it uses.

    python -m neuroflow_hil.firmware.bridge_pipe --board qemu-mps2 --seed 1 --fds READ,WRITE
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

import click

from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.firmware.bridge import BridgeServer, chip_options


class PipeConnection:
    """`recv`/`sendall` (what the bridge calls on its connection) on two pipe descriptors."""

    def __init__(self, read_fd: int, write_fd: int) -> None:
        self.read_fd, self.write_fd = read_fd, write_fd

    def recv(self, n: int) -> bytes:
        try:
            return os.read(self.read_fd, n)
        except OSError:
            return b""  # the firmware side is gone: as a socket's end of stream

    def sendall(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.write_fd, view):]

    def close(self) -> None:
        for fd in {self.read_fd, self.write_fd}:  # one socket may be both
            with contextlib.suppress(OSError):
                os.close(fd)


def serve_pipes(server: BridgeServer, conn: PipeConnection) -> threading.Thread:
    """Serve one firmware on `conn` in a daemon thread; errors land in `server.errors`."""
    thread = threading.Thread(target=server.serve_one, args=(conn,), name="analog-bridge-pipes",
                              daemon=True)
    thread.start()
    return thread


@click.command()
@chip_options
@click.option("--fds", required=True, help="READ,WRITE: the pipe descriptors to serve")
def main(board_name: str, seed: int, calibration: str | None, fds: str) -> None:
    """Serve the analog side of an emulated board on two inherited pipes until they close."""
    try:
        read_fd, write_fd = (int(x) for x in fds.split(","))
        server = BridgeServer(load_board(board_name), seed, calibration)
    except (ValueError, ChipError, OSError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    click.echo("bridge serving pipes")
    sys.stdout.flush()
    conn = PipeConnection(read_fd, write_fd)
    with server:
        serve_pipes(server, conn).join()


if __name__ == "__main__":
    main()
