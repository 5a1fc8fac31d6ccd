/* The qemu-mps2 port: hal.h on the mps2-an385/an386 CMSDK peripherals. UART0 carries the host
 * protocol (or the LAN9118 Ethernet controller does, eth.c), UART1 the analog bridge to the simulated chip (firmware/BRIDGE.md), TIMER1 is a
 * free-running 25 MHz clock extended to 64 bits, SysTick wakes the main loop every 1 ms for
 * the watchdog, and the pulse timer is TIMER0 (NF_QEMU_REALTIME_TIMER) or virtual time.
 *
 * Virtual time (default): the analog side is simulated, so a pulse's width and a TIA's
 * settling need not pass in real time. The clock follows the hardware timer, but stands still
 * from the moment a gate is about to be driven until the core's operation is over (at most
 * one pulse frame or sweep, so the host watchdog still runs); it jumps to each deadline and
 * over each settling delay. So the bridge sees exact pulse widths however slowly the
 * emulator runs, and a 1 s pulse costs no real second. */
#include <stdbool.h>

#include "analog_board.h"
#include "analog_bridge.h"
#include "board.h"
#include "cmsdk.h"
#include "eth.h"
#include "hal.h"
#include "nf_core.h"
#include "semihost.h"
#include "uart.h"

#define TIMER1_BASE 0x40001000u
#define NS_PER_TICK (1000000000u / NF_SYSCLK_HZ) /* 40 ns at 25 MHz */

static uint64_t hw_ticks_hi;
static uint32_t hw_last_raw;
static uint64_t base_ns;    /* clock value at hw_at_base (or the value while frozen) */
static uint64_t hw_at_base;
static bool frozen;        /* a gate is on: only virtual jumps move the clock */
static volatile bool timer_due;
#ifndef NF_QEMU_REALTIME_TIMER
static uint64_t timer_deadline;
#endif

/* ----- time ------------------------------------------------------------------------------ */
static uint64_t hw_ns(void)
{
    /* TIMER1 counts down from 0xFFFFFFFF; called at least every 1 ms, far below its 171 s wrap. */
    uint32_t raw = 0xFFFFFFFFu - NF_TIMER_VALUE(TIMER1_BASE);
    if (raw < hw_last_raw) {
        hw_ticks_hi += 1ull << 32;
    }
    hw_last_raw = raw;
    return (hw_ticks_hi + raw) * NS_PER_TICK;
}

uint64_t hal_time_ns(void)
{
    uint64_t hw = hw_ns();
    return frozen ? base_ns : base_ns + (hw - hw_at_base);
}

static void clock_jump(uint64_t ns)
{
    base_ns += ns;
}

void nf_port_hold_clock(void)
{
#ifndef NF_QEMU_REALTIME_TIMER
    if (!frozen) {
        base_ns = hal_time_ns();
        frozen = true;
    }
#endif
}

/* Real time runs again once the core has no operation in flight (main loop only). */
static void release_clock(void)
{
    if (frozen && !nf_core_busy()) {
        hw_at_base = hw_ns();
        frozen = false;
    }
}

void hal_delay_ns(uint64_t ns)
{
    clock_jump(ns); /* simulated TIAs settle in simulated time */
}

void hal_idle_ns(uint64_t ns)
{
    nf_bridge_skip_ns(ns);
}

uint8_t hal_capabilities(void)
{
    return NF_CAP_VIRTUAL_TIME;
}

void nf_systick_handler(void)
{
    /* only wakes the main loop from WFI */
}

/* ----- pulse timer ----------------------------------------------------------------------- */
#ifdef NF_QEMU_REALTIME_TIMER
void nf_timer0_handler(void)
{
    NF_TIMER_INT(NF_TIMER0_BASE) = 1u;
    NF_TIMER_CTRL(NF_TIMER0_BASE) = 0;
    timer_due = true;
}

void hal_timer_start_ns(uint64_t ns)
{
    uint64_t ticks = ns / NS_PER_TICK;
    NF_TIMER_CTRL(NF_TIMER0_BASE) = 0;
    NF_TIMER_INT(NF_TIMER0_BASE) = 1u;
    timer_due = false;
    /* RELOAD first: writing it also loads VALUE */
    NF_TIMER_RELOAD(NF_TIMER0_BASE) = 0xFFFFFFFFu;
    NF_TIMER_VALUE(NF_TIMER0_BASE) = ticks > 0xFFFFFFFFull ? 0xFFFFFFFFu : (ticks ? (uint32_t)ticks : 1u);
    NF_TIMER_CTRL(NF_TIMER0_BASE) = NF_TIMER_CTRL_EN | NF_TIMER_CTRL_IRQEN;
}

void hal_timer_cancel(void)
{
    NF_TIMER_CTRL(NF_TIMER0_BASE) = 0;
    timer_due = false;
}
#else
void hal_timer_start_ns(uint64_t ns)
{
    timer_deadline = hal_time_ns() + ns;
    timer_due = true;
}

void hal_timer_cancel(void)
{
    timer_due = false;
}
#endif

/* ----- host link, watchdog --------------------------------------------------------------- */
void hal_uart_write(const uint8_t *buf, size_t n)
{
    if (nf_host_on_eth) {
        nf_eth_write(buf, n);
    } else {
        nf_uart_write(NF_UART0_BASE, buf, n);
    }
}

static void from_eth(const uint8_t *buf, size_t n)
{
    nf_host_on_eth = 1;
    nf_host_ring_put(buf, n);
}

void nf_eth_handler(void)
{
    nf_eth_drain(from_eth);
}

