"""Compiled kernels for the per-frame hot path: Python extension modules built with the package.

Right after the flow engine has had the caches, every Python step and numpy call of the cue
stage starts cold; a few compiled functions touch far less memory and code. Each kernel is a
`<name>_module.c` here (the C plus a thin wrapper taking numpy arrays through the buffer
protocol); the package build compiles each into the extension module
`neuroflow_hil.native.<name>_module` (`hatch_build.py` at the top of the source tree, run by
`pip install .`, `pip install -e .` and `python -m build`), so a wheel carries them and nothing
is compiled, or written, at run time. A ctypes call of the same kernel (argument conversion,
`ndarray.ctypes`) cost ~0.1 ms right after other work before the kernel itself started. Every
kernel call keeps the GIL: the calls take microseconds, and handing the GIL to another thread
for that long (the live loop's capture and recording threads) costs far more in getting it
back (see cue_module.c).

`extension(name)` imports a kernel, or returns None, and the callers use their Python code
(the same results: the cue stage bit for bit, the physics within float32 rounding of its
transcendental functions, see physics/fgt.py), when:
- `NEUROFLOW_HIL_NATIVE=0` asks for the Python path;
- the package was built without them (`NEUROFLOW_HIL_BUILD_NATIVE=0` at build time);
- the module was built from other C sources than the ones beside it (a checkout whose C was
  edited after the last `pip install -e .`): a stale kernel is never loaded.
`status(name)` says which is in use and why.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
from pathlib import Path
from types import ModuleType

_HERE = Path(__file__).resolve().parent

#: The extension modules the package build makes, one `<name>.c` here each.
KERNELS = ("cue_module", "fgt_module", "limits_module")
#: Compiler flags beyond the build's own: no FMA contraction, so the kernels round like the
#: Python code they replace.
COMPILE_ARGS = ("-O3", "-std=c11", "-ffp-contract=off", "-fno-strict-aliasing")

_modules: dict[str, ModuleType | None] = {}
_why_not: dict[str, str] = {}


def enabled() -> bool:
    """False when `NEUROFLOW_HIL_NATIVE` is 0/no/off/false."""
    return os.environ.get("NEUROFLOW_HIL_NATIVE", "1").strip().lower() not in ("0", "no", "off",
                                                                                  "false")


def sources_digest(folder: Path = _HERE) -> str | None:
    """sha256 over every C file in `folder` (a module includes its kernel's .c), the value the
    build compiles into each module as `SOURCE_DIGEST`; None where the sources are absent."""
    parts = sorted((*folder.glob("*.c"), *folder.glob("*.h")))
    if not parts:
        return None
    key = hashlib.sha256()
    for part in parts:
        key.update(part.name.encode() + b"\0" + part.read_bytes())
    return key.hexdigest()


@functools.cache
def _digest_here() -> str | None:
    return sources_digest()


def extension(name: str) -> ModuleType | None:
    """The built extension module `neuroflow_hil.native.<name>`, or None if it is not to be
    had (see the module docstring; `status(name)` says why)."""
    if not enabled():
        return None
    if name not in _modules:
        _modules[name] = None
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ImportError as exc:
            _why_not[name] = (f"not built ({exc}); reinstall the package with a C compiler "
                              "present, e.g. pip install .")
            return None
        here = _digest_here()
        built = getattr(module, "SOURCE_DIGEST", None)
        if here is not None and built != here:
            _why_not[name] = ("built from other C sources than the ones installed beside it; "
                              "rebuild with pip install -e . (or make install)")
            return None
        _modules[name] = module
    return _modules[name]


def status(name: str) -> str:
    """"native" or "python (<why>)" for kernel `name`, as the last `extension(name)` found it."""
    if _modules.get(name) is not None:
        return "native"
    if not enabled():
        return "python (NEUROFLOW_HIL_NATIVE=0)"
    return f"python ({_why_not.get(name, 'not asked for yet')})"


def kernels() -> dict[str, str]:
    """`status` of every kernel, each asked for first: what `neuroflow-hil info` reports."""
    for name in KERNELS:
        extension(name)
    return {name: status(name) for name in KERNELS}
