"""Host-side firmware tooling: board header generation, the analog bridge, the QEMU launcher."""
