/* Idempotent retries (PROTOCOL.md section 3): a retried pulse frame is answered again from
 * the cache, byte for byte, and never applied twice. */
#include <string.h>

#include "fake_hal.h"
#include "nf_test.h"
#include "nf_wire.h"

static uint8_t first[NF_MAX_WIRE];
static size_t first_len;

static uint16_t one_pulse(uint8_t *p, uint16_t cell, int16_t mv, uint32_t us, bool with_read)
{
    uint8_t *q = p;
    memset(p, 0, (with_read ? 4u : 0u) + 6u * NF_CELLS);
    if (with_read) {
        nf_put_i16(p, 1000);
        nf_put_i16(p + 2, 0);
        q = p + 4;
    }
    nf_put_i16(q + 2 * cell, mv);
    nf_put_u32(q + 2 * NF_CELLS + 4 * cell, us);
    return (uint16_t)((with_read ? 4 : 0) + 6 * NF_CELLS);
}

static void test_retry_answered_from_cache_never_reapplied(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 2, -7500, 100, true);
    fake_send(NF_MSG_PULSE_READ, 40, p, n);
    fake_run();
    memcpy(first, fake.out, fake.out_len);
    first_len = fake.out_len;
    uint8_t ch = fake_channel(2);
    NF_CHECK_EQ(fake.pulses[ch], 1);
    for (int k = 0; k < 5; k++) {
        fake_clear_output();
        fake.current_a[ch] *= 10.0; /* the device changed: a re-read would differ */
        fake_send(NF_MSG_PULSE_READ, 40, p, n);
        fake_run();
        NF_CHECK_EQ(fake.out_len, first_len);
        NF_CHECK(memcmp(fake.out, first, first_len) == 0);
    }
    NF_CHECK_EQ(fake.pulses[ch], 1);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.frames_applied, 1);
    NF_CHECK_EQ(st.retries_served, 5);

    /* next seq: applied */
    fake_clear_output();
    fake_send(NF_MSG_PULSE_READ, 41, p, n);
    fake_run();
    NF_CHECK_EQ(fake.pulses[ch], 2);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(nf_get_u32(f.payload), 2);
}

static void test_same_seq_other_content_is_new(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 0, -1000, 10, false);
    fake_send(NF_MSG_PULSE, 7, p, n);
    fake_run();
    n = one_pulse(p, 1, -1000, 10, false);
    fake_send(NF_MSG_PULSE, 7, p, n);
    fake_run();
    NF_CHECK_EQ(fake.pulses[fake_channel(0)], 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(1)], 1);
}

static void test_heartbeat_between_keeps_cache(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 4, 5000, 50, false);
    fake_send(NF_MSG_PULSE, 100, p, n);
    fake_run();
    fake_send(NF_MSG_HEARTBEAT, 101, NULL, 0);
    fake_send(NF_MSG_STATUS, 102, NULL, 0);
    fake_send(NF_MSG_PULSE, 100, p, n); /* a late retry after a heartbeat */
    fake_run();
    NF_CHECK_EQ(fake.pulses[fake_channel(4)], 1);
}

static void test_hello_clears_cache(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 4, 5000, 50, false);
    fake_send(NF_MSG_PULSE, 0, p, n);
    fake_run();
    fake_send(NF_MSG_HELLO, 0, NULL, 0); /* a new host starting at the same seq */
    fake_send(NF_MSG_PULSE, 0, p, n);
    fake_run();
    NF_CHECK_EQ(fake.pulses[fake_channel(4)], 2);
}

