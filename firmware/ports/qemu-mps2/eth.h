/* The mps2 FPGA image's SMSC LAN9118 Ethernet controller as a packet link to the host: one
 * Ethernet frame (EtherType NF_ETH_TYPE) carries a piece of the protocol byte stream.
 * QEMU hands a whole frame to the controller's RX FIFO at once, where its CMSDK UART takes
 * one byte per guest read; so on the emulated board this link costs per packet, not per
 * byte (firmware/README.md "Link speed"). */
#ifndef NF_QEMU_ETH_H
#define NF_QEMU_ETH_H

#include <stddef.h>
#include <stdint.h>

#define NF_ETH_TYPE 0x88B5u /* IEEE 802 local experimental EtherType 1 */
#define NF_IRQ_ETH 13

/* 0 when the controller answered with its ID, -1 when the machine has none. */
int nf_eth_init(void);
/* Sends buf as frames of at most NF_ETH_MAX_PAYLOAD bytes each. */
void nf_eth_write(const uint8_t *buf, size_t n);
/* Called from the controller's interrupt: the payload of every queued frame of our type, in
 * order, to sink(); other frames are dropped. */
typedef void (*nf_eth_sink)(const uint8_t *buf, size_t n);
void nf_eth_drain(nf_eth_sink sink);

#define NF_ETH_MAX_PAYLOAD 1500u

#endif
