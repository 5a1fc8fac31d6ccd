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


PROVIDERS: dict[str, Callable[[], AbstractContextManager[str]]] = {
    "sim": sim_provider,
}