static void test_duplicate_during_long_pulse_busy(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 9, -15000, 1000000, false); /* 1 s */
    fake_send(NF_MSG_PULSE, 5, p, n);
    NF_CHECK(nf_core_busy());
    fake_advance(300000000u); /* host times out and retries while it runs */
    fake_send(NF_MSG_PULSE, 5, p, n);
    /* the retry is answered BUSY with its own seq: the board is alive, the host waits on */
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.seq, 5);
    NF_CHECK_EQ(f.payload[0], NF_ERR_BUSY);
    NF_CHECK_EQ(f.payload[1], NF_MSG_PULSE);
    NF_CHECK_EQ(fake_pending_replies(), 0);
    /* another request meanwhile is BUSY and not cached */
    uint8_t q[4 + 6 * NF_CELLS];
    uint16_t m = one_pulse(q, 10, -1000, 10, false);
    fake_send(NF_MSG_PULSE, 6, q, m);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_BUSY);
    /* heartbeat and status are answered while busy */
    fake_send(NF_MSG_HEARTBEAT, 7, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[4], NF_STATE_PULSING);
    fake_send(NF_MSG_STATUS, 8, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_STATUS | NF_REPLY_BIT);
    NF_CHECK_EQ(f.payload[0], NF_STATE_PULSING);
    NF_CHECK_EQ(nf_get_u32(f.payload + 8), 1);
    fake_advance(800000000u); /* the pulse ends; the host watchdog does not fire meanwhile */
    NF_CHECK(!nf_core_busy());
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_PULSE | NF_REPLY_BIT);
    NF_CHECK_EQ(f.seq, 5);
    NF_CHECK(!fake_reply(&f));
    NF_CHECK_EQ(fake.pulses[fake_channel(9)], 1);
    NF_CHECK_EQ(fake.last_width_ns[fake_channel(9)], 1000000000u);
    /* the BUSY request, retried now, runs */
    fake_send(NF_MSG_PULSE, 6, q, m);
    fake_run();
    NF_CHECK_EQ(fake.pulses[fake_channel(10)], 1);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.watchdog_trips, 0);
}

static void test_safe_aborts_and_retry_gets_aborted(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 3, -7500, 500000, false);
    fake_send(NF_MSG_PULSE, 20, p, n);
    fake_advance(1000000u);
    NF_CHECK(fake.closed[fake_channel(3)]);
    fake_send(NF_MSG_SAFE, 21, NULL, 0);
    NF_CHECK(!fake.closed[fake_channel(3)]);
    NF_CHECK_EQ(fake.gate_mv[fake_channel(3)], 0);
    NF_CHECK_EQ(fake.bias_mv, 0);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.seq, 20);
    NF_CHECK_EQ(f.payload[0], NF_ERR_ABORTED);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.seq, 21);
    NF_CHECK_EQ(f.type, NF_MSG_SAFE | NF_REPLY_BIT);
    NF_CHECK(!fake.timer_armed);
    /* a retry of SAFE is the cached SAFE reply; it does nothing twice harmfully anyway */
    fake_send(NF_MSG_SAFE, 21, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.seq, 21);
    NF_CHECK_EQ(fake.pulses[fake_channel(3)], 1);
}

static void test_refused_frame_retry_is_cached_error(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 3, -15001, 100, false);
    fake_send(NF_MSG_PULSE, 30, p, n);
    fake_send(NF_MSG_PULSE, 30, p, n);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_LIMIT);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_LIMIT);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.retries_served, 1);
    NF_CHECK_EQ(st.frames_applied, 0);
}

static void test_corrupted_request_nak_then_retry(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    uint16_t n = one_pulse(p, 6, -2000, 20, false);
    static uint8_t frame[NF_MAX_FRAME], wire[NF_MAX_WIRE];
    memcpy(frame + NF_HEADER_SIZE, p, n);
    size_t w = nf_frame_finish(frame, NF_MSG_PULSE, 50, n, wire, sizeof wire);
    static uint8_t bad[NF_MAX_WIRE];
    memcpy(bad, wire, w);
    bad[10] = (uint8_t)(bad[10] == 0x01 ? 0x02 : 0x01); /* one corrupted byte */
    fake_send_wire(bad, w);
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.seq, NF_SEQ_UNKNOWN);
    NF_CHECK(f.payload[0] == NF_ERR_BAD_CRC || f.payload[0] == NF_ERR_FRAMING);
    NF_CHECK_EQ(fake.pulses[fake_channel(6)], 0);
    /* garbage glued in front of the retry, then the flush byte the host sends */
    static const uint8_t junk[] = {0x13, 0x37, 0x00};
    fake_send_wire(junk, sizeof junk);
    fake_send_wire(wire, w);
    fake_run();
    int ok = 0;
    while (fake_reply(&f)) {
        ok += f.type == (NF_MSG_PULSE | NF_REPLY_BIT) && f.seq == 50;
    }
    NF_CHECK_EQ(ok, 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(6)], 1);
}

int main(void)
{
    NF_RUN(test_retry_answered_from_cache_never_reapplied);
    NF_RUN(test_same_seq_other_content_is_new);
    NF_RUN(test_heartbeat_between_keeps_cache);
    NF_RUN(test_hello_clears_cache);
    NF_RUN(test_duplicate_during_long_pulse_busy);
    NF_RUN(test_safe_aborts_and_retry_gets_aborted);
    NF_RUN(test_refused_frame_retry_is_cached_error);
    NF_RUN(test_corrupted_request_nak_then_retry);
    NF_TEST_MAIN_END();
}
