"""neuroflow-hil: driver, firmware host side and vision loop for a floating-gate synaptic
transistor array that marks where a scene changed."""

from neuroflow_hil.driver.chip import Chip, ChipInfo
from neuroflow_hil.driver.errors import (
    BackendNotFoundError,
    ChipClosedError,
    ChipError,
    ConfigError,
    LimitError,
)
from neuroflow_hil.driver.registry import open_chip

__version__ = "0.2.0"

__all__ = [
    "BackendNotFoundError",
    "Chip",
    "ChipClosedError",
    "ChipError",
    "ChipInfo",
    "ConfigError",
    "LimitError",
    "__version__",
    "open_chip",
]
