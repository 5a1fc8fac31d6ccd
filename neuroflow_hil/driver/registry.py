"""Pick a backend by URL scheme, as pyserial's `serial_for_url` and python-can's interfaces do.

Backends register under the entry-point group `neuroflow_hil.backends` (name = URL scheme,
value = a `Chip` subclass), so a new backend plugs in without touching callers.
"""

from __future__ import annotations

from functools import cache
from importlib import import_module
from importlib.metadata import entry_points
from urllib.parse import parse_qs, urlsplit

from neuroflow_hil.driver.chip import Chip
from neuroflow_hil.driver.errors import BackendNotFoundError, ConfigError

ENTRY_POINT_GROUP = "neuroflow_hil.backends"

# Used when the package metadata is unavailable (running from a source tree).
_BUILTIN: dict[str, str] = {
    "sim": "neuroflow_hil.backends.sim:SimChip",
}


@cache
def backend_table() -> dict[str, str]:
    table = dict(_BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        table[ep.name] = ep.value
    return table


def _load(target: str) -> type[Chip]:
    module, _, attr = target.partition(":")
    try:
        cls = getattr(import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise BackendNotFoundError(f"backend {target!r} cannot be loaded: {exc}") from None
    return cls


def url_scheme(url: str) -> str:
    if not isinstance(url, str) or "://" not in url:
        raise ConfigError(f"not a chip URL: {url!r} (expected e.g. sim://, serial:///dev/ttyACM0)")
    return url.split("://", 1)[0].lower()


def open_chip(url: str) -> Chip:
    """Open a chip by URL: `sim://?seed=1`, `socket://127.0.0.1:5555`, `usb://1209:4e46`, ..."""
    scheme = url_scheme(url)
    table = backend_table()
    if scheme not in table:
        raise BackendNotFoundError(
            f"no chip backend for '{scheme}://'; known: "
            + ", ".join(f"{s}://" for s in sorted(table))
        )
    return _load(table[scheme]).from_url(url)


def query_params(url: str, allowed: dict[str, type]) -> dict[str, object]:
    """Parse `?key=value` options, converting each to its type; unknown keys are an error."""
    parts = urlsplit(url)
    out: dict[str, object] = {}
    for key, values in parse_qs(parts.query, keep_blank_values=True).items():
        if key not in allowed:
            raise ConfigError(
                f"unknown option '{key}' in {url!r}; allowed: {', '.join(sorted(allowed))}"
            )
        raw = values[-1]
        kind = allowed[key]
        try:
            out[key] = kind(raw)
        except ValueError:
            raise ConfigError(
                f"option '{key}' in {url!r} must be {kind.__name__}, got {raw!r}"
            ) from None
    return out
