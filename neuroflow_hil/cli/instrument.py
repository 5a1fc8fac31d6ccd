"""`neuroflow-hil instrument serve b1500 [--port P] [--chip URL] [--cell I,J] [--matrix P]`.

Starts the simulated Keysight B1500A on a local TCP socket, wired to one device of a simulated
chip (or, with `--matrix`, to all of them through a simulated B2201A switch matrix), prints
the VISA resource string(s) on stdout (and the matching `visa://` chip URL on stderr) and
serves until stopped with Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import signal
import sys
import threading

import click

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip

KINDS = ("b1500",)
#: How often the server looks whether a stop signal came (s).
STOP_POLL_S = 0.2


def _parse_cell(raw: str) -> tuple[int, int]:
    try:
        i, j = (int(s) for s in raw.split(","))
    except ValueError:
        raise ConfigError(f"--cell must be ROW,COL (e.g. 0,0), got {raw!r}") from None
    return i, j


@click.group()
def instrument() -> None:
    """Simulated bench instruments for CI and development."""


@instrument.command()
@click.argument("kind", type=click.Choice(KINDS))
@click.option("--port", type=click.IntRange(0, 65535), default=5025, show_default=True,
              help="TCP port (0 = any free port).")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on.")
@click.option("--chip", "chip_url", default="sim://?rows=1&cols=1", show_default=True,
              help="Simulated chip (sim:// URL) whose device the SMUs are wired to.")
@click.option("--cell", default="0,0", show_default=True, help="Wired device ROW,COL.")
@click.option("--no-spgu", is_flag=True, help="Leave the B1525A SPGU out of the mainframe.")
@click.option("--matrix", "matrix_port", type=click.IntRange(0, 65535), default=None,
              help="Also serve a B2201A switch matrix on this port (0 = any free port) that "
                   "routes every device of the chip to the analyzer; --cell is then unused.")
@click.option("--log", "log_commands", is_flag=True,
              help="Print every command received and its reply on stderr.")
def serve(
    kind: str, port: int, host: str, chip_url: str, cell: str, no_spgu: bool,
    matrix_port: int | None, log_commands: bool,
) -> None:
    """Serve a simulated instrument until stopped."""
    from neuroflow_hil.instruments.b1500.server import B1500Server
    from neuroflow_hil.instruments.b1500.simulator import DEFAULT_MODULES, SimulatedB1500
    from neuroflow_hil.instruments.b2200.simulator import SimulatedB2201

    chip = open_chip(chip_url)
    if not isinstance(chip, SimChip):
        chip.close()
        raise ConfigError(f"--chip must be a simulated chip (sim://...), got {chip_url!r}")
    wired = _parse_cell(cell)
    if not (0 <= wired[0] < chip.shape[0] and 0 <= wired[1] < chip.shape[1]):
        raise ConfigError(f"--cell {cell} is outside the {chip.shape[0]}x{chip.shape[1]} chip")
    modules = tuple(m for m in DEFAULT_MODULES if not (no_spgu and m == "B1525A"))
    sim = SimulatedB1500(chip, wired, modules, spgu=None if no_spgu else 501)
    matrix = SimulatedB2201(sim) if matrix_port is not None else None
    def _logger(name: str):  # noqa: ANN202 - a small closure
        def log(line: str, reply: str | None) -> None:
            click.echo(f"{name} << {line}" + (f"\n{name} >> {reply}" if reply is not None else ""),
                       err=True)
        return log if log_commands else None

    try:
        server = B1500Server(sim, host, port, _logger("B1500A"))
        mserver = (B1500Server(matrix, host, matrix_port or 0, _logger("B2201A"))
                   if matrix is not None else None)
    except OSError as exc:
        raise ConfigError(f"cannot listen on {host}: {exc.strerror or exc}") from None

    # Ctrl-C and SIGTERM only set an event that this thread waits for. Python runs signal
    # handlers in the main thread alone, so a stop never lands as an exception inside a
    # thread start or a request, where socketserver would swallow it; and the wait wakes
    # every STOP_POLL_S, so a signal that the kernel gave to another thread of the process
    # (the numerical libraries' workers, which block nothing) is still seen. Installing the
    # handler also undoes the "ignore" a shell gives a background job.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    server.start()
    url = f"visa://{server.resource}"
    if mserver is not None:
        mserver.start()
        url += f"?matrix={mserver.resource}&rows={chip.shape[0]}&cols={chip.shape[1]}"
    # the chip URL first: a client may connect, and the log show its commands, as soon as it
    # has read a resource string
    click.echo(f"chip URL: {url}", err=True)
    click.echo(server.resource)
    if mserver is not None:
        click.echo(mserver.resource)
    sys.stdout.flush()
    try:
        while not stop.wait(STOP_POLL_S):
            pass
        click.echo("stopped", err=True)
    finally:
        server.stop()
        if mserver is not None:
            mserver.stop()
