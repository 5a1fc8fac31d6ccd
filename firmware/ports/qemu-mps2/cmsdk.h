/* CMSDK peripherals of the mps2-an385/an386 FPGA images (AN385 application note), by register. */
#ifndef NF_CMSDK_H
#define NF_CMSDK_H

#include <stdint.h>

#define NF_REG(addr) (*(volatile uint32_t *)(addr))

#define NF_SYSCLK_HZ 25000000u

/* APB UART */
#define NF_UART0_BASE 0x40004000u
#define NF_UART1_BASE 0x40005000u
#define NF_UART_DATA(b) NF_REG((b) + 0x00u)
#define NF_UART_STATE(b) NF_REG((b) + 0x04u)
#define NF_UART_CTRL(b) NF_REG((b) + 0x08u)
#define NF_UART_INT(b) NF_REG((b) + 0x0Cu) /* read: status, write 1: clear */
#define NF_UART_BAUDDIV(b) NF_REG((b) + 0x10u)
#define NF_UART_STATE_TXFULL 0x1u
#define NF_UART_STATE_RXFULL 0x2u
#define NF_UART_CTRL_TXEN 0x1u
#define NF_UART_CTRL_RXEN 0x2u
#define NF_UART_CTRL_RXIRQ 0x8u
#define NF_UART_INT_RX 0x2u
#define NF_IRQ_UART0_RX 0
#define NF_IRQ_UART1_RX 2

/* APB timer 0 */
#define NF_TIMER0_BASE 0x40000000u
#define NF_TIMER_CTRL(b) NF_REG((b) + 0x00u)
#define NF_TIMER_VALUE(b) NF_REG((b) + 0x04u)
#define NF_TIMER_RELOAD(b) NF_REG((b) + 0x08u)
#define NF_TIMER_INT(b) NF_REG((b) + 0x0Cu)
#define NF_TIMER_CTRL_EN 0x1u
#define NF_TIMER_CTRL_IRQEN 0x8u
#define NF_IRQ_TIMER0 8

/* Cortex-M system control space */
#define NF_SYST_CSR NF_REG(0xE000E010u)
#define NF_SYST_RVR NF_REG(0xE000E014u)
#define NF_SYST_CVR NF_REG(0xE000E018u)
#define NF_NVIC_ISER0 NF_REG(0xE000E100u)
#define NF_NVIC_ICPR0 NF_REG(0xE000E280u)
#define NF_SCB_AIRCR NF_REG(0xE000ED0Cu)

static inline void nf_irq_disable(void) { __asm volatile("cpsid i" ::: "memory"); }
static inline void nf_irq_enable(void) { __asm volatile("cpsie i" ::: "memory"); }
static inline void nf_wfi(void) { __asm volatile("wfi" ::: "memory"); }

#endif
