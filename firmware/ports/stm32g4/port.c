/* The neuroflow-r1 port (STM32G474RE, register level): 170 MHz from HSI16 through the PLL,
 * USART2 for the host protocol, SPI1 with one chip select per analog part for the LTC2688 gate
 * and bias DACs, the ADG1414 pulse switches, the TIA gain shift register and the two AD7606,
 * TIM2 as a free-running 64-bit clock, TIM5 as the one-shot pulse timer, IWDG as the MCU
 * watchdog. Pin map (board schematic rev 1):
 *   PA2/PA3  USART2 TX/RX (AF7)        PA5/PA6/PA7  SPI1 SCK/MISO/MOSI (AF5)
 *   PB0..PB5 chip selects of NF_DEV_GATE_DAC .. NF_DEV_ADC1 (active low)
 *   PB6      AD7606 CONVST A+B         PB7  AD7606 BUSY (both BUSY outputs wire-ORed)
 */
#include <stdbool.h>

#include "board.h"
#include "hal.h"
#include "nf_core.h"
#include "regs.h"
#include "spi_bus.h"

#define PIN_CONVST 6u
#define PIN_BUSY 7u

/* SPI mode (CPOL << 1 | CPHA) of each part, from its datasheet timing diagram */
static const uint8_t spi_mode[NF_DEV_COUNT] = {
    [NF_DEV_GATE_DAC] = 0, /* LTC2688: SDI sampled on SCK rising */
    [NF_DEV_BIAS_DAC] = 0,
    [NF_DEV_SWITCH] = 1,   /* ADG1414: DIN sampled on SCLK falling */
    [NF_DEV_GAIN] = 0,     /* 74HC595: SER sampled on SRCLK rising, RCLK = chip select */
    [NF_DEV_ADC0] = 3,     /* AD7606 serial: DOUT valid on SCLK rising, idle high */
    [NF_DEV_ADC1] = 3,
};

/* ----- clocks ---------------------------------------------------------------------------- */
static void clock_init(void)
{
    RCC_APB1ENR1 |= 1u << 28; /* PWR */
    PWR_CR5 &= ~(1u << 8);    /* range 1 boost: needed above 150 MHz */
    FLASH_ACR = (FLASH_ACR & ~0xFu) | 4u | (1u << 8) | (1u << 9) | (1u << 10); /* 4 WS, caches */
    RCC_CR |= RCC_CR_HSION;
    while (!(RCC_CR & RCC_CR_HSIRDY)) {
    }
    /* HSI16 / M=4 * N=85 / R=2 = 170 MHz */
    RCC_PLLCFGR = 2u | ((4u - 1u) << 4) | (85u << 8) | (1u << 24);
    RCC_CR |= RCC_CR_PLLON;
    while (!(RCC_CR & RCC_CR_PLLRDY)) {
    }
    RCC_CFGR = (RCC_CFGR & ~0x3u) | 3u; /* SYSCLK = PLL */
    while (((RCC_CFGR >> 2) & 3u) != 3u) {
    }
}

/* ----- GPIO ------------------------------------------------------------------------------ */
static void gpio_mode(uint32_t base, uint32_t pin, uint32_t mode, uint32_t af)
{
    GPIO_MODER(base) = (GPIO_MODER(base) & ~(3u << (2 * pin))) | (mode << (2 * pin));
    GPIO_OSPEEDR(base) |= 3u << (2 * pin);
    if (mode == 2u) {
        volatile uint32_t *afr = &GPIO_AFRL(base) + (pin / 8u);
        *afr = (*afr & ~(0xFu << (4 * (pin % 8u)))) | (af << (4 * (pin % 8u)));
    }
}

static void pin_write(uint32_t base, uint32_t pin, int level)
{
    GPIO_BSRR(base) = level ? (1u << pin) : (1u << (pin + 16u));
}

static void gpio_init(void)
{
    RCC_AHB2ENR |= 0x3u; /* GPIOA, GPIOB */
    gpio_mode(GPIOA_BASE, 2, 2, 7);
    gpio_mode(GPIOA_BASE, 3, 2, 7);
    gpio_mode(GPIOA_BASE, 5, 2, 5);
    gpio_mode(GPIOA_BASE, 6, 2, 5);
    gpio_mode(GPIOA_BASE, 7, 2, 5);
    for (uint32_t cs = 0; cs < NF_DEV_COUNT; cs++) {
        pin_write(GPIOB_BASE, cs, 1);
        gpio_mode(GPIOB_BASE, cs, 1, 0);
    }
    pin_write(GPIOB_BASE, PIN_CONVST, 0);
    gpio_mode(GPIOB_BASE, PIN_CONVST, 1, 0);
    gpio_mode(GPIOB_BASE, PIN_BUSY, 0, 0);
}

