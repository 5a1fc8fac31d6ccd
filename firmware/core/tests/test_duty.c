/* Duty-cycle interlock through the dispatcher. `make -C firmware test` builds this program
 * with a 50 % board (NF_TEST_DUTY_PPM); on a 100 % board only the refund check applies. */
#include <string.h>

#include "fake_hal.h"
#include "nf_test.h"
#include "nf_wire.h"

static uint8_t p[6 * NF_CELLS];

static void one_pulse(uint16_t cell, int16_t mv, uint32_t us)
{
    memset(p, 0, sizeof p);
    nf_put_i16(p + 2 * cell, mv);
    nf_put_u32(p + 2 * NF_CELLS + 4 * cell, us);
}

static void test_budget_refuses_and_applies_nothing(void)
{
#if NF_LIMIT_DUTY_CYCLE_MAX_PPM < 1000000u
    fake_boot();
    const uint32_t capacity_us = NF_LIMIT_DUTY_CYCLE_MAX_PPM; /* ppm * 1 s / 1e6, in us */
    one_pulse(0, -7500, capacity_us + 1);
    fake_send(NF_MSG_PULSE, 1, p, sizeof p);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_DUTY);
    NF_CHECK_EQ(f.payload[2], NF_FIELD_DUTY);
    NF_CHECK_EQ(nf_get_u32(f.payload + 6), capacity_us + 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(0)], 0);
    /* 80 % of the budget: fine; the same again at once: refused until it refills */
    uint32_t w = capacity_us / 10 * 8;
    one_pulse(0, -7500, w);
    fake_send(NF_MSG_PULSE, 2, p, sizeof p);
    fake_run();
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_PULSE | NF_REPLY_BIT);
    fake_send(NF_MSG_PULSE, 3, p, sizeof p);
    fake_run();
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_DUTY);
    NF_CHECK_EQ(fake.pulses[fake_channel(0)], 1);
    fake_send(NF_MSG_HEARTBEAT, 4, NULL, 0);
    fake_advance(1000000000u); /* idle for a second: full again */
    fake_send(NF_MSG_PULSE, 5, p, sizeof p);
    fake_run();
    while (fake_reply(&f)) {
        if (f.seq == 5) {
            NF_CHECK_EQ(f.type, NF_MSG_PULSE | NF_REPLY_BIT);
        }
    }
    NF_CHECK_EQ(fake.pulses[fake_channel(0)], 2);
#else
    printf("     (board duty cycle is 100 %%: no refusal to test)\n");
#endif
}

static void test_aborted_pulse_refunds_unused_time(void)
{
    fake_boot();
    const uint32_t capacity_us = NF_LIMIT_DUTY_CYCLE_MAX_PPM;
    one_pulse(1, 7500, capacity_us); /* the whole budget */
    fake_send(NF_MSG_PULSE, 1, p, sizeof p);
    fake_advance(1000000u); /* 1 ms of it */
    fake_send(NF_MSG_SAFE, 2, NULL, 0);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK(st.duty_budget_ns >= (uint64_t)capacity_us * 1000u - 2000000u);
    one_pulse(1, 7500, capacity_us / 2);
    fake_send(NF_MSG_PULSE, 3, p, sizeof p);
    fake_run();
    struct nf_frame f;
    bool applied = false;
    while (fake_reply(&f)) {
        applied = applied || (f.seq == 3 && f.type == (NF_MSG_PULSE | NF_REPLY_BIT));
    }
    NF_CHECK(applied);
}

int main(void)
{
    NF_RUN(test_budget_refuses_and_applies_nothing);
    NF_RUN(test_aborted_pulse_refunds_unused_time);
    NF_TEST_MAIN_END();
}
