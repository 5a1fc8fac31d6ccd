"""The analog bridge: a TCP server that answers an emulated board's SPI/GPIO traffic.

The firmware under QEMU (its UART1) or the host-port firmware connects as a client and sends
the frames of firmware/BRIDGE.md; `AnalogBoard` answers them from the simulated chip's
physics. One firmware connection is served at a time; a reconnect (firmware reboot) keeps the
chip's state.

    with BridgeServer(load_board("qemu-mps2"), seed=1) as bridge:
        ... start the firmware with bridge.port ...
        bridge.board_model.pulse_count

    python -m neuroflow_hil.firmware.bridge --board qemu-mps2 --seed 1 --port 0
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
import sys
import threading
from pathlib import Path

import click

from neuroflow_hil.driver.boards import Board, load_board
from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.firmware.analog_model import AnalogBoard, BridgeProtocolError
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.physics.fgt import FloatingGateArray

log = logging.getLogger(__name__)

OP_HELLO, OP_SPI_WRITE, OP_SPI_XFER, OP_GPIO_SET, OP_GPIO_GET, OP_SKIP = range(6)
REPLY = 0x80
MAGIC = b"NFAB"
VERSION = 1
MAX_PAYLOAD = 1024
_HEADER = struct.Struct("<BBHQ")
_REPLY_HEADER = struct.Struct("<BBH")


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


class BridgeServer:
    """Listens on 127.0.0.1 (a free port unless given) and serves firmware connections."""

    def __init__(
        self,
        board: Board,
        seed: int = 0,
        calibration_path: str | Path | None = None,
        port: int = 0,
        host: str = "127.0.0.1",
    ) -> None:
        cal = load_calibration(str(calibration_path) if calibration_path else None)
        model = FloatingGateArray(cal, board.rows, board.cols, seed)
        self.board_model = AnalogBoard(board, model)
        self._listener = socket.create_server((host, port))
        self.host, self.port = self._listener.getsockname()[:2]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: socket.socket | None = None
        self.connections = 0
        self.errors: list[str] = []

    # ----- lifecycle ----------------------------------------------------------------------
    def start(self) -> BridgeServer:
        self._thread = threading.Thread(target=self._serve, name="analog-bridge", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for s in (self._conn, self._listener):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
                s.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def __enter__(self) -> BridgeServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----- serving ------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conn = conn
            self.connections += 1
            try:
                self.serve_connection(conn)
            except (BridgeProtocolError, OSError) as exc:
                if not self._stop.is_set():
                    self.errors.append(str(exc))
                    log.error("analog bridge: %s", exc)
            finally:
                conn.close()
                self._conn = None

    def serve_connection(self, conn: socket.socket) -> None:
        """Answer frames until the firmware hangs up."""
        board = self.board_model
        while True:
            head = _recv_exact(conn, _HEADER.size)
            if head is None:
                return
            op, dev, n, t_ns = _HEADER.unpack(head)
            if n > MAX_PAYLOAD:
                raise BridgeProtocolError(f"frame payload of {n} bytes exceeds {MAX_PAYLOAD}")
            payload = _recv_exact(conn, n) if n else b""
            if payload is None:
                return
            if op == OP_SPI_WRITE:
                board.spi(dev, payload, t_ns)
            elif op == OP_SPI_XFER:
                self._reply(conn, op, dev, board.spi(dev, payload, t_ns))
            elif op == OP_GPIO_SET:
                if n != 1:
                    raise BridgeProtocolError("GPIO_SET payload must be 1 byte")
                board.gpio_set(dev, payload[0], t_ns)
            elif op == OP_GPIO_GET:
                self._reply(conn, op, dev, bytes([board.gpio_get(dev, t_ns)]))
            elif op == OP_SKIP:
                if n != 8:
                    raise BridgeProtocolError("SKIP payload must be 8 bytes")
                board.skip(struct.unpack("<Q", payload)[0], t_ns)
            elif op == OP_HELLO:
                if payload[:4] != MAGIC:
                    raise BridgeProtocolError(f"HELLO without magic: {payload!r}")
                board.hello(t_ns)
                answer = MAGIC + struct.pack("<HB", VERSION, board.n)
                self._reply(conn, op, dev, answer)
            else:
                raise BridgeProtocolError(f"unknown bridge op 0x{op:02x}")

    @staticmethod
    def _reply(conn: socket.socket, op: int, dev: int, data: bytes) -> None:
        conn.sendall(_REPLY_HEADER.pack(op | REPLY, dev, len(data)) + data)


@click.command()
@click.option("--board", "board_name", default="qemu-mps2", show_default=True,
              help="board name or file whose analog parts to emulate")
@click.option("--seed", default=0, show_default=True, help="seed of the simulated chip")
@click.option("--calibration", type=click.Path(dir_okay=False), default=None,
              help="calibration TOML (default: the packaged calibration)")
@click.option("--port", default=0, show_default=True, help="TCP port (0 = a free one)")
def main(board_name: str, seed: int, calibration: str | None, port: int) -> None:
    """Serve the analog side of an emulated board until Ctrl-C."""
    try:
        server = BridgeServer(load_board(board_name), seed, calibration, port)
    except (ChipError, OSError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    with server:
        click.echo(f"bridge listening on {server.host}:{server.port}", err=False)
        sys.stdout.flush()
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()


if __name__ == "__main__":
    main()
