"""Files the commands write: the check every output path gets before any work is done, and a
write that never leaves half a file under the final name."""

from __future__ import annotations

import os
from collections.abc import Collection
from pathlib import Path

from neuroflow_hil.driver.errors import ConfigError


def output_path(out: str | Path, suffixes: Collection[str], what: str) -> Path:
    """`out` as a Path, if it ends in one of `suffixes` and its folder exists (else one
    ConfigError naming `what` the file is for)."""
    path = Path(out)
    if path.suffix.lower() not in suffixes:
        raise ConfigError(f"{what} file must end in {', '.join(suffixes)}, got {path.name!r}")
    if not path.parent.is_dir():
        raise ConfigError(f"folder does not exist: {path.parent}")
    return path


def write_atomically(path: Path, data: str | bytes) -> None:
    """Write to a temporary file beside `path`, then rename: a crash leaves the old file or the
    new one, never half of one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
