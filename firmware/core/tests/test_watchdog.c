/* Watchdog, duty cycle and safety interlocks: gates return to 0 V when the host goes silent,
 * a long pulse is not cut by it, and no request stream drives a gate beyond the limits. */
#include <string.h>

#include "fake_hal.h"
#include "nf_duty.h"
#include "nf_test.h"
#include "nf_wire.h"

#define WD_NS ((uint64_t)NF_LIMIT_WATCHDOG_TIMEOUT_MS * 1000000u)

static uint16_t pulse(uint8_t *p, uint16_t cell, int16_t mv, uint32_t us)
{
    memset(p, 0, 6 * NF_CELLS);
    nf_put_i16(p + 2 * cell, mv);
    nf_put_u32(p + 2 * NF_CELLS + 4 * cell, us);
    return (uint16_t)(6 * NF_CELLS);
}

static void test_silence_returns_everything_to_zero(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    nf_put_i16(p, 1500);
    fake_send(NF_MSG_SET_VDS, 1, p, 2);
    NF_CHECK_EQ(fake.bias_mv, 1500);
    fake_advance(WD_NS - 2000000u);
    NF_CHECK_EQ(fake.bias_mv, 1500); /* not yet */
    fake_send(NF_MSG_HEARTBEAT, 2, NULL, 0);
    fake_advance(WD_NS - 2000000u);
    NF_CHECK_EQ(fake.bias_mv, 1500); /* the heartbeat fed it */
    fake_advance(4000000u);
    NF_CHECK_EQ(fake.bias_mv, 0);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.watchdog_trips, 1);
    NF_CHECK(st.flags & NF_FLAG_HOST_SILENT);
    fake_advance(10 * WD_NS);
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.watchdog_trips, 1); /* one trip per silence */
    /* not latched: the host comes back and works; STATUS reports and clears the trip */
    fake_send(NF_MSG_STATUS, 3, NULL, 0);
    struct nf_frame f;
    fake_clear_output();
    fake_send(NF_MSG_STATUS, 4, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK(!(f.payload[1] & NF_FLAG_WATCHDOG_TRIPPED));
    NF_CHECK(!(f.payload[1] & NF_FLAG_HOST_SILENT));
    NF_CHECK_EQ(nf_get_u32(f.payload + 12), 1);
}

static void test_long_sweep_not_cut_by_watchdog(void)
{
    fake_boot();
    /* a sweep of 200 points x 10 ms: 2 s > watchdog; the host hangs mid-way */
    static uint8_t p[10 + 2 * 200];
    p[0] = 0;
    p[1] = 1;
    nf_put_i16(p + 2, 1000);
    nf_put_u32(p + 4, 10000);
    nf_put_u16(p + 8, 200);
    for (int k = 0; k < 200; k++) {
        nf_put_i16(p + 10 + 2 * k, (int16_t)(-10000 + 100 * k));
    }
    fake_send(NF_MSG_SWEEP, 1, p, sizeof p);
    NF_CHECK(nf_core_busy());
    /* the sweep's own duration does not count as silence */
    fake_advance(1500000000u);
    NF_CHECK(nf_core_busy());
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.watchdog_trips, 0);
    fake_advance(2000000000u);
    NF_CHECK(!nf_core_busy());
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_SWEEP | NF_REPLY_BIT); /* finished in time */
    NF_CHECK(!fake.closed[fake_channel(1)]);
}

static void test_silence_mid_pulse_is_bounded(void)
{
    fake_boot();
    uint8_t p[6 * NF_CELLS];
    pulse(p, 0, -15000, 1000000);
    /* the deadline is the pulse end plus the timeout: stop the timer to model a host and a
     * scheduler that both went quiet; the watchdog still opens the switch. */
    fake_send(NF_MSG_PULSE, 1, p, sizeof p);
    fake.timer_armed = false;
    uint64_t t0 = fake.now_ns;
    while (fake.closed[fake_channel(0)] && fake.now_ns - t0 < 10 * WD_NS) {
        fake.now_ns += 1000000u;
        nf_core_poll();
    }
    NF_CHECK(!fake.closed[fake_channel(0)]);
    NF_CHECK(fake.now_ns - t0 <= 1000000000u + WD_NS + 1000000u);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_ABORTED);
}

