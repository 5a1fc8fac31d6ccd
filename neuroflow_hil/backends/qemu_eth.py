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
        address = parse_address(url)
        if not isinstance(address, str):
            # QEMU sets no TCP_NODELAY on its network sockets: a reply sent while the previous
            # one is unacknowledged waits for our delayed ACK, so over TCP frames go one at a
            # time unless asked otherwise (the Unix socket the launcher uses has no such wait).
            opts.setdefault("window", 1)
        link = QemuEthLink(address)
        return cls.open_link(link, url, opts)  # type: ignore[return-value]
