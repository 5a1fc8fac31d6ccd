"""Whether a process the tests started (or had started) is still running."""

from __future__ import annotations

import time
from pathlib import Path


def alive(pid: int) -> bool:
    """Running, and not a zombie waiting for its parent (a zombie still answers kill(0))."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(") ", 1)[1][0] != "Z"


def wait_gone(pid: int, limit_s: float = 30.0) -> bool:
    """True once `pid` is gone, False if it still runs after `limit_s`."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if not alive(pid):
            return True
        time.sleep(0.05)
    return False