static void test_early_timer_expiry_never_shortens_a_pulse(void)
{
    fake_boot();
    uint8_t p[6 * NF_CELLS];
    pulse(p, 5, -7500, 1000);
    fake_send(NF_MSG_PULSE, 1, p, sizeof p);
    fake.now_ns += 100000u; /* a spurious expiry 100 us into a 1 ms pulse */
    nf_core_timer_expired();
    NF_CHECK(fake.closed[fake_channel(5)]);
    NF_CHECK(fake.timer_armed); /* re-armed for the rest */
    fake_run();
    NF_CHECK_EQ(fake.last_width_ns[fake_channel(5)], 1000000u);
    nf_core_timer_expired(); /* a late expiry after the end does nothing */
    NF_CHECK_EQ(fake.pulses[fake_channel(5)], 1);
}

static void test_port_shutdown_mid_pulse(void)
{
    fake_boot();
    uint8_t p[6 * NF_CELLS];
    pulse(p, 8, 15000, 500000);
    fake_send(NF_MSG_PULSE, 1, p, sizeof p);
    NF_CHECK(fake.closed[fake_channel(8)]);
    nf_core_safe(); /* the port is shutting down */
    NF_CHECK(!fake.closed[fake_channel(8)]);
    NF_CHECK_EQ(fake.gate_mv[fake_channel(8)], 0);
    NF_CHECK_EQ(fake.bias_mv, 0);
    NF_CHECK(!nf_core_busy());
    NF_CHECK(!fake.timer_armed);
}

static void test_duty_budget(void)
{
    struct nf_duty d;
    nf_duty_init(&d, 500000u, 0); /* 50 % */
    NF_CHECK_EQ(nf_duty_available(&d, 0), 500000000u);
    NF_CHECK(nf_duty_charge(&d, 400000000u, 0));
    NF_CHECK(!nf_duty_charge(&d, 200000000u, 0)); /* only 100 ms left */
    NF_CHECK_EQ(nf_duty_available(&d, 0), 100000000u);
    NF_CHECK(nf_duty_charge(&d, 200000000u, 200000000u)); /* +100 ms after 200 ms */
    NF_CHECK_EQ(nf_duty_available(&d, 200000000u), 0);
    /* long-run average never exceeds the duty: 1 ms pulses every 1.5 ms -> 2/3 refused */
    nf_duty_init(&d, 500000u, 0);
    uint64_t on = 0, t = 0;
    for (int i = 0; i < 100000; i++) {
        if (nf_duty_charge(&d, 1000000u, t)) {
            on += 1000000u;
        }
        t += 1500000u;
    }
    NF_CHECK(on <= t / 2 + 500000000u);
    NF_CHECK(on >= t / 2 - 2000000u);
    /* a huge gap refills to the capacity, not beyond */
    NF_CHECK_EQ(nf_duty_available(&d, UINT64_MAX / 2), 500000000u);
    /* 100 %: never runs out when the pulses take their time */
    nf_duty_init(&d, 1000000u, 0);
    t = 0;
    bool all = true;
    for (int i = 0; i < 1000; i++) {
        all = all && nf_duty_charge(&d, 1000000000u, t);
        t += 1000000000u;
    }
    NF_CHECK(all);
}

