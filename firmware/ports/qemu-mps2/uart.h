/* CMSDK APB UART: polled transmit, interrupt-driven receive into a ring buffer (UART0) or
 * UART1 (the analog bridge), whose answers follow our own requests. */
#ifndef NF_QEMU_UART_H
#define NF_QEMU_UART_H

#include <stddef.h>
#include <stdint.h>

void nf_uart_init(uint32_t base, int rx_irq);
void nf_uart_write(uint32_t base, const uint8_t *buf, size_t n);
/* Bridge answers on UART1 (interrupt-driven; sleeps in WFI until the bytes are there):
 * 0, or -1 once expired() says the wait is over. */
typedef int (*nf_deadline_fn)(void);
int nf_uart1_read(uint8_t *buf, size_t n, nf_deadline_fn expired);
/* UART0 receive ring: bytes the interrupt handler took off the UART, in order. */
size_t nf_uart0_take(uint8_t *buf, size_t max);
/* Bytes of the host link that came another way (the Ethernet link) join the same ring; from
 * an interrupt handler. nf_host_on_eth says which link the host spoke on last: the replies
 * go back that way. */
void nf_host_ring_put(const uint8_t *buf, size_t n);
extern volatile uint8_t nf_host_on_eth;
int nf_uart0_pending(void);

#endif