/* ----- SPI (spi_bus.h) ------------------------------------------------------------------- */
static void spi_init(void)
{
    RCC_APB2ENR |= 1u << 12;
    SPI_CR1(SPI1_BASE) = 0;
    SPI_CR2(SPI1_BASE) = (7u << 8) | (1u << 12); /* 8-bit frames, RXNE at 8 bits */
}

static void spi_begin(uint8_t dev)
{
    /* master, software NSS, fPCLK/16 = 10.6 MHz (within the 74HC595's limit at 3.3 V, the
     * slowest part on the bus), per-part mode; mode bits change only while SPE = 0 */
    SPI_CR1(SPI1_BASE) = (1u << 2) | (3u << 3) | (1u << 8) | (1u << 9) | spi_mode[dev];
    SPI_CR1(SPI1_BASE) |= 1u << 6;
    pin_write(GPIOB_BASE, dev, 0);
}

static void spi_end(uint8_t dev)
{
    while (SPI_SR(SPI1_BASE) & SPI_SR_BSY) {
    }
    pin_write(GPIOB_BASE, dev, 1); /* rising edge latches DAC word, switch word, gain word */
    SPI_CR1(SPI1_BASE) &= ~(1u << 6);
}

static uint8_t spi_byte(uint8_t out)
{
    while (!(SPI_SR(SPI1_BASE) & SPI_SR_TXE)) {
    }
    SPI_DR8(SPI1_BASE) = out;
    while (!(SPI_SR(SPI1_BASE) & SPI_SR_RXNE)) {
    }
    return SPI_DR8(SPI1_BASE);
}

void nf_spi_write(uint8_t dev, const uint8_t *tx, uint16_t n)
{
    if (dev >= NF_DEV_COUNT) {
        return;
    }
    spi_begin(dev);
    for (uint16_t i = 0; i < n; i++) {
        (void)spi_byte(tx[i]);
    }
    spi_end(dev);
}

void nf_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint16_t n)
{
    if (dev >= NF_DEV_COUNT) {
        return;
    }
    spi_begin(dev);
    for (uint16_t i = 0; i < n; i++) {
        rx[i] = spi_byte(tx[i]);
    }
    spi_end(dev);
}

void nf_gpio_set(uint8_t line, int level)
{
    if (line == NF_GPIO_CONVST) {
        pin_write(GPIOB_BASE, PIN_CONVST, level);
    }
}

int nf_gpio_get(uint8_t line)
{
    return line == NF_GPIO_BUSY ? (int)((GPIO_IDR(GPIOB_BASE) >> PIN_BUSY) & 1u) : 0;
}

void nf_bus_batch(const struct nf_bus_op *ops, uint8_t count)
{
    static const uint8_t zeros[32];
    for (uint8_t i = 0; i < count; i++) {
        const struct nf_bus_op *op = &ops[i];
        if (op->kind == NF_BUS_GPIO_GET) {
            op->rx[0] = (uint8_t)nf_gpio_get(op->dev);
        } else if (op->kind == NF_BUS_WRITE) {
            if (op->tx || op->n <= sizeof zeros) {
                nf_spi_write(op->dev, op->tx ? op->tx : zeros, op->n);
            }
        } else if (op->tx || op->n <= sizeof zeros) {
            nf_spi_xfer(op->dev, op->tx ? op->tx : zeros, op->rx, op->n);
        }
    }
}

/* ----- time ------------------------------------------------------------------------------ */
static uint64_t ticks_hi;
static uint32_t ticks_last;

static void timers_init(void)
{
    RCC_APB1ENR1 |= (1u << 0) | (1u << 3); /* TIM2, TIM5 */
    TIM_PSC(TIM2_BASE) = 0;
    TIM_ARR(TIM2_BASE) = 0xFFFFFFFFu;
    TIM_EGR(TIM2_BASE) = 1u;
    TIM_CR1(TIM2_BASE) = TIM_CR1_CEN;
    TIM_PSC(TIM5_BASE) = 0;
    TIM_CR1(TIM5_BASE) = TIM_CR1_OPM;
    NVIC_ISER(NF_IRQ_TIM5 / 32) = 1u << (NF_IRQ_TIM5 % 32);
    /* SysTick at 1 kHz wakes the main loop for the host watchdog */
    NF_REG(0xE000E014u) = NF_CPU_HZ / 1000u - 1u;
    NF_REG(0xE000E018u) = 0;
    NF_REG(0xE000E010u) = 0x7u;
}

void nf_systick_handler(void)
{
}

uint64_t hal_time_ns(void)
{
    /* TIM2 wraps every 25 s; the main loop reads it every 1 ms at least. Interrupts are
     * held off around the extension and restored as they were (callers may have them off). */
    uint32_t primask;
    __asm volatile("mrs %0, primask" : "=r"(primask));
    nf_irq_disable();
    uint32_t now = TIM_CNT(TIM2_BASE);
    if (now < ticks_last) {
        ticks_hi += 1ull << 32;
    }
    ticks_last = now;
    uint64_t ticks = ticks_hi + now;
    if (!primask) {
        nf_irq_enable();
    }
    return ticks * 100u / 17u; /* 170 MHz: 100/17 ns per tick */
}

