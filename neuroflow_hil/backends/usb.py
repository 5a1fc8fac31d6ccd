"""`usb://VID:PID[/SERIAL]` — the board over its USB vendor bulk interface (pyusb).

The same COBS frames as on the serial link travel over one bulk OUT and one bulk IN endpoint of
the first vendor-class (0xFF) interface; USB packet boundaries carry no meaning, the 0x00
delimiter does. Only the byte link lives here; `McuChip` does the rest.
"""

from __future__ import annotations

import errno
import re
from typing import Any
from urllib.parse import urlsplit

from neuroflow_hil.backends.mcu import URL_OPTIONS, McuChip
from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError
from neuroflow_hil.driver.registry import query_params

VENDOR_CLASS = 0xFF
_URL = re.compile(r"^(?P<vid>[0-9a-fA-F]{4}):(?P<pid>[0-9a-fA-F]{4})(?:/(?P<serial>[^/?#]+))?$")


def parse_usb_url(url: str) -> tuple[int, int, str | None]:
    """`usb://1209:4e46/NF-0001?...` -> (0x1209, 0x4e46, 'NF-0001')."""
    parts = urlsplit(url)
    spec = parts.netloc + parts.path
    m = _URL.match(spec)
    if not m:
        raise ConfigError(
            f"not a USB chip URL: {url!r} (expected usb://VID:PID or usb://VID:PID/SERIAL, "
            "VID and PID as 4 hex digits)"
        )
    return int(m["vid"], 16), int(m["pid"], 16), m["serial"]


LIBUSB_ERROR_NO_DEVICE = -4


def _is_gone(exc: BaseException) -> bool:
    if getattr(exc, "backend_error_code", None) == LIBUSB_ERROR_NO_DEVICE:
        return True
    return getattr(exc, "errno", None) in (errno.ENODEV, errno.ENOENT, errno.EPIPE, errno.EIO)


class UsbLink:
    """A `ByteLink` over a vendor bulk IN/OUT endpoint pair of a pyusb device object."""

    def __init__(self, device: Any, name: str = "usb", write_timeout_s: float = 1.0) -> None:
        import usb.core
        import usb.util

        self._usb_core = usb.core
        self.device = device
        self.name = name
        self._write_timeout_ms = max(1, int(write_timeout_s * 1000))
        try:
            try:
                device.set_configuration()
            except usb.core.USBError as exc:  # already configured by another open: fine
                if _is_gone(exc):
                    raise
            cfg = device.get_active_configuration()
            intf = usb.util.find_descriptor(cfg, bInterfaceClass=VENDOR_CLASS)
            if intf is None:
                raise ConfigError(f"{name}: the device has no vendor-class (0xFF) interface")
            self._intf = intf.bInterfaceNumber

            def direction(want: int):
                return lambda ep: usb.util.endpoint_direction(ep.bEndpointAddress) == want and (
                    usb.util.endpoint_type(ep.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK
                )

            self._ep_out = usb.util.find_descriptor(intf, custom_match=direction(usb.util.ENDPOINT_OUT))
            self._ep_in = usb.util.find_descriptor(intf, custom_match=direction(usb.util.ENDPOINT_IN))
            if self._ep_out is None or self._ep_in is None:
                raise ConfigError(f"{name}: the vendor interface lacks a bulk IN/OUT endpoint pair")
            usb.util.claim_interface(device, self._intf)
        except usb.core.USBError as exc:
            raise ChipConnectionError(f"cannot open {name}: {exc}") from None
        # Ask for several packets at once: the board may send a reply in one burst.
        self._chunk = max(64, int(self._ep_in.wMaxPacketSize)) * 8

    def _lost(self, exc: BaseException) -> ChipConnectionError:
        if _is_gone(exc):
            return ChipConnectionError(f"the board on {self.name} was unplugged ({exc})")
        return ChipConnectionError(f"USB transfer to {self.name} failed: {exc}")

    def write(self, data: bytes) -> None:
        try:
            done = 0
            while done < len(data):
                done += self._ep_out.write(data[done:], self._write_timeout_ms)
        except self._usb_core.USBTimeoutError:
            raise ChipConnectionError(
                f"the board on {self.name} is not taking data (write timed out)"
            ) from None
        except self._usb_core.USBError as exc:
            raise self._lost(exc) from None

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        try:
            data = self._ep_in.read(self._chunk, max(1, int(timeout_s * 1000 + 0.999)))
        except self._usb_core.USBTimeoutError:
            return b""
        except self._usb_core.USBError as exc:
            raise self._lost(exc) from None
        return bytes(data)

    def discard_input(self) -> None:
        while True:
            try:
                if not self._ep_in.read(self._chunk, 1):
                    return
            except self._usb_core.USBError:
                return

    def close(self) -> None:
        import usb.util

        try:
            usb.util.release_interface(self.device, self._intf)
            usb.util.dispose_resources(self.device)
        except self._usb_core.USBError:
            pass


def find_device(vid: int, pid: int, serial: str | None) -> Any:
    """The pyusb device with this VID:PID (and serial number, when given)."""
    import usb.core

    try:
        found = list(usb.core.find(find_all=True, idVendor=vid, idProduct=pid))
    except usb.core.NoBackendError:
        raise ChipConnectionError(
            "no USB backend: install libusb-1.0 (Debian: apt-get install libusb-1.0-0)"
        ) from None
    if serial is not None:
        found = [d for d in found if _serial_of(d) == serial]
    what = f"{vid:04x}:{pid:04x}" + (f" with serial {serial}" if serial else "")
    if not found:
        raise ChipConnectionError(f"no USB board {what} is plugged in (check the cable and udev)")
    if len(found) > 1:
        serials = ", ".join(str(_serial_of(d)) for d in found)
        raise ConfigError(f"{len(found)} USB boards {what} found ({serials}); add /SERIAL")
    return found[0]


def _serial_of(device: Any) -> str | None:
    import usb.core
    import usb.util

    try:
        return usb.util.get_string(device, device.iSerialNumber) if device.iSerialNumber else None
    except (usb.core.USBError, ValueError):
        return None


def open_usb_link(url: str) -> UsbLink:
    vid, pid, serial = parse_usb_url(url)
    return UsbLink(find_device(vid, pid, serial), name=f"usb://{vid:04x}:{pid:04x}")



class UsbMcuChip(McuChip):
    """`McuChip` over the vendor bulk interface; the serial URLs' options except `baud`."""

    scheme = "usb"

    @classmethod
    def from_url(cls, url: str) -> McuChip:
        opts = query_params(url, {k: v for k, v in URL_OPTIONS.items() if k != "baud"})
        return cls.open_link(open_usb_link(url), url, opts)
