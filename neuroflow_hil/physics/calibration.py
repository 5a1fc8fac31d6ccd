"""Calibration files: the simulated chip's physical parameters, in TOML.

The default calibration ships with the package and reproduces the paper's Fig. 2 targets;
`neuroflow-hil calibrate` writes new ones fitted to measured runs.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import tomli_w

from neuroflow_hil.driver.errors import ConfigError

DEFAULT_CALIBRATION = Path(__file__).with_name("default_calibration.toml")


@dataclass(frozen=True)
class Programming:
    """Charge moved onto the floating gate by a gate pulse: tunnelling through the h-BN, driven
    by the potential the floating gate is left at (physics/fgt.py)."""

    coupling_ratio: float  # alpha_G = C_CG / C_T: the share of V_gs that reaches the floating gate
    tunnel_scale_v: float  # holes: the rate grows e-fold per this many V of |V_fg|
    tunnel_scale_pos_v: float  # electrons (V_fg > 0): the same, through their own barrier
    rate_ref_per_s: float  # hole rate of the threshold shift (V/s per V) at |V_fg| = rate_ref_v
    rate_ref_v: float  # reference floating-gate potential (V across the tunnel layer)
    rate_pos_scale: float  # electron rate relative to the hole rate at |V_fg| = rate_ref_v


@dataclass(frozen=True)
class Transfer:
    """Drain current as a smooth sub-/above-threshold function of V_gs - V_t."""

    vt_neutral_v: float  # threshold of an uncharged floating gate
    k_a_per_v: float  # current prefactor (A / V^(1+alpha) at V_ds = 1 V)
    ss_v: float  # softplus scale: subthreshold swing is ss_v * ln(10) / alpha per decade
    alpha: float  # above-threshold power law exponent
    series_resistance_ohm: float  # contacts; caps the on current
    floor_a_per_v: float  # off-state leakage per volt of V_ds
    read_time_s: float  # how long a read holds its gate bias (read disturb)


@dataclass(frozen=True)
class Retention:
    loss_per_decade: float  # fraction of stored shift lost per decade of time
    t0_s: float


@dataclass(frozen=True)
class Endurance:
    wear_per_decade: float  # coupling fraction lost per decade of moved charge (trapped charge)
    q0_v: float  # cumulative |threshold shift| (V) at which wear starts to show


@dataclass(frozen=True)
class Variation:
    """Device-to-device spread, drawn once per device from the seed."""

    vt_sigma_v: float
    rate_sigma_log: float
    coupling_sigma_rel: float
    k_sigma_log: float


@dataclass(frozen=True)
class Noise:
    """Cycle-to-cycle and read noise, drawn per operation."""

    rate_sigma_log: float
    target_sigma_v: float
    read_sigma_rel: float
    read_floor_a: float


@dataclass(frozen=True)
class Calibration:
    name: str
    description: str
    programming: Programming
    transfer: Transfer
    retention: Retention
    endurance: Endurance
    variation: Variation
    noise: Noise

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_params(self, **sections: dict[str, float]) -> Calibration:
        """A copy with some parameters changed: `cal.with_params(transfer={"ss_v": 1.2})`."""
        changes: dict[str, Any] = {}
        for section, values in sections.items():
            current = getattr(self, section)
            changes[section] = replace(current, **values)
        return replace(self, **changes)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(tomli_w.dumps(self.to_dict()))


_SECTIONS = {
    "programming": Programming,
    "transfer": Transfer,
    "retention": Retention,
    "endurance": Endurance,
    "variation": Variation,
    "noise": Noise,
}


def parse_calibration(data: dict[str, Any], where: str = "calibration") -> Calibration:
    parsed: dict[str, Any] = {}
    for section, cls in _SECTIONS.items():
        table = data.get(section)
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: missing table [{section}]")
        values = {}
        for f in fields(cls):
            if f.name not in table:
                raise ConfigError(f"{where}: missing field '{section}.{f.name}'")
            v = table[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: field '{section}.{f.name}' must be a number, got {v!r}")
            values[f.name] = float(v)
        unknown = set(table) - {f.name for f in fields(cls)}
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) in [{section}]: {', '.join(sorted(unknown))}")
        parsed[section] = cls(**values)
    t, p = parsed["transfer"], parsed["programming"]
    for label, value in (
        ("transfer.ss_v", t.ss_v),
        ("transfer.alpha", t.alpha),
        ("transfer.k_a_per_v", t.k_a_per_v),
        ("programming.coupling_ratio", p.coupling_ratio),
        ("programming.tunnel_scale_v", p.tunnel_scale_v),
        ("programming.tunnel_scale_pos_v", p.tunnel_scale_pos_v),
        ("programming.rate_pos_scale", p.rate_pos_scale),
        ("programming.rate_ref_per_s", p.rate_ref_per_s),
        ("programming.rate_ref_v", p.rate_ref_v),
        ("retention.t0_s", parsed["retention"].t0_s),
        ("endurance.q0_v", parsed["endurance"].q0_v),
    ):
        if not value > 0:
            raise ConfigError(f"{where}: field '{label}' must be positive, got {value}")
    if not p.coupling_ratio <= 1.0:
        raise ConfigError(f"{where}: field 'programming.coupling_ratio' must be at most 1, "
                          f"got {p.coupling_ratio}")
    return Calibration(
        name=str(data.get("name", Path(where).stem)),
        description=str(data.get("description", "")),
        **parsed,
    )


def load_calibration(path: str | Path | None = None) -> Calibration:
    p = Path(path) if path else DEFAULT_CALIBRATION
    if not p.is_file():
        raise ConfigError(f"calibration file not found: {p}")
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return parse_calibration(data, str(p))
