"""`KEY=VALUE,...` settings from the command line onto a settings dataclass (`--encoder`,
`--cues`): each value converted to its field's type, every mistake a one-line ConfigError."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from neuroflow_hil.driver.errors import ConfigError

_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def _convert(field: dataclasses.Field, current: Any, value: str, what: str) -> Any:
    text = value.strip()
    if text.lower() == "none" and "None" in str(field.type):
        return None
    if isinstance(current, bool):
        if text.lower() in _TRUE + _FALSE:
            return text.lower() in _TRUE
        raise ConfigError(f"{what} setting {field.name} must be true or false, got {value!r}")
    if isinstance(current, str):
        return text
    try:
        if isinstance(current, int):
            return int(text)
        return float(text)
    except ValueError:
        kind = "an integer" if isinstance(current, int) else "a number"
        raise ConfigError(f"{what} setting {field.name} must be {kind}, got {value!r}") from None


def parse_settings(defaults: Any, text: str, what: str) -> dict[str, Any]:
    """`"k=v,k2=v2"` -> {field: value} for the dataclass instance `defaults` (the fields not
    named keep their values); `what` names the settings in error messages."""
    fields = {f.name: f for f in dataclasses.fields(defaults)}
    changes: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in fields:
            raise ConfigError(f"{what} setting {item!r} is not KEY=VALUE with KEY one of "
                              + ", ".join(fields))
        changes[key] = _convert(fields[key], getattr(defaults, key), value, what)
    dataclasses.replace(defaults, **changes)  # the dataclass checks its ranges
    return changes


def check_range(what: str, name: str, value: float, lo: float | None = None,
                hi: float | None = None, lo_open: bool = False) -> None:
    """A one-line ConfigError unless `value` is finite and within [lo, hi] (lo excluded with
    `lo_open`); for the settings dataclasses' `__post_init__`."""
    if not math.isfinite(value):
        raise ConfigError(f"{what} setting {name} must be a finite number, got {value!r}")
    low = lo is not None and (value <= lo if lo_open else value < lo)
    if not (low or (hi is not None and value > hi)):
        return
    if hi is not None:
        span = f"between {lo:g} and {hi:g}" if lo is not None else f"at most {hi:g}"
    elif lo == 0:
        span = "positive" if lo_open else "non-negative"
    else:
        span = f"{'above' if lo_open else 'at least'} {lo:g}"
    raise ConfigError(f"{what} setting {name} must be {span}, got {value!r}")
