/* Reset and vector table for the mps2 Cortex-M3/M4 images: set up .data/.bss, run the C
 * library constructors, call main, and report its return value (semihosting builds exit
 * QEMU with it; the firmware never returns). */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end, _stack_top;
extern int main(void);
extern void __libc_init_array(void);
#ifdef NF_SEMIHOSTING
extern void initialise_monitor_handles(void);
#endif

void nf_reset_handler(void);
void nf_default_handler(void);
void nf_systick_handler(void) __attribute__((weak, alias("nf_default_handler")));
void nf_uart0_rx_handler(void) __attribute__((weak, alias("nf_default_handler")));
void nf_uart1_rx_handler(void) __attribute__((weak, alias("nf_default_handler")));
void nf_timer0_handler(void) __attribute__((weak, alias("nf_default_handler")));
void nf_eth_handler(void) __attribute__((weak, alias("nf_default_handler")));

/* crti/crtn are not linked (-nostartfiles): the C library's init hooks are empty here. */
void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}

void nf_reset_handler(void)
{
    uint32_t *src = &_data_load;
    for (uint32_t *dst = &_data_start; dst < &_data_end;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_bss_start; dst < &_bss_end;) {
        *dst++ = 0;
    }
#ifdef NF_SEMIHOSTING
    initialise_monitor_handles();
#endif
    __libc_init_array();
    exit(main());
}

/* A fault or a stray interrupt: stop here. On the board the MCU watchdog then resets, which
 * leaves every gate at 0 V (switches open at power-on). */
void nf_default_handler(void)
{
    for (;;) {
    }
}

typedef void (*nf_vector)(void);

__attribute__((section(".vectors"), used)) static const nf_vector vectors[16 + 32] = {
    (nf_vector)(uintptr_t)&_stack_top,
    nf_reset_handler,
    nf_default_handler, /* NMI */
    nf_default_handler, /* HardFault */
    nf_default_handler, /* MemManage */
    nf_default_handler, /* BusFault */
    nf_default_handler, /* UsageFault */
    0, 0, 0, 0,
    nf_default_handler, /* SVCall */
    nf_default_handler, /* DebugMon */
    0,
    nf_default_handler, /* PendSV */
    nf_systick_handler,
    /* external interrupts (AN385): 0 UART0 RX, 1 UART0 TX, 2 UART1 RX, ..., 8 TIMER0 */
    [16 + 0] = nf_uart0_rx_handler,
    [16 + 1] = nf_default_handler,
    [16 + 2] = nf_uart1_rx_handler,
    [16 + 3] = nf_default_handler,
    [16 + 4] = nf_default_handler,
    [16 + 5] = nf_default_handler,
    [16 + 6] = nf_default_handler,
    [16 + 7] = nf_default_handler,
    [16 + 8] = nf_timer0_handler,
    [16 + 9 ... 16 + 12] = nf_default_handler,
    [16 + 13] = nf_eth_handler,
    [16 + 14 ... 16 + 31] = nf_default_handler,
};
