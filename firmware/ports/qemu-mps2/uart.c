#include "uart.h"

#include "cmsdk.h"

/* QEMU's CMSDK UART holds one received byte and back-pressures the socket until it is read,
 * so a ring this size only has to absorb one host frame while the core is busy. */
#define RING_SIZE 4096u
static volatile uint8_t ring[RING_SIZE];
static volatile uint32_t ring_head, ring_tail;
#define BRIDGE_RING 2048u
static volatile uint8_t bring[BRIDGE_RING];
static volatile uint32_t bring_head, bring_tail;

void nf_uart_init(uint32_t base, int rx_irq)
{
    NF_UART_BAUDDIV(base) = 16u; /* the smallest divider the CMSDK UART accepts */
    NF_UART_CTRL(base) = NF_UART_CTRL_TXEN | NF_UART_CTRL_RXEN | (rx_irq >= 0 ? NF_UART_CTRL_RXIRQ : 0u);
    if (rx_irq >= 0) {
        NF_NVIC_ISER0 = 1u << rx_irq;
    }
}

void nf_uart_write(uint32_t base, const uint8_t *buf, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        while (NF_UART_STATE(base) & NF_UART_STATE_TXFULL) {
        }
        NF_UART_DATA(base) = buf[i];
    }
}

void nf_uart1_rx_handler(void)
{
    NF_UART_INT(NF_UART1_BASE) = NF_UART_INT_RX; /* clear first, then drain (see UART0) */
    while (NF_UART_STATE(NF_UART1_BASE) & NF_UART_STATE_RXFULL) {
        uint8_t b = (uint8_t)NF_UART_DATA(NF_UART1_BASE);
        uint32_t next = (bring_head + 1u) % BRIDGE_RING;
        if (next != bring_tail) {
            bring[bring_head] = b;
            bring_head = next;
        }
    }
}

int nf_uart1_read(uint8_t *buf, size_t n, nf_deadline_fn expired)
{
    /* Sleep until the interrupt has put the answer's bytes in the ring: a vCPU that spins
     * (on the UART's status register or on RAM) keeps QEMU's I/O thread from delivering them.
     * SysTick wakes the wait every millisecond to look at the deadline. */
    for (size_t i = 0; i < n; i++) {
        nf_irq_disable();
        while (bring_head == bring_tail) {
            if (expired()) {
                nf_irq_enable();
                return -1;
            }
            nf_wfi();
            nf_irq_enable();
            nf_irq_disable();
        }
        nf_irq_enable();
        buf[i] = bring[bring_tail];
        bring_tail = (bring_tail + 1u) % BRIDGE_RING;
    }
    return 0;
}

volatile uint8_t nf_host_on_eth;

/* 0 when the ring is full: the byte is dropped, and the protocol's CRC and retries recover. */
static int ring_push(uint8_t b)
{
    uint32_t next = (ring_head + 1u) % RING_SIZE;
    if (next == ring_tail) {
        return 0;
    }
    ring[ring_head] = b;
    ring_head = next;
    return 1;
}

void nf_host_ring_put(const uint8_t *buf, size_t n)
{
    for (size_t i = 0; i < n && ring_push(buf[i]); i++) {
    }
}

void nf_uart0_rx_handler(void)
{
    nf_host_on_eth = 0;
    /* Clear first: a byte that lands while we drain raises the interrupt again instead of
     * being stranded until the next one. */
    NF_UART_INT(NF_UART0_BASE) = NF_UART_INT_RX;
    while (NF_UART_STATE(NF_UART0_BASE) & NF_UART_STATE_RXFULL) {
        (void)ring_push((uint8_t)NF_UART_DATA(NF_UART0_BASE));
    }
}

size_t nf_uart0_take(uint8_t *buf, size_t max)
{
    size_t n = 0;
    while (n < max && ring_tail != ring_head) {
        buf[n++] = ring[ring_tail];
        ring_tail = (ring_tail + 1u) % RING_SIZE;
    }
    return n;
}

int nf_uart0_pending(void)
{
    return ring_tail != ring_head;
}
