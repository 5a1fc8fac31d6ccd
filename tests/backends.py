"""Chip URLs the conformance suite runs against.

Each provider is a context manager that yields a URL (starting and stopping whatever process
the backend needs: firmware on a pty, firmware under QEMU, a simulated instrument). A backend
issue adds its provider here; `test_conformance.py` then runs unchanged against it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager


@contextlib.contextmanager
def sim_provider() -> Iterator[str]:
    yield "sim://?seed=7"


@contextlib.contextmanager
def visa_b1500_provider() -> Iterator[str]:
    """The simulated B1500A on a free local port, wired to one simulated device."""
    from neuroflow_hil.backends.sim import SimChip
    from neuroflow_hil.instruments.b1500.server import B1500Server
    from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500

    chip = SimChip("sim://?seed=7&rows=1&cols=1", seed=7, rows=1, cols=1)
    with B1500Server(SimulatedB1500(chip)) as server:
        yield f"visa://{server.resource}"


@contextlib.contextmanager
def visa_b1500_matrix_provider() -> Iterator[str]:
    """The simulated B1500A and B2201A switch matrix routing a simulated 4x4 array."""
    from neuroflow_hil.backends.sim import SimChip
    from neuroflow_hil.instruments.b1500.server import B1500Server
    from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500
    from neuroflow_hil.instruments.b2200.simulator import SimulatedB2201

    analyzer = SimulatedB1500(SimChip("sim://?seed=7", seed=7))
    with B1500Server(analyzer) as b1500, B1500Server(SimulatedB2201(analyzer)) as matrix:
        yield f"visa://{b1500.resource}?matrix={matrix.resource}&rows=4&cols=4"


@contextlib.contextmanager
def mcu_pty_provider() -> Iterator[str]:
    """The host-port firmware on a pty, its analog side answered by the simulated chip."""
    from neuroflow_hil.firmware.emulate import emulated_board

    with emulated_board(kind="host", seed=7) as path:
        yield path if "://" in path else f"serial://{path}"


@contextlib.contextmanager
def mcu_pty_inproc_provider() -> Iterator[str]:
    """The host-port firmware on a pty with the analog bridge inside its own process."""
    from neuroflow_hil.firmware.emulate import emulation

    with emulation(kind="host", seed=7, bridge_inproc=True) as em:
        yield f"serial://{em.url}"


@contextlib.contextmanager
def mcu_qemu_provider() -> Iterator[str]:
    """The firmware under QEMU (mps2-an385) over TCP, analog side bridged to the simulated chip."""
    from neuroflow_hil.firmware.emulate import emulated_board

    with emulated_board(kind="qemu", seed=7) as url:
        yield url


@contextlib.contextmanager
def mcu_qemu_eth_provider() -> Iterator[str]:
    """The firmware under QEMU over the emulated Ethernet link, the bridge on semihosting pipes."""
    from neuroflow_hil.firmware.emulate import emulated_board

    with emulated_board(kind="qemu", seed=7, link="eth") as url:
        yield url


PROVIDERS: dict[str, Callable[[], AbstractContextManager[str]]] = {
    "sim": sim_provider,
    "visa-b1500": visa_b1500_provider,
    "visa-b1500-matrix": visa_b1500_matrix_provider,
    "mcu-pty": mcu_pty_provider,
    "mcu-pty-inproc": mcu_pty_inproc_provider,
    "mcu-qemu": mcu_qemu_provider,
    "mcu-qemu-eth": mcu_qemu_eth_provider,
}
