"""ctypes binding of the compiled small-array step (`neuroflow_hil/native/fgt_kernel.c`).

`FloatingGateArray` uses it when the kernel loads and the array is small; the layout of
`State` mirrors the C struct `fgt_state` field by field. The frame step also comes as an
extension module (`fgt_module.c`, the same kernel) where Python's C headers are installed.
"""

from __future__ import annotations

import ctypes
from types import ModuleType

from neuroflow_hil import native

NOISY = 1
CELLS = 2  # per-cell widths (pulse) or gate biases (current) from the state's buffers

_D = ctypes.c_double
_F = ctypes.c_float
_I32 = ctypes.c_int32
_P = ctypes.c_void_p


class State(ctypes.Structure):
    _fields_ = [
        ("t_uniform", _D), ("inv_t0", _D), ("width_key", _D), ("read_time", _D),
        ("n", _I32), ("noise_next", _I32), ("pulses_since_wear", _I32),
        ("t_uniform_valid", _I32),
        ("log_width", _F), ("inv_sat", _F), ("fn", _F), ("log_pos_scale", _F), ("inv_ss", _F),
        ("alpha", _F), ("rs", _F), ("floor_a_per_v", _F), ("ret_loss", _F),
        ("wear_per_decade", _F), ("q0", _F), ("pad_", _F),
        ("window", _P), ("log_rate_ref", _P), ("vt0_minus", _P), ("k_ss_alpha", _P),
        ("x_prog", _P), ("moved_v", _P), ("wear", _P), ("window_eff", _P), ("t_prog", _P),
        ("noise", _P), ("offsets", _P),
        ("amps", _P), ("widths", _P), ("vgs", _P), ("shift", _P),
    ]


_lib: ctypes.CDLL | None = None
_bound = False


def kernel() -> ctypes.CDLL | None:
    """The loaded kernel with its signatures set, or None (no compiler, or disabled)."""
    global _lib, _bound
    if not _bound:
        _bound = True
        lib = native.library("fgt_kernel")
        if lib is not None:
            lib.fgt_pulse.restype = _D
            lib.fgt_pulse.argtypes = [_P, _D, _D, ctypes.c_int]
            lib.fgt_read.restype = _D
            lib.fgt_read.argtypes = [_P, _D, _D, _D, _D, ctypes.c_int, _P]
            lib.fgt_current.restype = None
            lib.fgt_current.argtypes = [_P, _D, _D, _D, _D, ctypes.c_int, _P]
            lib.fgt_step.restype = _D
            lib.fgt_step.argtypes = [_P, _D, _D, _D, _D, _D, ctypes.c_int, _P]
            lib.fgt_shift.restype = None
            lib.fgt_shift.argtypes = [_P, _D]
            lib.fgt_refresh_wear.restype = None
            lib.fgt_refresh_wear.argtypes = [_P]
        _lib = lib
    return _lib


def module() -> ModuleType | None:
    """The frame step as an extension module (cheaper per call than ctypes), or None (no
    Python C headers, no compiler, or disabled)."""
    return native.extension("fgt_module")


def status() -> str:
    """"native" or "python (<why>)"."""
    kernel()
    return native.status("fgt_kernel")
