"""`neuroflow-hil firmware build|test|emulate|header` — the board firmware, from a source checkout
or from the sources the installed package carries."""

from __future__ import annotations

import signal
import subprocess
import threading
from pathlib import Path

import click

from neuroflow_hil.driver.boards import find_board_file
from neuroflow_hil.driver.errors import ChipError
from neuroflow_hil.firmware import boardgen
from neuroflow_hil.firmware.emulate import (
    CPUS,
    KINDS,
    LINKS,
    build,
    build_root,
    emulation,
    firmware_dir,
    make_variables,
)

PORTS = ("qemu-mps2", "stm32g4", "host")


@click.group()
def firmware() -> None:
    """Build, test and emulate the board firmware."""


@firmware.command("build")
@click.option("--port", "ports", type=click.Choice(PORTS), multiple=True,
              help="port to build (default: qemu-mps2 and stm32g4)")
@click.option("--cpu", type=click.Choice(sorted(CPUS)), default="cortex-m3", show_default=True,
              help="Cortex-M core of the qemu-mps2 image")
@click.option("--board", default=None,
              help="board name or TOML file to generate the header from (default: the port's)")
def build_cmd(ports: tuple[str, ...], cpu: str, board: str | None) -> None:
    """Build firmware images and print their sizes."""
    for port in ports or ("qemu-mps2", "stm32g4"):
        elf = build(port, cpu, quiet=False, board=board)
        click.echo(f"{port}: {elf}")
        if port != "host":
            size = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True,
                                  text=True)
            click.echo(size.stdout.rstrip())


def _make(args: list[str]) -> None:
    if subprocess.run(args).returncode != 0:
        raise ChipError(f"'{' '.join(args)}' failed")


@firmware.command("test")
@click.option("--target", "targets", type=click.Choice(["host", "qemu"]), multiple=True,
              help="where to run the core unit tests (default: both)")
@click.option("--cpu", type=click.Choice(sorted(CPUS)), default="cortex-m3", show_default=True)
def test_cmd(targets: tuple[str, ...], cpu: str) -> None:
    """Run the firmware core's C unit tests on the host and on the emulated Cortex-M."""
    fw = firmware_dir()
    root = build_root(fw)
    for target in targets or ("host", "qemu"):
        if target == "host":
            _make(["make", "-C", str(fw), "test",
                   *make_variables(find_board_file("qemu-mps2"), root)])
        else:
            _make(["make", "-C", str(fw / "ports" / "qemu-mps2"), f"CPU={cpu}", "test",
                   *make_variables(find_board_file("qemu-mps2"), root / f"qemu-mps2-{cpu}")])
    click.echo("firmware tests passed")


@firmware.command("emulate")
@click.option("--kind", type=click.Choice(KINDS), default="qemu", show_default=True,
              help="firmware under QEMU, or the host port on a pty")
@click.option("--seed", default=0, show_default=True, help="seed of the simulated chip")
@click.option("--calibration", type=click.Path(dir_okay=False, exists=True), default=None,
              help="calibration TOML for the simulated chip")
@click.option("--cpu", type=click.Choice(sorted(CPUS)), default="cortex-m3", show_default=True)
@click.option("--board", default="qemu-mps2", show_default=True,
              help="board name or TOML file: the firmware's header and the emulated parts")
@click.option("--link", type=click.Choice(LINKS), default="uart", show_default=True,
              help="qemu only: eth puts the host link on the emulated Ethernet controller "
                   "(qemu-eth:// URL on a Unix socket, ~10x faster than the UART; eth-tcp: on "
                   "127.0.0.1:PORT) and the bridge on pipes")
@click.option("--bridge-inproc", is_flag=True,
              help="host only: the analog bridge inside the firmware's process (fastest)")
def emulate_cmd(
    kind: str, seed: int, calibration: str | None, cpu: str, board: str, link: str,
    bridge_inproc: bool,
) -> None:
    """Run an emulated board until Ctrl-C and print the chip URL to connect to."""
    # Stop cleanly on Ctrl-C and on `kill`, also when started in the background (where the
    # shell leaves SIGINT ignored).
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)
    with emulation(kind, seed=seed, calibration=calibration, cpu=cpu, board=board,
                   link=link, bridge_inproc=bridge_inproc) as em:
        click.echo(em.url)
        click.echo(f"emulated board running ({kind}, seed {seed}); try: "
                   f"neuroflow-hil info --chip {em.url}   (Ctrl-C stops it)", err=True)
        threading.Event().wait()


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@firmware.command("header")
@click.argument("board")
@click.option("-o", "--out", type=click.Path(dir_okay=False), default=None,
              help="write here instead of printing")
def header_cmd(board: str, out: str | None) -> None:
    """Generate the firmware board header (board.h) from a board file."""
    if out is None:
        from neuroflow_hil.driver.boards import load_board

        click.echo(boardgen.render_header(load_board(board)), nl=False)
    else:
        click.echo(str(boardgen.write_header(board, Path(out))))
