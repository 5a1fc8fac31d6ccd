/* The portable firmware core: protocol, dispatcher, pulse scheduler, readout, interlocks,
 * watchdog. A port feeds it received bytes and calls it from its main loop; the core drives
 * the hardware only through hal.h. One core instance per firmware (static state). */
#ifndef NF_CORE_H
#define NF_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "board.h"
#include "nf_proto.h"

#define NF_FW_VERSION "0.1.0"
#ifndef NF_BOARD_SERIAL
#define NF_BOARD_SERIAL 0u
#endif

#define NF_CELLS (NF_BOARD_ROWS * NF_BOARD_COLS)
#define NF_MAX_PAYLOAD NF_MAX_PAYLOAD_FOR(NF_CELLS)
#define NF_MAX_FRAME (NF_MAX_PAYLOAD + NF_FRAME_OVERHEAD)
/* encoded frame plus the 0x00 delimiter */
#define NF_MAX_WIRE (NF_COBS_MAX_ENCODED(NF_MAX_FRAME) + 1u)
#define NF_SWITCH_BYTES ((NF_BOARD_CHANNELS + 7u) / 8u)
#define NF_MAX_SWEEP_POINTS (NF_MAX_PAYLOAD / 5u)

/* Counters and state, as reported by STATUS (exposed for tests and port diagnostics). */
struct nf_core_status {
    uint8_t state;
    uint8_t flags;
    uint8_t last_error;
    uint32_t frames_applied;
    uint32_t watchdog_trips;
    uint32_t rx_framing_errors;
    uint32_t rx_crc_errors;
    uint32_t retries_served;
    int16_t vds_mv;
    uint64_t duty_budget_ns;
};

/* Power-up: every gate, switch and the drain bias to 0 V, counters cleared. */
void nf_core_init(void);
/* Bytes received from the host, in order. Complete frames are handled before it returns. */
void nf_core_rx(const uint8_t *data, size_t n);
/* Call often from the main loop: watchdog and the MCU watchdog feed. */
void nf_core_poll(void);
/* The pulse timer armed with hal_timer_start_ns() has expired (never call it from inside a
 * HAL call). */
void nf_core_timer_expired(void);
/* Shutdown or brown-out: stop any operation, every gate and the drain bias to 0 V. */
void nf_core_safe(void);
/* Snapshot of the counters (does not clear the watchdog-tripped flag, unlike STATUS). */
void nf_core_get_status(struct nf_core_status *out);
/* True while a pulse frame or sweep is running (waiting for the timer). */
bool nf_core_busy(void);

#endif /* NF_CORE_H */
