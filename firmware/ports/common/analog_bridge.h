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
#define NF_BRIDGE_OP_SYNC 0x06u
#define NF_BRIDGE_OP_SPI_READ 0x07u
#define NF_BRIDGE_OP_SPI_WRITES 0x08u
#define NF_BRIDGE_OP_READS 0x09u
#define NF_BRIDGE_VERSION 5u
#define NF_BRIDGE_MAX_PAYLOAD 255u
/* An answer later than this means a byte was lost on the way (or the bridge is gone). A
 * late answer only costs a resynchronisation (the read is repeated), so this can stay well
 * below a host's patience with a request. */
#define NF_BRIDGE_TIMEOUT_NS 500000000ull

/* supplied by the port */
void nf_bridge_port_write(const uint8_t *buf, uint16_t n);
/* Waits until n bytes arrived, at most NF_BRIDGE_TIMEOUT_NS of real time: 0, or -1 on
 * timeout (the bytes that did arrive are consumed). */
int nf_bridge_port_read(uint8_t *buf, uint16_t n);
uint64_t nf_bridge_port_time_ns(void);

/* 0 when the bridge answered HELLO with our version; its channel count in *channels. */
int nf_bridge_hello(uint8_t *channels);
/* Virtual time: the simulated chip ages by ns at once, gates at 0 V. */
void nf_bridge_skip_ns(uint64_t ns);
/* Answers that were late, lost or malformed since boot. After one, every read fails (reads
 * as "ADC busy", so the core reports HARDWARE and turns the gates off) until the client has
 * resynchronised on the stream, which it tries before the next read. */
uint32_t nf_bridge_errors(void);
/* Main loop, when idle: retries a resynchronisation that failed during an operation. */
void nf_bridge_poll(void);
/* Successful resynchronisations since boot. */
uint32_t nf_bridge_resyncs(void);

#endif
