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


PROVIDERS: dict[str, Callable[[], AbstractContextManager[str]]] = {
    "sim": sim_provider,
    "visa-b1500": visa_b1500_provider,
}