void hal_wdt_kick(void)
{
    /* QEMU's image has no independent watchdog worth arming: a hung emulator is killed by
     * the launcher, and the core's host watchdog still returns the gates to 0 V. */
}

/* ----- analog bridge transport ----------------------------------------------------------- */
#ifdef NF_BRIDGE_SEMIHOSTING
/* The bridge's two pipes, named by the launcher as `-semihosting-config ...,arg=nf,
 * arg=PATH_TO_BRIDGE,arg=PATH_FROM_BRIDGE` (e.g. /proc/self/fd/N of pipes QEMU inherited). */
static int to_bridge = -1, from_bridge = -1;

static void bridge_pipes_open(void)
{
    static char cmd[256];
    if (nf_sh_cmdline(cmd, (int)sizeof cmd) != 0) {
        return;
    }
    char *word[3] = {0, 0, 0};
    int count = 0;
    for (char *c = cmd; *c && count < 3;) {
        while (*c == ' ') {
            *c++ = 0;
        }
        if (*c) {
            word[count++] = c;
        }
        while (*c && *c != ' ') {
            c++;
        }
    }
    if (count == 3) {
        to_bridge = nf_sh_open(word[1], 1);
        from_bridge = nf_sh_open(word[2], 0);
    }
}

void nf_bridge_port_write(const uint8_t *buf, uint16_t n)
{
    if (to_bridge >= 0) {
        (void)nf_sh_write(to_bridge, buf, n);
    }
}

/* Answers are read in whole chunks and handed out from a buffer: the bridge client asks for
 * each answer's header, then its payload, and every semihosting call is a trap to the host. */
static uint8_t bridge_in[512];
static size_t bridge_in_pos, bridge_in_len;

int nf_bridge_port_read(uint8_t *buf, uint16_t n)
{
    /* A pipe loses nothing and the bridge answers every read it is sent, so this blocks
     * (QEMU stands still meanwhile); the bridge gone (end of file) is a lost answer. */
    while (n > 0) {
        if (bridge_in_pos == bridge_in_len) {
            if (from_bridge < 0) {
                return -1;
            }
            int left = nf_sh_read(from_bridge, bridge_in, sizeof bridge_in);
            if (left < 0 || (size_t)left >= sizeof bridge_in) {
                return -1;
            }
            bridge_in_pos = 0;
            bridge_in_len = sizeof bridge_in - (size_t)left;
        }
        size_t take = bridge_in_len - bridge_in_pos;
        if (take > n) {
            take = n;
        }
        for (size_t i = 0; i < take; i++) {
            buf[i] = bridge_in[bridge_in_pos + i];
        }
        bridge_in_pos += take;
        buf += take;
        n = (uint16_t)(n - take);
    }
    return 0;
}
#else
void nf_bridge_port_write(const uint8_t *buf, uint16_t n)
{
    nf_uart_write(NF_UART1_BASE, buf, n);
}

/* On the hardware clock: the port's clock stands still while a gate is on. */
static uint64_t bridge_deadline_ns;

static int bridge_expired(void)
{
    return hw_ns() >= bridge_deadline_ns;
}

int nf_bridge_port_read(uint8_t *buf, uint16_t n)
{
    bridge_deadline_ns = hw_ns() + NF_BRIDGE_TIMEOUT_NS;
    return nf_uart1_read(buf, n, bridge_expired);
}
#endif

uint64_t nf_bridge_port_time_ns(void)
{
    return hal_time_ns();
}

/* ----- main loop ------------------------------------------------------------------------- */
static void clocks_init(void)
{
    NF_TIMER_CTRL(TIMER1_BASE) = 0;
    NF_TIMER_RELOAD(TIMER1_BASE) = 0xFFFFFFFFu;
    NF_TIMER_VALUE(TIMER1_BASE) = 0xFFFFFFFFu;
    NF_TIMER_CTRL(TIMER1_BASE) = NF_TIMER_CTRL_EN;
    NF_SYST_RVR = NF_SYSCLK_HZ / 1000u - 1u;
    NF_SYST_CVR = 0;
    NF_SYST_CSR = 0x7u; /* processor clock, interrupt, enable */
#ifdef NF_QEMU_REALTIME_TIMER
    NF_NVIC_ISER0 = 1u << NF_IRQ_TIMER0;
#endif
}

int main(void)
{
#ifdef NF_BRIDGE_SEMIHOSTING
    bridge_pipes_open();
#else
    nf_uart_init(NF_UART1_BASE, NF_IRQ_UART1_RX);
#endif
    clocks_init();
    uint8_t channels = 0;
    while (nf_bridge_hello(&channels) != 0) {
        /* a mismatched answer: ask again; the bridge logs what it saw */
    }
    nf_core_init();
    nf_uart_init(NF_UART0_BASE, NF_IRQ_UART0_RX);
    (void)nf_eth_init(); /* the host may speak on UART0 or on the Ethernet link */
    uint8_t chunk[256];
    for (;;) {
        size_t n = nf_uart0_take(chunk, sizeof chunk);
        if (n) {
            nf_core_rx(chunk, n);
        }
        if (timer_due) {
#ifndef NF_QEMU_REALTIME_TIMER
            uint64_t now = hal_time_ns();
            if (timer_deadline > now) {
                clock_jump(timer_deadline - now);
            }
#endif
            timer_due = false;
            nf_core_timer_expired();
        }
        release_clock();
        if (!nf_core_busy()) {
            nf_bridge_poll(); /* a stream that lost step during an operation */
        }
        nf_core_poll();
        nf_irq_disable();
        if (!nf_uart0_pending() && !timer_due) {
            nf_wfi(); /* SysTick or a received byte wakes us */
        }
        nf_irq_enable();
    }
}
