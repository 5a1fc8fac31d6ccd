"""Host side of the board wire protocol (firmware/PROTOCOL.md): byte links, COBS framing,
the message codec, the request/retry client and a fault-injecting transport for tests."""
