/* A fake hardware layer for the core unit tests: virtual time, a recording UART, and an
 * analog side with per-channel gates, switches, bias, TIA gains and an ADC that reads the
 * currents a test sets. It also watches safety: every gate voltage the core ever drives. */
#ifndef NF_FAKE_HAL_H
#define NF_FAKE_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "nf_core.h"
#include "nf_frame.h"

#define FAKE_OUT_CAP 65536u

struct fake_hal {
    uint64_t now_ns;
    bool timer_armed;
    uint64_t timer_deadline_ns;
    uint8_t out[FAKE_OUT_CAP];
    size_t out_len;
    int32_t gate_mv[NF_BOARD_CHANNELS];
    uint32_t gate_writes;
    bool closed[NF_BOARD_CHANNELS];
    uint64_t closed_since_ns[NF_BOARD_CHANNELS];
    uint32_t pulses[NF_BOARD_CHANNELS];     /* switch closed->open transitions */
    uint64_t last_width_ns[NF_BOARD_CHANNELS];
    int32_t last_pulse_mv[NF_BOARD_CHANNELS];
    int32_t bias_mv;
    uint8_t gain[NF_BOARD_CHANNELS];
    double current_a[NF_BOARD_CHANNELS];     /* what the ADC sees per channel */
    uint32_t conversions;
    uint32_t gain_changes;
    bool adc_fault;
    int32_t max_abs_gate_mv;                  /* ever written to a gate DAC */
    int32_t max_abs_gate_on_mv;               /* ever on a gate with its switch closed */
    uint32_t limit_violations;
    uint32_t wdt_kicks;
    uint64_t idle_ns;
};

extern struct fake_hal fake;

/* Reset the fake (time keeps running forward) and init the core. */
void fake_boot(void);
/* Send one request frame (as a host would) into the core. */
void fake_send(uint8_t type, uint16_t seq, const uint8_t *payload, uint16_t len);
/* Send raw wire bytes. */
void fake_send_wire(const uint8_t *wire, size_t n);
/* Let the pulse timer run until no operation is pending (advancing virtual time). */
void fake_run(void);
/* Advance time by ns without host traffic, polling the core every ms. */
void fake_advance(uint64_t ns);
/* Take the next reply frame from the UART output; false if there is none. The payload is
 * copied to fake_reply_payload. */
extern uint8_t fake_reply_payload[NF_MAX_FRAME];
bool fake_reply(struct nf_frame *f);
/* Number of complete reply frames waiting in the output. */
int fake_pending_replies(void);
void fake_clear_output(void);
/* Hex helpers: decode into buf (cap), return length or -1. */
long fake_unhex(const char *hex, uint8_t *buf, size_t cap);
/* Channel of a cell per the board map. */
uint8_t fake_channel(uint16_t cell);

#endif /* NF_FAKE_HAL_H */
