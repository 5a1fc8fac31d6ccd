/* Pipelined streams (PROTOCOL.md section 3a): up to NF_PIPELINE_WINDOW requests in flight,
 * answered in arrival order; a stream frame runs only right after its predecessor; the retry
 * cache answers any of the last NF_PIPELINE_WINDOW requests without applying it again. */
#include <string.h>

#include "fake_hal.h"
#include "nf_test.h"
#include "nf_wire.h"

#define UNIFORM_LEN (8u + 2u * NF_CELLS)
#define STREAM(type) ((uint8_t)((type) | NF_STREAM_BIT))

/* A PULSE_READ_UNIFORM payload pulsing one cell; `tag` makes every frame's content differ. */
static uint16_t uniform(uint8_t *p, uint16_t cell, int16_t mv, uint32_t us)
{
    memset(p, 0, UNIFORM_LEN);
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    nf_put_u32(p + 4, us);
    nf_put_i16(p + 8 + 2u * cell, mv);
    return (uint16_t)UNIFORM_LEN;
}

static uint32_t applied(void)
{
    struct nf_core_status st;
    nf_core_get_status(&st);
    return st.frames_applied;
}

static uint16_t next_seq(uint16_t s)
{
    return s == NF_SEQ_UNKNOWN - 1u ? 0 : (uint16_t)(s + 1u);
}

/* Frame k of a stream starting at seq s0 pulses cell k % NF_CELLS. */
static void send_stream_frame(uint16_t s0, unsigned k, uint32_t us)
{
    uint8_t p[UNIFORM_LEN];
    uint16_t seq = s0;
    for (unsigned i = 0; i < k; i++) {
        seq = next_seq(seq);
    }
    uint16_t n = uniform(p, (uint16_t)(k % NF_CELLS), (int16_t)(-1000 - (int)k), us);
    fake_send(k == 0 ? NF_MSG_PULSE_READ_UNIFORM : STREAM(NF_MSG_PULSE_READ_UNIFORM), seq, p, n);
}

static void test_window_in_flight_answered_in_order(void)
{
    fake_boot();
    const uint16_t s0 = 200;
    /* a 1 ms pulse each: the rest arrive while the first runs and wait their turn */
    for (unsigned k = 0; k < NF_PIPELINE_WINDOW; k++) {
        send_stream_frame(s0, k, 1000);
    }
    NF_CHECK(nf_core_busy());
    NF_CHECK_EQ(fake_pending_replies(), 0); /* nothing refused BUSY */
    fake_run();
    struct nf_frame f;
    for (unsigned k = 0; k < NF_PIPELINE_WINDOW; k++) {
        NF_CHECK(fake_reply(&f));
        NF_CHECK_EQ(f.seq, s0 + k);
        NF_CHECK_EQ(f.type, (k == 0 ? NF_MSG_PULSE_READ_UNIFORM
                                    : STREAM(NF_MSG_PULSE_READ_UNIFORM)) | NF_REPLY_BIT);
        NF_CHECK_EQ(nf_get_u32(f.payload), k + 1u); /* frames_applied, one by one */
        NF_CHECK_EQ(fake.pulses[fake_channel((uint16_t)(k % NF_CELLS))], 1);
    }
    NF_CHECK(!fake_reply(&f));
    NF_CHECK_EQ(applied(), NF_PIPELINE_WINDOW);
}

static void test_queue_full_is_busy_and_not_applied(void)
{
    fake_boot();
    for (unsigned k = 0; k < NF_PIPELINE_WINDOW + 1u; k++) {
        send_stream_frame(10, k, 1000);
    }
    /* one running, W-1 queued: the last one is refused at once */
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_BUSY);
    NF_CHECK_EQ(f.seq, 10 + NF_PIPELINE_WINDOW);
    fake_run();
    NF_CHECK_EQ(applied(), NF_PIPELINE_WINDOW);
    /* re-sent now, it runs: BUSY was not cached */
    fake_clear_output();
    send_stream_frame(10, NF_PIPELINE_WINDOW, 1000);
    fake_run();
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.seq, 10 + NF_PIPELINE_WINDOW);
    NF_CHECK_EQ(nf_get_u32(f.payload), NF_PIPELINE_WINDOW + 1u);
}

