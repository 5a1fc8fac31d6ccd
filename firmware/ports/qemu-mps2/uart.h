/* CMSDK APB UART: polled transmit, interrupt-driven receive into a ring buffer (UART0) or
 * UART1 (the analog bridge), whose answers follow our own requests. */
#ifndef NF_QEMU_UART_H
#define NF_QEMU_UART_H

#include <stddef.h>
#include <stdint.h>

void nf_uart_init(uint32_t base, int rx_irq);
void nf_uart_write(uint32_t base, const uint8_t *buf, size_t n);
/* Bridge answers on UART1 (interrupt-driven; sleeps in WFI until the bytes are there). */
void nf_uart1_read_blocking(uint8_t *buf, size_t n);
/* UART0 receive ring: bytes the interrupt handler took off the UART, in order. */
size_t nf_uart0_take(uint8_t *buf, size_t max);
/* Sleep in WFI until a receive ring holds a byte. */
void nf_uart_wait_ring(volatile uint32_t *head, volatile uint32_t *tail);
int nf_uart0_pending(void);

#endif
