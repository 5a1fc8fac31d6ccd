"""Board descriptions (`boards/*.toml`): the one source of truth for array shape and limits.

The firmware's board header is generated from the same files, so the host and the MCU refuse
the same requests.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from neuroflow_hil.driver.board_hw import Hardware, has_hardware, parse_hardware
from neuroflow_hil.driver.errors import ConfigError

DEFAULT_BOARD = "sim"


@dataclass(frozen=True)
class Limits:
    """Safety limits every path that drives a gate must respect."""

    vgs_max_abs_v: float
    pulse_width_min_s: float
    pulse_width_max_s: float
    vds_min_v: float
    vds_max_v: float
    read_vgs_max_abs_v: float
    compliance_a: float
    duty_cycle_max: float
    watchdog_timeout_s: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Board:
    """A parsed board file. `raw` keeps every table so firmware tooling can read its sections."""

    name: str
    description: str
    rows: int
    cols: int
    limits: Limits
    path: Path | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    #: MCU, channel map, DAC/ADC/TIA tables of boards with analog hardware (None for `sim`)
    hardware: Hardware | None = field(default=None, repr=False, compare=False)


_LIMIT_FIELDS: dict[str, tuple[float, float]] = {
    # field: (lowest, highest) value a board file may state
    "vgs_max_abs_v": (0.0, 40.0),
    "pulse_width_min_s": (1e-9, 10.0),
    "pulse_width_max_s": (1e-9, 100.0),
    "vds_min_v": (-10.0, 10.0),
    "vds_max_v": (-10.0, 10.0),
    "read_vgs_max_abs_v": (0.0, 40.0),
    "compliance_a": (1e-12, 1.0),
    "duty_cycle_max": (1e-6, 1.0),
    "watchdog_timeout_s": (1e-3, 60.0),
}


def board_dirs() -> list[Path]:
    """Where named boards are looked up: the installed package data, then the source tree."""
    here = Path(__file__).resolve().parent.parent
    return [here / "_boards", here.parent / "boards"]


def find_board_file(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"board file not found: {p}")
        return p
    for d in board_dirs():
        cand = d / f"{name_or_path}.toml"
        if cand.is_file():
            return cand
    known = sorted({f.stem for d in board_dirs() if d.is_dir() for f in d.glob("*.toml")})
    raise ConfigError(f"unknown board {name_or_path!r}; known boards: {', '.join(known)}")


def _number(table: dict[str, Any], key: str, where: str) -> float:
    if key not in table:
        raise ConfigError(f"{where}: missing field '{key}'")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: field '{key}' must be a number, got {value!r}")
    return float(value)


def parse_board(data: dict[str, Any], path: Path | None = None) -> Board:
    where = str(path) if path else "board"
    board_t = data.get("board")
    if not isinstance(board_t, dict):
        raise ConfigError(f"{where}: missing table [board]")
    limits_t = data.get("limits")
    if not isinstance(limits_t, dict):
        raise ConfigError(f"{where}: missing table [limits]")
    name = board_t.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}: field 'board.name' must be a non-empty string")
    shape = []
    for key in ("rows", "cols"):
        v = board_t.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1024:
            raise ConfigError(f"{where}: field 'board.{key}' must be an integer 1..1024, got {v!r}")
        shape.append(v)
    values = {}
    for key, (lo, hi) in _LIMIT_FIELDS.items():
        v = _number(limits_t, key, f"{where} [limits]")
        if not lo <= v <= hi:
            raise ConfigError(f"{where}: field 'limits.{key}' = {v} is outside {lo}..{hi}")
        values[key] = v
    limits = Limits(**values)
    if limits.pulse_width_min_s > limits.pulse_width_max_s:
        raise ConfigError(f"{where}: 'limits.pulse_width_min_s' exceeds 'limits.pulse_width_max_s'")
    if limits.vds_min_v > limits.vds_max_v:
        raise ConfigError(f"{where}: 'limits.vds_min_v' exceeds 'limits.vds_max_v'")
    hardware = parse_hardware(data, where, shape[0], shape[1], limits) if has_hardware(data) else None
    return Board(
        name=name,
        description=str(board_t.get("description", "")),
        rows=shape[0],
        cols=shape[1],
        limits=limits,
        path=path,
        raw=data,
        hardware=hardware,
    )


def load_board(name_or_path: str | Path = DEFAULT_BOARD) -> Board:
    """Load a board by name (`sim`, `neuroflow-r1`, ...) or by path to a TOML file."""
    path = find_board_file(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_board(data, path)