void hal_delay_ns(uint64_t ns)
{
    uint64_t end = hal_time_ns() + ns;
    while (hal_time_ns() < end) {
    }
}

void hal_idle_ns(uint64_t ns)
{
    (void)ns; /* real time: the host lets it pass */
}

uint8_t hal_capabilities(void)
{
    return 0;
}

static volatile bool timer_due;

void nf_tim5_handler(void)
{
    TIM_SR(TIM5_BASE) = 0;
    timer_due = true;
}

void hal_timer_start_ns(uint64_t ns)
{
    uint64_t ticks = ns * 17u / 100u;
    TIM_CR1(TIM5_BASE) = TIM_CR1_OPM;
    TIM_DIER(TIM5_BASE) = 0;
    timer_due = false;
    TIM_ARR(TIM5_BASE) = ticks > 0xFFFFFFFFull ? 0xFFFFFFFFu : (ticks ? (uint32_t)ticks : 1u);
    TIM_CNT(TIM5_BASE) = 0;
    TIM_EGR(TIM5_BASE) = 1u; /* load ARR now; clears the update flag below */
    TIM_SR(TIM5_BASE) = 0;
    TIM_DIER(TIM5_BASE) = 1u;
    TIM_CR1(TIM5_BASE) = TIM_CR1_OPM | TIM_CR1_CEN;
}

void hal_timer_cancel(void)
{
    TIM_CR1(TIM5_BASE) = TIM_CR1_OPM;
    TIM_DIER(TIM5_BASE) = 0;
    timer_due = false;
}

/* ----- host link (USART2) ---------------------------------------------------------------- */
#define RX_RING 2048u
static volatile uint8_t rx_ring[RX_RING];
static volatile uint32_t rx_head, rx_tail;

static void uart_init(void)
{
    RCC_APB1ENR1 |= 1u << 17;
    USART_BRR(USART2_BASE) = (NF_CPU_HZ + NF_BOARD_UART_BAUD / 2u) / NF_BOARD_UART_BAUD;
    USART_CR1(USART2_BASE) = (1u << 0) | (1u << 2) | (1u << 3) | (1u << 5); /* UE RE TE RXNEIE */
    NVIC_ISER(NF_IRQ_USART2 / 32) = 1u << (NF_IRQ_USART2 % 32);
}

void nf_usart2_handler(void)
{
    uint32_t isr = USART_ISR(USART2_BASE);
    if (isr & USART_ISR_ORE) {
        USART_ICR(USART2_BASE) = USART_ISR_ORE; /* a lost byte: the protocol's CRC catches it */
    }
    while (USART_ISR(USART2_BASE) & USART_ISR_RXNE) {
        uint8_t b = (uint8_t)USART_RDR(USART2_BASE);
        uint32_t next = (rx_head + 1u) % RX_RING;
        if (next != rx_tail) {
            rx_ring[rx_head] = b;
            rx_head = next;
        }
    }
}

void hal_uart_write(const uint8_t *buf, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        while (!(USART_ISR(USART2_BASE) & USART_ISR_TXE)) {
        }
        USART_TDR(USART2_BASE) = buf[i];
    }
}

/* ----- MCU watchdog ---------------------------------------------------------------------- */
static void iwdg_init(void)
{
    IWDG_KR = 0xCCCCu; /* start (LSI 32 kHz) */
    IWDG_KR = 0x5555u; /* unlock PR/RLR */
    IWDG_PR = 3u;      /* /32: 1 ms per count */
    IWDG_RLR = 250u;   /* 250 ms: far above one main-loop turn, below the host watchdog */
    while (IWDG_SR & 0x7u) {
    }
    IWDG_KR = 0xAAAAu;
}

void hal_wdt_kick(void)
{
    IWDG_KR = 0xAAAAu;
}

/* ----- main loop ------------------------------------------------------------------------- */
int main(void)
{
    clock_init();
    gpio_init();
    spi_init();
    timers_init();
    iwdg_init();
    nf_core_init(); /* switches open, gates and bias at 0 V before the host can talk */
    uart_init();
    uint8_t chunk[128];
    for (;;) {
        size_t n = 0;
        while (n < sizeof chunk && rx_tail != rx_head) {
            chunk[n++] = rx_ring[rx_tail];
            rx_tail = (rx_tail + 1u) % RX_RING;
        }
        if (n) {
            nf_core_rx(chunk, n);
        }
        if (timer_due) {
            timer_due = false;
            nf_core_timer_expired();
        }
        nf_core_poll();
        nf_irq_disable();
        if (rx_tail == rx_head && !timer_due) {
            nf_wfi();
        }
        nf_irq_enable();
    }
}
