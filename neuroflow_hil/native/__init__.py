"""Compiled kernels for the per-frame hot path, built from the C files beside this module.

Right after the flow engine has had the caches, every Python step and numpy call of the cue
stage starts cold; a few compiled functions touch far less memory and code. Each kernel is one
C file here, compiled on first use with the system C compiler (`$CC`, else `cc`) into the user
cache (`$XDG_CACHE_HOME/neuroflow-hil/native`, else `~/.cache/...`; `NEUROFLOW_HIL_CACHE`
overrides), named by a hash of its source, the compiler and the flags, so an edit or another
compiler builds afresh and a stale library is never loaded. Each is a Python extension
(`extension()`: the C plus a thin wrapper taking numpy arrays through the buffer protocol; it
needs Python's C headers): right after other work, a ctypes call of the same kernel (argument
conversion, `ndarray.ctypes`) cost ~0.1 ms before the kernel itself started. Every kernel
call keeps the GIL: the calls take microseconds, and handing the GIL to another thread for
that long (the live loop's capture and recording threads) costs far more in getting it back
(see cue_module.c).

Without a compiler or the headers, or with `NEUROFLOW_HIL_NATIVE=0`, `extension()` returns
None and the callers use their Python code: the same results (the cue stage bit for bit; the
physics within float32 rounding of its transcendental functions, see physics/fgt.py).
`status()` says which is in use.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path
from types import ModuleType

_HERE = Path(__file__).resolve().parent
# No FMA contraction: the kernels must round like the Python code they replace.
CFLAGS = ("-O3", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-fno-strict-aliasing")
_modules: dict[str, ModuleType | None] = {}
_why_not: dict[str, str] = {}


def enabled() -> bool:
    """False when `NEUROFLOW_HIL_NATIVE` is 0/no/off/false."""
    return os.environ.get("NEUROFLOW_HIL_NATIVE", "1").strip().lower() not in ("0", "no", "off",
                                                                                  "false")


def cache_dir() -> Path:
    base = os.environ.get("NEUROFLOW_HIL_CACHE")
    if base:
        return Path(base).expanduser() / "native"
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return root / "neuroflow-hil" / "native"


def _compiler() -> str | None:
    cc = os.environ.get("CC", "cc")
    return shutil.which(cc) or shutil.which("gcc") or shutil.which("clang")


@functools.cache
def _compiler_id(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        return out.stdout.splitlines()[0] if out.stdout else cc
    except (OSError, subprocess.SubprocessError):
        return cc


@functools.cache
def _sources_digest() -> bytes:
    """Every C file here (a source may include another), once per process."""
    key = hashlib.sha256()
    for part in sorted((*_HERE.glob("*.c"), *_HERE.glob("*.h"))):
        key.update(part.name.encode() + part.read_bytes())
    return key.digest()


def build(name: str) -> Path:
    """Compile `<name>.c` as an extension module (if it is not cached yet) and return its
    path; raises OSError with the compiler's message when that fails."""
    source = _HERE / f"{name}.c"
    cc = _compiler()
    if cc is None:
        raise OSError("no C compiler found (set CC)")
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").exists():
        raise OSError(f"Python's C headers are missing (no Python.h in {include})")
    flags = [*CFLAGS, "-I", include]
    key = hashlib.sha256(_sources_digest())
    key.update(" ".join((_compiler_id(cc), *flags, sys.platform, sys.version)).encode())
    out = cache_dir() / f"lib{name}-{key.hexdigest()[:16]}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    # Compile to a temporary name and rename: two processes building at once both succeed.
    fd, tmp = tempfile.mkstemp(prefix=f".lib{name}-", suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        res = subprocess.run([cc, *flags, "-I", str(_HERE), "-o", tmp, str(source), "-lm"],
                             capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise OSError(f"compiling {source.name} failed: {res.stderr.strip()[-2000:]}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def extension(name: str) -> ModuleType | None:
    """`<name>.c` built and imported as the extension module `neuroflow_hil.native.<name>`
    (its init function `PyInit_<name>`), or None if it cannot be had here."""
    if not enabled():
        return None
    if name not in _modules:
        try:
            path = build(name)
            full = f"{__name__}.{name}"
            spec = importlib.util.spec_from_file_location(full, path)
            if spec is None or spec.loader is None:
                raise OSError(f"cannot load {path}")
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            _modules[name] = module
        except (OSError, ImportError) as exc:
            _modules[name] = None
            _why_not[name] = str(exc)
    return _modules[name]


def status(name: str) -> str:
    """"native" or "python (<why>)" for kernel `name`, as the last `extension(name)` found it;
    builds nothing."""
    if _modules.get(name) is not None:
        return "native"
    if not enabled():
        return "python (NEUROFLOW_HIL_NATIVE=0)"
    return f"python ({_why_not.get(name, 'not asked for yet')})"