static void test_lost_frame_never_lets_the_next_run_first(void)
{
    fake_boot();
    send_stream_frame(500, 0, 10);
    fake_run();
    /* frame 1 is lost on the way: 2 and 3 arrive and must not run */
    send_stream_frame(500, 2, 10);
    send_stream_frame(500, 3, 10);
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f)); /* frame 0 */
    for (unsigned k = 2; k <= 3; k++) {
        NF_CHECK(fake_reply(&f));
        NF_CHECK_EQ(f.type, NF_MSG_ERROR);
        NF_CHECK_EQ(f.seq, 500 + k);
        NF_CHECK_EQ(f.payload[0], NF_ERR_ORDER);
        NF_CHECK_EQ(f.payload[1], STREAM(NF_MSG_PULSE_READ_UNIFORM));
        NF_CHECK_EQ((int32_t)nf_get_u32(f.payload + 6), 500); /* the last request accepted */
        NF_CHECK_EQ(fake.pulses[fake_channel((uint16_t)k)], 0);
    }
    NF_CHECK_EQ(applied(), 1);
    /* the host re-sends 1, 2, 3 in order: each runs once, in order */
    for (unsigned k = 1; k <= 3; k++) {
        send_stream_frame(500, k, 10);
    }
    fake_run();
    for (unsigned k = 1; k <= 3; k++) {
        NF_CHECK(fake_reply(&f));
        NF_CHECK_EQ(f.seq, 500 + k);
        NF_CHECK_EQ(nf_get_u32(f.payload), k + 1u);
    }
    NF_CHECK_EQ(applied(), 4);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.retries_served, 0); /* ORDER refusals were not cached */
}

static void test_refused_frame_stops_the_stream(void)
{
    fake_boot();
    uint8_t p[UNIFORM_LEN];
    send_stream_frame(40, 0, 10);
    uint16_t n = uniform(p, 1, -15001, 10); /* beyond the limit: LIMIT, nothing applied */
    fake_send(STREAM(NF_MSG_PULSE_READ_UNIFORM), 41, p, n);
    send_stream_frame(40, 2, 10);
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_LIMIT);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_ORDER); /* its predecessor was refused, not accepted */
    NF_CHECK_EQ(applied(), 1);
}

static void test_cache_answers_the_whole_window(void)
{
    fake_boot();
    const uint16_t s0 = 0xFFFB; /* the stream wraps from 0xFFFE to 0 */
    static uint8_t first[NF_PIPELINE_WINDOW][NF_MAX_WIRE];
    static size_t first_len[NF_PIPELINE_WINDOW];
    for (unsigned k = 0; k < NF_PIPELINE_WINDOW; k++) {
        size_t before = fake.out_len;
        send_stream_frame(s0, k, 10);
        fake_run();
        NF_CHECK(fake.out_len - before <= sizeof first[k]);
        first_len[k] = fake.out_len - before;
        memcpy(first[k], fake.out + before, first_len[k]);
    }
    NF_CHECK_EQ(applied(), NF_PIPELINE_WINDOW);
    /* every reply of the window lost: the host re-sends all of them, oldest first */
    for (unsigned k = 0; k < NF_PIPELINE_WINDOW; k++) {
        fake_clear_output();
        fake.current_a[fake_channel((uint16_t)(k % NF_CELLS))] *= 3.0; /* a re-read would differ */
        send_stream_frame(s0, k, 10);
        fake_run();
        NF_CHECK_EQ(fake.out_len, first_len[k]);
        NF_CHECK(memcmp(fake.out, first[k], first_len[k]) == 0);
    }
    NF_CHECK_EQ(applied(), NF_PIPELINE_WINDOW);
    for (unsigned k = 0; k < NF_PIPELINE_WINDOW; k++) {
        NF_CHECK_EQ(fake.pulses[fake_channel((uint16_t)(k % NF_CELLS))], 1);
    }
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.retries_served, NF_PIPELINE_WINDOW);
    /* two more requests push frames 0 and 1 out of the window: frame 1 is no longer a retry,
     * and as a stream frame whose predecessor is not the last accepted one it is refused,
     * not applied again (a host never re-sends further back than its window) */
    send_stream_frame(s0, NF_PIPELINE_WINDOW, 10);
    send_stream_frame(s0, NF_PIPELINE_WINDOW + 1u, 10);
    fake_run();
    fake_clear_output();
    send_stream_frame(s0, 1, 10);
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_ORDER);
    NF_CHECK_EQ(applied(), NF_PIPELINE_WINDOW + 2u);
}