/* A small deterministic PRNG: the same stream on the host and on the Cortex-M. */
static uint32_t rng_state = 12345u;
static uint32_t rng(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static void test_random_streams_never_exceed_limits(void)
{
    fake_boot();
    static uint8_t p[NF_MAX_PAYLOAD];
    static const uint8_t types[] = {NF_MSG_PULSE, NF_MSG_PULSE_READ, NF_MSG_SWEEP, NF_MSG_READ,
                                    NF_MSG_SET_VDS, NF_MSG_SAFE, NF_MSG_HEARTBEAT, NF_MSG_WAIT};
    for (int i = 0; i < 3000; i++) {
        uint8_t type = types[rng() % sizeof types];
        uint16_t len;
        for (size_t k = 0; k < sizeof p; k++) {
            p[k] = (uint8_t)rng();
        }
        /* bias values toward the limits so both sides of every edge are hit */
        int32_t edge = (int32_t)(rng() % 3) - 1;
        int16_t mv = (int16_t)((rng() & 1 ? 1 : -1) * (NF_LIMIT_VGS_MAX_ABS_MV + edge));
        switch (type) {
        case NF_MSG_PULSE:
        case NF_MSG_PULSE_READ: {
            uint8_t *q = type == NF_MSG_PULSE ? p : p + 4;
            for (uint16_t c = 0; c < NF_CELLS; c++) {
                if (rng() % 2) {
                    nf_put_i16(q + 2 * c, rng() % 2 ? mv : 0);
                }
                nf_put_u32(q + 2 * NF_CELLS + 4 * c, rng() % 4 ? rng() % 2000u : rng());
            }
            if (type == NF_MSG_PULSE_READ) {
                nf_put_i16(p, (int16_t)(rng() % 2200));
                nf_put_i16(p + 2, (int16_t)((int32_t)(rng() % 20002) - 10001));
            }
            len = (uint16_t)((type == NF_MSG_PULSE ? 0 : 4) + 6 * NF_CELLS);
            break;
        }
        case NF_MSG_SWEEP: {
            uint16_t n = (uint16_t)(rng() % 8 + 1);
            p[0] = (uint8_t)(rng() % (NF_BOARD_ROWS + 1));
            p[1] = (uint8_t)(rng() % (NF_BOARD_COLS + 1));
            nf_put_i16(p + 2, (int16_t)(rng() % 2200));
            nf_put_u32(p + 4, rng() % 3000u);
            nf_put_u16(p + 8, n);
            for (uint16_t k = 0; k < n; k++) {
                nf_put_i16(p + 10 + 2 * k, rng() % 2 ? mv : (int16_t)rng());
            }
            len = (uint16_t)(10 + 2 * n);
            break;
        }
        case NF_MSG_READ:
            len = 4;
            break;
        case NF_MSG_SET_VDS:
            len = 2;
            break;
        case NF_MSG_WAIT:
            nf_put_u32(p + 4, 0);
            len = 8;
            break;
        default:
            len = 0;
        }
        fake_send(type, (uint16_t)i, p, len);
        if (rng() % 4) {
            fake_run();
        } else {
            fake_advance(rng() % (2 * WD_NS));
        }
        fake_clear_output();
    }
    fake_run();
    NF_CHECK_EQ(fake.limit_violations, 0);
    NF_CHECK(fake.max_abs_gate_mv <= NF_LIMIT_VGS_MAX_ABS_MV);
    NF_CHECK(fake.max_abs_gate_mv == NF_LIMIT_VGS_MAX_ABS_MV); /* the edge itself is allowed */
    /* silence at the end: everything back to 0 V within the timeout */
    fake_advance(WD_NS + 2000000u);
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        NF_CHECK(!fake.closed[ch]);
        NF_CHECK_EQ(fake.gate_mv[ch], 0);
    }
    NF_CHECK_EQ(fake.bias_mv, 0);
}

static void test_mcu_watchdog_fed(void)
{
    fake_boot();
    uint32_t k = fake.wdt_kicks;
    fake_advance(10000000u);
    NF_CHECK(fake.wdt_kicks > k);
}

int main(void)
{
    NF_RUN(test_silence_returns_everything_to_zero);
    NF_RUN(test_long_sweep_not_cut_by_watchdog);
    NF_RUN(test_silence_mid_pulse_is_bounded);
    NF_RUN(test_early_timer_expiry_never_shortens_a_pulse);
    NF_RUN(test_port_shutdown_mid_pulse);
    NF_RUN(test_duty_budget);
    NF_RUN(test_random_streams_never_exceed_limits);
    NF_RUN(test_mcu_watchdog_fed);
    NF_TEST_MAIN_END();
}
