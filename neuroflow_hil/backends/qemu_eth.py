"""`qemu-eth:///path/eth.sock` or `qemu-eth://HOST:PORT` — the firmware under QEMU over the
emulated board's Ethernet link (QEMU's Unix-socket or TCP network backend).

The same `McuChip` (protocol, retries, limits, accounting) over `QemuEthLink` instead of a
serial port; options as for `McuChip` (`timeout`, `retries`, `heartbeat`, `board`, `faults`).
`neuroflow_hil.firmware.emulate.emulation(kind="qemu", link="eth")` starts such a board.
"""

from __future__ import annotations

from neuroflow_hil.backends.mcu import URL_OPTIONS, McuChip
from neuroflow_hil.driver.registry import query_params
from neuroflow_hil.protocol.eth_link import QemuEthLink, parse_address


class QemuEthChip(McuChip):
    scheme = "qemu-eth"

    @classmethod
    def from_url(cls, url: str) -> QemuEthChip:
        opts = query_params(url, URL_OPTIONS)
        link = QemuEthLink(parse_address(url))
        return cls.open_link(link, url, opts)  # type: ignore[return-value]
