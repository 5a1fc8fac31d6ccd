"""The compiled small-array step (`neuroflow_hil/native/fgt_kernel.c`, reached through the
extension module `fgt_module.c`) and the layout of its state.

`FloatingGateArray` uses it when the extension loads and the array is small; `State` mirrors
the C struct `fgt_state` field by field, laid out once over the array's numpy buffers, and
every call takes its address.
"""

from __future__ import annotations

import ctypes
from types import ModuleType

from neuroflow_hil import native

NAME = "fgt_module"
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
        ("log_width", _F), ("scale", _F), ("scale_pos", _F), ("inv_ss", _F),
        ("alpha", _F), ("rs", _F), ("floor_a_per_v", _F), ("ret_loss", _F),
        ("wear_per_decade", _F), ("q0", _F),
        ("coupling", _P), ("log_rate", _P), ("log_rate_pos", _P), ("vt0_minus", _P),
        ("k_ss_alpha", _P), ("x_prog", _P), ("moved_v", _P), ("wear", _P), ("c", _P),
        ("log_ck", _P), ("c_pos", _P), ("log_ck_pos", _P), ("t_prog", _P),
        ("noise", _P), ("offsets", _P),
        ("amps", _P), ("widths", _P), ("vgs", _P), ("shift", _P),
    ]


def module() -> ModuleType | None:
    """The kernel's extension module (built on first use), or None (no compiler, no Python C
    headers, or disabled)."""
    return native.extension(NAME)


def status() -> str:
    """"native" or "python (<why>)"."""
    module()
    return native.status(NAME)
