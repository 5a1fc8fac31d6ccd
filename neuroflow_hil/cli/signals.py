"""Stopping a long-running command (a served instrument, an emulated board) with Ctrl-C or
`kill`, also when it was started in the background, where the shell leaves SIGINT ignored and
Python then installs no KeyboardInterrupt handler of its own."""

from __future__ import annotations

import signal
from types import FrameType


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def stop_on_signals() -> None:
    """Make SIGINT and SIGTERM raise KeyboardInterrupt in the main thread."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)
