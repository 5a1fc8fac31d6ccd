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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from neuroflow_hil.driver.boards import Board, load_board
from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.firmware.analog_model import AnalogBoard, BridgeProtocolError
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.physics.fgt import FloatingGateArray

log = logging.getLogger(__name__)

(OP_HELLO, OP_SPI_WRITE, OP_SPI_XFER, OP_GPIO_SET, OP_GPIO_GET, OP_SKIP, OP_SYNC,
 OP_SPI_READ, OP_SPI_WRITES, OP_READS) = range(10)
MAGIC = b"NFAB"
VERSION = 5


def _varint(buf: bytes, at: int, end: int) -> tuple[int, int]:
    """An unsigned LEB128 at buf[at:]: (value, index after it), or (0, -1) if it goes on past
    `end` (the rest is in the next chunk)."""
    value, shift = 0, 0
    while at < end:
        b = buf[at]
        at += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, at
        shift += 7
        if shift > 63:
            raise BridgeProtocolError("time delta varint longer than 64 bits")
    return 0, -1


@dataclass
class Traffic:
    """What crossed the bridge since it started (benchmarks take it per frame)."""

    frames_in: int = 0
    answers_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    receives: int = 0
    sends: int = 0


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
        self.resyncs = 0
        #: traffic since start, for benchmarks: frames from the firmware, answer frames back,
        #: bytes each way, receive and send calls
        self.traffic = Traffic()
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
            try:
                self.serve_one(conn)
            finally:
                self._conn = None

    def serve_one(self, conn: Any) -> None:
        """Serve one firmware on `conn` (anything with `recv`, `sendall` and `close`) until it
        hangs up, then close it; an error is logged and kept in `errors`, not raised: the
        thread this runs in must not die silently."""
        self.connections += 1
        try:
            self.serve_connection(conn)
        except Exception as exc:  # noqa: BLE001
            if not self._stop.is_set():
                self.errors.append(f"{type(exc).__name__}: {exc}")
                log.error("analog bridge: %s", exc)
        finally:
            conn.close()

    def serve_connection(self, conn: socket.socket) -> None:
        """Answer frames until the firmware hangs up.

        The answers to a batch of reads go out in one send just before the next receive."""
        feed = self.session().feed
        traffic = self.traffic
        while True:
            chunk = conn.recv(65536)
            if not chunk:
                return
            traffic.receives += 1
            out = feed(chunk)
            if out:
                conn.sendall(out)
                traffic.sends += 1

    def session(self) -> BridgeSession:
        """A parser for one firmware's stream, fed bytes as they come (`feed` returns the
        answers to every complete frame so far); `serve_connection` runs one on a socket,
        `neuroflow_hil.firmware.host_inproc` calls it from the firmware's own process."""
        return BridgeSession(self)

    def _reads(self, tag: int, payload: bytes, t_ns: int) -> bytes:
        """A READS frame: each item read in order at `t_ns`. One answer frame per SPI item,
        led by the levels of the GPIO_GET items before it (a last frame for levels after the
        last SPI item), so that the firmware sees a lost byte at the next frame's header."""
        board = self.board_model
        out = bytearray()
        levels = bytearray()
        i, n = 0, len(payload)
        try:
            while i < n:
                item = payload[i]
                op, dev = item >> 4, item & 0x0F
                if op == OP_GPIO_GET:
                    levels.append(board.gpio_get(dev, t_ns))
                    i += 1
                    continue
                if op == OP_SPI_READ:
                    miso = board.spi(dev, bytes(payload[i + 1]), t_ns)
                    i += 2
                elif op == OP_SPI_XFER:
                    k = payload[i + 1]
                    if i + 2 + k > n:
                        raise IndexError
                    miso = board.spi(dev, payload[i + 2 : i + 2 + k], t_ns)
                    i += 2 + k
                else:
                    raise BridgeProtocolError(f"READS item with op {op}")
                if len(levels) + len(miso) > 255:
                    raise BridgeProtocolError("READS answer frame over 255 bytes")
                out += bytes((tag, len(levels) + len(miso)))
                out += levels
                out += miso
                levels.clear()
                self.traffic.answers_out += 1
        except IndexError:
            raise BridgeProtocolError("READS item cut short") from None
        if levels:
            out += bytes((tag, len(levels)))
            out += levels
            self.traffic.answers_out += 1
        return out

    def _rare(self, op: int, tag: int, payload: bytes, t_ns: int, out: bytearray) -> None:
        board = self.board_model
        n = len(payload)
        if op in (OP_SPI_XFER, OP_GPIO_GET, OP_SPI_READ, OP_HELLO, OP_SYNC):
            self.traffic.answers_out += 1
        if op == OP_SPI_XFER:
            miso = board.spi(tag & 0x0F, payload, t_ns)
            out += bytes((tag, len(miso)))
            out += miso
        elif op == OP_GPIO_GET:
            out += bytes((tag, 1, board.gpio_get(tag & 0x0F, t_ns)))
        elif op == OP_SPI_READ:
            if n != 1:
                raise BridgeProtocolError("SPI_READ payload must be 1 byte (the length)")
            miso = board.spi(tag & 0x0F, bytes(payload[0]), t_ns)
            out += bytes((tag, len(miso)))
            out += miso
        elif op == OP_SKIP:
            if n != 8:
                raise BridgeProtocolError("SKIP payload must be 8 bytes")
            board.skip(struct.unpack("<Q", payload)[0], t_ns)
        elif op in (OP_HELLO, OP_SYNC):
            if payload[:4] != MAGIC:
                raise BridgeProtocolError(f"HELLO without magic: {payload!r}")
            version = int.from_bytes(payload[4:6], "little")
            if version != VERSION:
                raise BridgeProtocolError(
                    f"firmware speaks bridge version {version}, this bridge {VERSION}"
                )
            if op == OP_HELLO:
                board.hello(t_ns)
            else:
                self.resyncs += 1  # the firmware lost step; its answer marks the place
            out += bytes((tag, 7)) + MAGIC + struct.pack("<HB", VERSION, board.n)
        else:
            raise BridgeProtocolError(f"unknown bridge op {op}")


