/* STM32G474 registers used by this port (RM0440), by address. No vendor headers exist for
 * this toolchain here, and the port needs only these. */
#ifndef NF_STM32G4_REGS_H
#define NF_STM32G4_REGS_H

#include <stdint.h>

#define NF_REG(a) (*(volatile uint32_t *)(a))
#define NF_REG8(a) (*(volatile uint8_t *)(a))

#define NF_CPU_HZ 170000000u

/* RCC */
#define RCC_BASE 0x40021000u
#define RCC_CR NF_REG(RCC_BASE + 0x00u)
#define RCC_CFGR NF_REG(RCC_BASE + 0x08u)
#define RCC_PLLCFGR NF_REG(RCC_BASE + 0x0Cu)
#define RCC_AHB2ENR NF_REG(RCC_BASE + 0x4Cu)
#define RCC_APB1ENR1 NF_REG(RCC_BASE + 0x58u)
#define RCC_APB2ENR NF_REG(RCC_BASE + 0x60u)
#define RCC_CR_HSION (1u << 8)
#define RCC_CR_HSIRDY (1u << 10)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)

/* FLASH, PWR */
#define FLASH_ACR NF_REG(0x40022000u)
#define PWR_CR5 NF_REG(0x40007080u)

/* GPIO */
#define GPIOA_BASE 0x48000000u
#define GPIOB_BASE 0x48000400u
#define GPIO_MODER(b) NF_REG((b) + 0x00u)
#define GPIO_OSPEEDR(b) NF_REG((b) + 0x08u)
#define GPIO_PUPDR(b) NF_REG((b) + 0x0Cu)
#define GPIO_IDR(b) NF_REG((b) + 0x10u)
#define GPIO_BSRR(b) NF_REG((b) + 0x18u)
#define GPIO_AFRL(b) NF_REG((b) + 0x20u)

/* SPI1 */
#define SPI1_BASE 0x40013000u
#define SPI_CR1(b) NF_REG((b) + 0x00u)
#define SPI_CR2(b) NF_REG((b) + 0x04u)
#define SPI_SR(b) NF_REG((b) + 0x08u)
#define SPI_DR8(b) NF_REG8((b) + 0x0Cu)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)

/* USART2 (host link through the debug probe's virtual COM port) */
#define USART2_BASE 0x40004400u
#define USART_CR1(b) NF_REG((b) + 0x00u)
#define USART_BRR(b) NF_REG((b) + 0x0Cu)
#define USART_ISR(b) NF_REG((b) + 0x1Cu)
#define USART_ICR(b) NF_REG((b) + 0x20u)
#define USART_RDR(b) NF_REG((b) + 0x24u)
#define USART_TDR(b) NF_REG((b) + 0x28u)
#define USART_ISR_RXNE (1u << 5)
#define USART_ISR_TXE (1u << 7)
#define USART_ISR_ORE (1u << 3)
#define NF_IRQ_USART2 38

/* TIM2 (free-running clock) and TIM5 (one-shot pulse timer), both 32-bit */
#define TIM2_BASE 0x40000000u
#define TIM5_BASE 0x40000C00u
#define TIM_CR1(b) NF_REG((b) + 0x00u)
#define TIM_DIER(b) NF_REG((b) + 0x0Cu)
#define TIM_SR(b) NF_REG((b) + 0x10u)
#define TIM_EGR(b) NF_REG((b) + 0x14u)
#define TIM_CNT(b) NF_REG((b) + 0x24u)
#define TIM_PSC(b) NF_REG((b) + 0x28u)
#define TIM_ARR(b) NF_REG((b) + 0x2Cu)
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_OPM (1u << 3)
#define NF_IRQ_TIM5 50

/* IWDG */
#define IWDG_KR NF_REG(0x40003000u)
#define IWDG_PR NF_REG(0x40003004u)
#define IWDG_RLR NF_REG(0x40003008u)
#define IWDG_SR NF_REG(0x4000300Cu)

/* Cortex-M4 */
#define NVIC_ISER(n) NF_REG(0xE000E100u + 4u * (n))
#define SCB_CPACR NF_REG(0xE000ED88u)

static inline void nf_irq_disable(void) { __asm volatile("cpsid i" ::: "memory"); }
static inline void nf_irq_enable(void) { __asm volatile("cpsie i" ::: "memory"); }
static inline void nf_wfi(void) { __asm volatile("wfi" ::: "memory"); }

#endif
