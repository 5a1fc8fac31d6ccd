"""The USB bulk transport (`usb://VID:PID`).

No USB board can exist on a CI machine, so the pyusb `Device` object is faked — and only that:
its bulk OUT endpoint writes into the pty of the real host-port firmware and its IN endpoint
reads back from it in 64-byte packets, so everything above (framing, retries, `McuChip`, the
firmware itself) is the real thing. The fake also raises pyusb's own timeout and "no such
device" errors to check how the link reports them.
"""

from __future__ import annotations

import errno
import os
import select
from array import array
from types import SimpleNamespace

import numpy as np
import pytest
import usb.core

from neuroflow_hil.backends.mcu import McuChip
from neuroflow_hil.backends.usb import UsbLink, parse_usb_url
from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError
from neuroflow_hil.firmware.emulate import emulation


class FakeEndpoint:
    def __init__(self, address: int, fd: int, device: FakeDevice) -> None:
        self.bEndpointAddress = address
        self.bmAttributes = 0x02  # bulk
        self.wMaxPacketSize = 64
        self._fd = fd
        self._dev = device

    def write(self, data, timeout=None):
        self._dev.check()
        n = os.write(self._fd, bytes(data[:64]))  # one packet per call, like a real pipe
        self._dev.out_packets += 1
        return n

    def read(self, size, timeout=None):
        self._dev.check()
        r, _, _ = select.select([self._fd], [], [], (timeout or 1000) / 1000)
        if not r:
            raise usb.core.USBTimeoutError("Operation timed out", -7, errno.ETIMEDOUT)
        return array("B", os.read(self._fd, min(size, 64)))


class FakeDevice:
    """Stands in for `usb.core.Device`: configuration descriptors and the `_ctx` hooks that
    `usb.util.claim_interface`/`release_interface`/`dispose_resources` call."""

    def __init__(self, fd: int) -> None:
        self.out_packets = 0
        self.unplugged = False
        self.calls: list[str] = []
        eps = [FakeEndpoint(0x81, fd, self), FakeEndpoint(0x01, fd, self)]
        vendor = _Iterable(eps, bInterfaceClass=0xFF, bInterfaceNumber=1)
        self._cfg = _Iterable([_Iterable([], bInterfaceClass=0x02, bInterfaceNumber=0), vendor])
        self._ctx = SimpleNamespace(
            managed_claim_interface=lambda dev, i: self.calls.append(f"claim {i}"),
            managed_release_interface=lambda dev, i: self.calls.append(f"release {i}"),
            dispose=lambda dev, *a: self.calls.append("dispose"),
        )

    def check(self) -> None:
        if self.unplugged:
            raise usb.core.USBError("No such device (it may have been disconnected)",
                                    -4, errno.ENODEV)  # as libusb1 reports it

    def set_configuration(self):
        self.calls.append("set_configuration")

    def get_active_configuration(self):
        return self._cfg


class _Iterable:
    def __init__(self, items, **attrs):
        self._items = items
        self.__dict__.update(attrs)

    def __iter__(self):
        return iter(self._items)


@pytest.fixture(scope="module")
def em():
    with emulation(kind="host", seed=9) as e:
        yield e


@pytest.fixture()
def pty_fd(em):
    fd = os.open(em.url, os.O_RDWR | os.O_NOCTTY)
    yield fd
    os.close(fd)


def test_parse_usb_url():
    assert parse_usb_url("usb://1209:4e46") == (0x1209, 0x4E46, None)
    assert parse_usb_url("usb://1209:4E47/NF-0042?timeout=0.1") == (0x1209, 0x4E47, "NF-0042")
    for bad in ("usb://", "usb://1209", "usb://12:34", "usb://zzzz:0001"):
        with pytest.raises(ConfigError, match="VID:PID"):
            parse_usb_url(bad)


def test_mcu_chip_over_usb_bulk_endpoints(em, pty_fd):
    dev = FakeDevice(pty_fd)
    link = UsbLink(dev, name="usb://1209:4e47")
    assert "claim 1" in dev.calls  # the vendor interface, not the CDC one
    chip = McuChip.open_link(link, "usb://1209:4e47", {"heartbeat": 0})
    try:
        assert chip.info.firmware_version
        before = chip.read_currents()
        for _ in range(4):
            chip.apply_pulses(np.full(chip.shape, -10.0), 1e-3)
        after = chip.pulse_and_read(np.zeros(chip.shape), 1e-3)
        assert np.all(after > 3 * before)
        assert dev.out_packets > 6  # 112-byte requests go out as two packets
    finally:
        chip.close()
    assert dev.calls[-2:] == ["release 1", "dispose"]


def test_usb_timeout_reads_as_silence(pty_fd):
    link = UsbLink(FakeDevice(pty_fd))
    assert link.read_some(0.01) == b""


def test_unplugged_usb_board_is_a_connection_error(em, pty_fd):
    dev = FakeDevice(pty_fd)
    chip = McuChip.open_link(UsbLink(dev, name="usb://1209:4e47"), "usb://1209:4e47",
                             {"heartbeat": 0})
    dev.unplugged = True
    with pytest.raises(ChipConnectionError, match="unplugged"):
        chip.read_currents()
    with pytest.raises(ChipConnectionError):
        chip.close()


def test_device_without_vendor_interface_is_refused(pty_fd):
    dev = FakeDevice(pty_fd)
    dev._cfg = _Iterable([_Iterable([], bInterfaceClass=0x02, bInterfaceNumber=0)])
    with pytest.raises(ConfigError, match="vendor-class"):
        UsbLink(dev)


def test_no_board_plugged_in():
    from neuroflow_hil import open_chip

    with pytest.raises(ChipConnectionError, match="no USB board 1209:ffff|no USB backend"):
        open_chip("usb://1209:ffff")
