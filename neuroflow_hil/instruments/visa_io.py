"""Opening a VISA instrument and turning its transport failures into `ChipConnectionError`:
the one piece the B1500A and B2201A drivers share."""

from __future__ import annotations

import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import pyvisa
import pyvisa.errors

from neuroflow_hil.driver.errors import ChipConnectionError

T = TypeVar("T")


def tcp_no_delay(res: pyvisa.resources.Resource) -> None:
    """Commands are tiny and each is followed by an error query: Nagle would hold each ~40 ms."""
    try:
        res.set_visa_attribute(pyvisa.constants.ResourceAttribute.tcpip_nodelay, True)
        return
    except Exception:  # noqa: BLE001 - pyvisa-py 0.8 registers no setter for this attribute
        pass
    sessions = getattr(res.visalib, "sessions", {})
    sock = getattr(sessions.get(res.session), "interface", None)
    if isinstance(sock, socket.socket):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def open_instrument(
    resource_name: str,
    visa_library: str,
    sim_yaml: Path,
    termination: str,
    timeout_s: float,
    what: str,
    make: Callable[[pyvisa.resources.Resource], T],
) -> T:
    """Open `resource_name` (`visa_library` `@py`, `@sim` for `sim_yaml`, or a path) and build
    the driver with `make(resource)`; the resource is closed if anything after opening fails."""
    lib = f"{sim_yaml}@sim" if visa_library == "@sim" else visa_library
    try:
        res = pyvisa.ResourceManager(lib).open_resource(
            resource_name,
            read_termination=termination,
            write_termination=termination,
            timeout=int(timeout_s * 1000),
        )
    except (pyvisa.errors.Error, OSError, ValueError) as exc:
        raise ChipConnectionError(f"cannot open {what} {resource_name!r} ({lib}): {exc}") from None
    try:
        if "::SOCKET" in resource_name.upper():
            tcp_no_delay(res)
        return make(res)
    except BaseException:
        res.close()
        raise


def visa_call(what: str, resource_name: str, fn: Callable[..., Any], *args: Any) -> Any:
    """Call a resource method; a timeout or a broken connection becomes `ChipConnectionError`."""
    try:
        return fn(*args)
    except pyvisa.errors.VisaIOError as exc:
        raise ChipConnectionError(f"{what} at {resource_name} did not answer: {exc.description}") from None
    except (OSError, EOFError) as exc:
        raise ChipConnectionError(f"{what} at {resource_name}: connection failed: {exc}") from None