class BridgeSession:
    """The incremental frame parser of one firmware connection (see `BridgeServer.session`)."""

    def __init__(self, server: BridgeServer) -> None:
        self.server = server
        self._buf = b""
        self._t_ns = 0

    def feed(self, chunk: bytes) -> bytes:
        """Handle every complete frame in what has come so far; the answers, in order.

        The per-frame path is kept lean (a pulse-and-read is a handful of frames): frames are
        parsed from one buffer with local variables."""
        server = self.server
        board = server.board_model  # its handlers are looked up per frame: tests may wrap them
        traffic = server.traffic
        traffic.bytes_in += len(chunk)
        buf = self._buf + chunk if self._buf else chunk
        out = bytearray()
        pos = 0
        t_ns = self._t_ns
        frames = 0
        end = len(buf)
        while end - pos >= 3:  # a frame: tag, len, varint dt (1..10 bytes), payload
            n = buf[pos + 1]
            b = buf[pos + 2]
            if b < 0x80:  # the usual one-byte time step
                start = pos + 3
                dt = b
            else:
                dt, start = _varint(buf, pos + 2, end)
                if start < 0:
                    break  # the varint goes on in the next chunk
            if start + n > end:
                break
            tag = buf[pos]
            payload = buf[start : start + n]
            pos = start + n
            t_ns += dt
            frames += 1
            op = tag >> 4
            if op == OP_SPI_WRITES:
                board.spi_words(tag & 0x0F, payload, t_ns)
            elif op == OP_READS:
                out += server._reads(tag, payload, t_ns)
            elif op == OP_SPI_WRITE:
                board.spi(tag & 0x0F, payload, t_ns)
            elif op == OP_GPIO_SET:
                if n != 1:
                    raise BridgeProtocolError("GPIO_SET payload must be 1 byte")
                board.gpio_set(tag & 0x0F, payload[0], t_ns)
            else:
                server._rare(op, tag, payload, t_ns, out)
        self._buf = buf[pos:] if pos < end else b""
        self._t_ns = t_ns
        traffic.frames_in += frames
        traffic.bytes_out += len(out)
        return bytes(out)


def chip_options(command: Callable) -> Callable:
    """The simulated chip's command-line options (board, seed, calibration), shared by every
    way of starting a bridge."""
    for option in reversed((
        click.option("--board", "board_name", default="qemu-mps2", show_default=True,
                     help="board name or file whose analog parts to emulate"),
        click.option("--seed", default=0, show_default=True, help="seed of the simulated chip"),
        click.option("--calibration", type=click.Path(dir_okay=False), default=None,
                     help="calibration TOML (default: the packaged calibration)"),
    )):
        command = option(command)
    return command


@click.command()
@chip_options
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
