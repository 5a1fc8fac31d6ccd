/* Bridge client: carries spi_bus.h traffic to the simulated chip (firmware/BRIDGE.md).
 * An emulated port supplies the three nf_bridge_port_* functions. */
#ifndef NF_ANALOG_BRIDGE_H
#define NF_ANALOG_BRIDGE_H

#include <stdint.h>

#define NF_BRIDGE_OP_HELLO 0x00u
#define NF_BRIDGE_OP_SPI_WRITE 0x01u
#define NF_BRIDGE_OP_SPI_XFER 0x02u
#define NF_BRIDGE_OP_GPIO_SET 0x03u
#define NF_BRIDGE_OP_GPIO_GET 0x04u
#define NF_BRIDGE_OP_SKIP 0x05u
#define NF_BRIDGE_VERSION 2u
#define NF_BRIDGE_MAX_PAYLOAD 255u

/* supplied by the port */
void nf_bridge_port_write(const uint8_t *buf, uint16_t n);
void nf_bridge_port_read(uint8_t *buf, uint16_t n); /* blocks until n bytes arrived */
uint64_t nf_bridge_port_time_ns(void);

/* 0 when the bridge answered HELLO with our version; its channel count in *channels. */
int nf_bridge_hello(uint8_t *channels);
/* Virtual time: the simulated chip ages by ns at once, gates at 0 V. */
void nf_bridge_skip_ns(uint64_t ns);
/* Frames that had a malformed answer since boot (a bridge/firmware mismatch). */
uint32_t nf_bridge_errors(void);

#endif
