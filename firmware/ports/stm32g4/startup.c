/* Reset and vector table for the STM32G474 (102 device interrupts). */
#include <stdint.h>

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end, _stack_top;
extern int main(void);

void nf_reset_handler(void);
void nf_default_handler(void);
void nf_usart2_handler(void) __attribute__((weak, alias("nf_default_handler")));
void nf_tim5_handler(void) __attribute__((weak, alias("nf_default_handler")));
void nf_systick_handler(void) __attribute__((weak, alias("nf_default_handler")));

void nf_reset_handler(void)
{
    uint32_t *src = &_data_load;
    for (uint32_t *dst = &_data_start; dst < &_data_end;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_bss_start; dst < &_bss_end;) {
        *dst++ = 0;
    }
    /* the core computes currents in float: enable the FPU (CP10/CP11 full access) */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile("dsb\n isb" ::: "memory");
    main();
    for (;;) {
    }
}

/* A fault: spin until the independent watchdog resets the MCU; every switch comes up open,
 * so the gates are at 0 V again within the IWDG timeout. */
void nf_default_handler(void)
{
    for (;;) {
    }
}

typedef void (*nf_vector)(void);

/* Ranges fill every slot with the default handler first, then the few used ones override. */
#pragma GCC diagnostic ignored "-Woverride-init"

__attribute__((section(".vectors"), used)) static const nf_vector vectors[16 + 102] = {
    (nf_vector)(uintptr_t)&_stack_top,
    nf_reset_handler,
    [2 ... 15] = nf_default_handler,
    [7] = 0, [8] = 0, [9] = 0, [10] = 0, [13] = 0,
    [15] = nf_systick_handler,
    [16 ... 16 + 101] = nf_default_handler,
    [16 + 38] = nf_usart2_handler,
    [16 + 50] = nf_tim5_handler,
};