static void test_retry_of_queued_frame_runs_once(void)
{
    fake_boot();
    send_stream_frame(70, 0, 1000);
    send_stream_frame(70, 1, 1000);
    send_stream_frame(70, 1, 1000); /* the host re-sent it before its reply came */
    fake_run();
    struct nf_frame f;
    int replies_1 = 0;
    while (fake_reply(&f)) {
        replies_1 += f.seq == 71;
        NF_CHECK(f.type != NF_MSG_ERROR);
    }
    NF_CHECK_EQ(replies_1, 2); /* the second from the cache */
    NF_CHECK_EQ(applied(), 2);
    NF_CHECK_EQ(fake.pulses[fake_channel(1)], 1);
}

static void test_safe_drops_the_queue_and_ends_the_stream(void)
{
    fake_boot();
    for (unsigned k = 0; k < 4; k++) {
        send_stream_frame(90, k, 100000);
    }
    fake_advance(1000000u);
    fake_send(NF_MSG_SAFE, 200, NULL, 0);
    fake_run();
    NF_CHECK_EQ(applied(), 1); /* the queued three never ran */
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_ABORTED);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_SAFE | NF_REPLY_BIT);
    NF_CHECK(!fake_reply(&f));
    /* frame 1 re-sent after SAFE: its predecessor's stream has ended */
    send_stream_frame(90, 1, 10);
    fake_run();
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_ORDER);
    NF_CHECK_EQ(applied(), 1);
}

static void test_stream_bit_only_on_pulse_requests(void)
{
    fake_boot();
    fake_send(STREAM(NF_MSG_READ), 1, (const uint8_t *)"\xe8\x03\x00\x00", 4);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_UNKNOWN_TYPE);
    /* a READ is accepted too: a stream frame may follow it */
    fake_send(NF_MSG_READ, 2, (const uint8_t *)"\xe8\x03\x00\x00", 4);
    send_stream_frame(3, 0, 10); /* seq 3 as a plain frame ... */
    uint8_t p[UNIFORM_LEN];
    uint16_t n = uniform(p, 5, -2000, 10);
    fake_send(STREAM(NF_MSG_PULSE_READ_UNIFORM), 4, p, n); /* ... then the stream */
    fake_run();
    NF_CHECK_EQ(applied(), 2);
}

int main(void)
{
    NF_RUN(test_window_in_flight_answered_in_order);
    NF_RUN(test_queue_full_is_busy_and_not_applied);
    NF_RUN(test_lost_frame_never_lets_the_next_run_first);
    NF_RUN(test_refused_frame_stops_the_stream);
    NF_RUN(test_cache_answers_the_whole_window);
    NF_RUN(test_retry_of_queued_frame_runs_once);
    NF_RUN(test_safe_drops_the_queue_and_ends_the_stream);
    NF_RUN(test_stream_bit_only_on_pulse_requests);
    NF_TEST_MAIN_END();
}
