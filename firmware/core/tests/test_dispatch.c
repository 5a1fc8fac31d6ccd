/* Dispatcher: the error vectors byte for byte, every message type's reply, what reaches the
 * hardware for pulse frames, pulse-and-read, sweeps, compliance and the interlock. */
#include <string.h>

#include "fake_hal.h"
#include "hal.h"
#include "nf_test.h"
#include "nf_vectors.h"
#include "nf_wire.h"

static uint8_t buf[NF_MAX_WIRE + 64];
static uint8_t want[NF_MAX_WIRE + 64];

static uint16_t pulse_payload(uint8_t *p, const int16_t *amps, const uint32_t *widths)
{
    for (uint16_t i = 0; i < NF_CELLS; i++) {
        nf_put_i16(p + 2u * i, amps[i]);
        nf_put_u32(p + 2u * NF_CELLS + 4u * i, widths[i]);
    }
    return (uint16_t)(6u * NF_CELLS);
}

static void test_error_vectors(void)
{
    for (size_t i = 0; i < NF_VEC_COUNT(nf_vec_errors); i++) {
        const struct nf_vec_error *v = &nf_vec_errors[i];
        fake_boot();
        long n = fake_unhex(v->wire_hex, buf, sizeof buf);
        long nw = fake_unhex(v->reply_wire_hex, want, sizeof want);
        fake_send_wire(buf, (size_t)n);
        NF_CHECK_EQ(fake.out_len, nw);
        NF_CHECK(memcmp(fake.out, want, (size_t)nw) == 0);
        if (fake.out_len != (size_t)nw || memcmp(fake.out, want, (size_t)nw) != 0) {
            printf("  error vector %s differs\n", v->name);
        }
        /* nothing reached a gate */
        for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
            NF_CHECK_EQ(fake.pulses[ch], 0);
        }
        NF_CHECK_EQ(fake.max_abs_gate_mv, 0);
    }
}

static void test_request_vectors_reach_hardware(void)
{
    /* the pulse_request vector: amplitudes and widths land on the mapped channels */
    for (size_t i = 0; i < NF_VEC_COUNT(nf_vec_frames); i++) {
        const struct nf_vec_frame *v = &nf_vec_frames[i];
        if (strcmp(v->name, "pulse_request") != 0) {
            continue;
        }
        fake_boot();
        long n = fake_unhex(v->wire_hex, buf, sizeof buf);
        uint8_t payload[6 * NF_CELLS];
        fake_unhex(v->payload_hex, payload, sizeof payload);
        fake_send_wire(buf, (size_t)n);
        fake_run();
        struct nf_frame f;
        NF_CHECK(fake_reply(&f));
        NF_CHECK_EQ(f.type, NF_MSG_PULSE | NF_REPLY_BIT);
        NF_CHECK_EQ(f.seq, v->seq);
        NF_CHECK_EQ(nf_get_u32(f.payload), 1);
        NF_CHECK_EQ(nf_get_u32(f.payload + 4), 1000000);
        for (uint16_t cell = 0; cell < NF_CELLS; cell++) {
            int16_t amp = nf_get_i16(payload + 2 * cell);
            uint32_t w = nf_get_u32(payload + 2 * NF_CELLS + 4 * cell);
            uint8_t ch = fake_channel(cell);
            NF_CHECK_EQ(fake.pulses[ch], amp != 0 ? 1 : 0);
            if (amp != 0) {
                NF_CHECK_EQ(fake.last_pulse_mv[ch], amp);
                NF_CHECK_EQ(fake.last_width_ns[ch], (uint64_t)w * 1000u);
            }
            NF_CHECK(!fake.closed[ch]);
        }
        /* the DACs keep the amplitudes behind the open switches while frames stream, and
         * return to 0 V once the host pauses */
        fake_advance(20000000u);
        for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
            NF_CHECK_EQ(fake.gate_mv[ch], 0);
        }
    }
}

static void test_unchanged_amplitudes_are_not_rewritten(void)
{
    fake_boot();
    uint8_t p[6 * NF_CELLS];
    int16_t amps[NF_CELLS];
    uint32_t widths[NF_CELLS];
    for (uint16_t c = 0; c < NF_CELLS; c++) {
        amps[c] = -7500;
        widths[c] = 100;
    }
    pulse_payload(p, amps, widths);
    fake_send(NF_MSG_PULSE, 1, p, sizeof p);
    fake_run();
    uint32_t writes = fake.gate_writes;
    fake_send(NF_MSG_PULSE, 2, p, sizeof p);
    fake_run();
    NF_CHECK_EQ(fake.gate_writes, writes); /* same amplitudes: only the switches move */
    for (uint16_t c = 0; c < NF_CELLS; c++) {
        NF_CHECK_EQ(fake.pulses[fake_channel(c)], 2);
        NF_CHECK_EQ(fake.last_pulse_mv[fake_channel(c)], -7500);
    }
    amps[3] = 5000;
    pulse_payload(p, amps, widths);
    fake_send(NF_MSG_PULSE, 3, p, sizeof p);
    fake_run();
    NF_CHECK_EQ(fake.gate_writes, writes + 1);
    NF_CHECK_EQ(fake.last_pulse_mv[fake_channel(3)], 5000);
}

static void test_hello_info(void)
{
    fake_boot();
    fake_send(NF_MSG_HELLO, 3, NULL, 0);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_HELLO | NF_REPLY_BIT);
    NF_CHECK_EQ(f.payload[0], 1);
    NF_CHECK_EQ(f.payload[1], NF_BOARD_ROWS);
    NF_CHECK_EQ(f.payload[2], NF_BOARD_COLS);
    NF_CHECK_EQ(f.payload[3], NF_CAP_VIRTUAL_TIME | NF_CAP_PIPELINE);
    NF_CHECK_EQ(nf_get_u16(f.payload + 4), NF_MAX_PAYLOAD);
    NF_CHECK_EQ(f.payload[6], NF_PIPELINE_WINDOW);
    uint8_t fw_len = f.payload[12];
    NF_CHECK(fw_len == strlen(NF_FW_VERSION) && !memcmp(f.payload + 13, NF_FW_VERSION, fw_len));
    uint8_t board_len = f.payload[13 + fw_len];
    NF_CHECK(board_len == strlen(NF_BOARD_NAME) &&
             !memcmp(f.payload + 14 + fw_len, NF_BOARD_NAME, board_len));
    NF_CHECK_EQ(f.len, 14 + fw_len + board_len);

    fake_send(NF_MSG_INFO, 4, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.len, 32 + 4 * NF_TIA_GAIN_COUNT);
    NF_CHECK_EQ(nf_get_u16(f.payload), NF_LIMIT_VGS_MAX_ABS_MV);
    NF_CHECK_EQ(nf_get_u16(f.payload + 2), NF_LIMIT_READ_VGS_MAX_ABS_MV);
    NF_CHECK_EQ(nf_get_i16(f.payload + 4), NF_LIMIT_VDS_MIN_MV);
    NF_CHECK_EQ(nf_get_i16(f.payload + 6), NF_LIMIT_VDS_MAX_MV);
    NF_CHECK_EQ(nf_get_u32(f.payload + 8), NF_LIMIT_PULSE_WIDTH_MIN_NS / 1000u);
    NF_CHECK_EQ(nf_get_u32(f.payload + 12), NF_LIMIT_PULSE_WIDTH_MAX_NS / 1000u);
    NF_CHECK(nf_get_f32(f.payload + 16) == (float)NF_LIMIT_COMPLIANCE_A);
    NF_CHECK_EQ(nf_get_u32(f.payload + 20), NF_LIMIT_DUTY_CYCLE_MAX_PPM);
    NF_CHECK_EQ(nf_get_u32(f.payload + 24), NF_LIMIT_WATCHDOG_TIMEOUT_MS);
    NF_CHECK_EQ(f.payload[28], NF_TIA_GAIN_COUNT);
    NF_CHECK_EQ(f.payload[29], NF_ADC_BITS);
    static const float g[NF_TIA_GAIN_COUNT] = NF_TIA_GAINS_V_PER_A;
    NF_CHECK(nf_get_f32(f.payload + 32) == g[0]);
}

static void test_set_vds_and_read(void)
{
    fake_boot();
    uint8_t p[4];
    nf_put_i16(p, 1000);
    fake_send(NF_MSG_SET_VDS, 1, p, 2);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_SET_VDS | NF_REPLY_BIT);
    NF_CHECK_EQ(f.len, 0);
    NF_CHECK_EQ(fake.bias_mv, 1000);

    /* currents across the whole span of the array, one per cell */
    static const double span[NF_CELLS] = {1e-11, 3e-11, 1e-10, 4e-10, 1e-9, 5e-9, 1e-8, 7e-8,
                                          1e-7, 3e-7, 1e-6, 4e-6, 1e-5, 3e-5, 6e-5, 1e-4};
    for (uint16_t cell = 0; cell < NF_CELLS; cell++) {
        fake.current_a[fake_channel(cell)] = span[cell];
    }
    nf_put_i16(p, 500);
    nf_put_i16(p + 2, 0);
    fake_send(NF_MSG_READ, 2, p, 4);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_READ | NF_REPLY_BIT);
    NF_CHECK_EQ(f.len, 4 + 5 * NF_CELLS);
    NF_CHECK_EQ(fake.bias_mv, 500);
    for (uint16_t cell = 0; cell < NF_CELLS; cell++) {
        float got = nf_get_f32(f.payload + 4 + 4 * cell);
        double rel = (got - span[cell]) / span[cell];
        NF_CHECK(rel < 0.01 && rel > -0.01); /* 1 % everywhere from 10 pA to 100 uA */
        uint8_t r = f.payload[4 + 4 * NF_CELLS + cell];
        NF_CHECK((r & (NF_RANGE_OVER | NF_RANGE_UNDER)) == 0);
        NF_CHECK_EQ(r & NF_RANGE_GAIN_MASK, fake.gain[fake_channel(cell)]);
    }
    /* a second read at the same currents keeps the ranges: one conversion */
    uint32_t conv = fake.conversions;
    fake_send(NF_MSG_READ, 3, p, 4);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(fake.conversions - conv, 1);
    /* read gate bias is applied to every gate during the conversion only */
    nf_put_i16(p + 2, -2000);
    fake_send(NF_MSG_READ, 4, p, 4);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(fake.max_abs_gate_on_mv, 2000);
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        NF_CHECK(!fake.closed[ch]);
    }
}

static void test_under_and_over_range(void)
{
    fake_boot();
    fake.current_a[fake_channel(0)] = 1e-14; /* below the most sensitive range */
    uint8_t p[4];
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    fake_send(NF_MSG_READ, 1, p, 4);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK(f.payload[4 + 4 * NF_CELLS] & NF_RANGE_UNDER);
    NF_CHECK_EQ(f.payload[4 + 4 * NF_CELLS] & NF_RANGE_GAIN_MASK, NF_TIA_GAIN_COUNT - 1);
}

static void test_pulse_read_one_round_trip(void)
{
    fake_boot();
    uint8_t p[4 + 6 * NF_CELLS];
    int16_t amps[NF_CELLS] = {0};
    uint32_t widths[NF_CELLS] = {0};
    amps[5] = -7500;
    widths[5] = 100;
    amps[6] = 7500;
    widths[6] = 300;
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    pulse_payload(p + 4, amps, widths);
    uint64_t t0 = fake.now_ns;
    fake_send(NF_MSG_PULSE_READ, 9, p, sizeof p);
    NF_CHECK(nf_core_busy());
    NF_CHECK_EQ(fake_pending_replies(), 0); /* no reply before the pulses end */
    fake_run();
    NF_CHECK(!nf_core_busy());
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_PULSE_READ | NF_REPLY_BIT);
    NF_CHECK_EQ(f.seq, 9);
    NF_CHECK_EQ(nf_get_u32(f.payload), 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(5)], 1);
    NF_CHECK_EQ(fake.last_width_ns[fake_channel(5)], 100000);
    NF_CHECK_EQ(fake.last_width_ns[fake_channel(6)], 300000);
    NF_CHECK(fake.now_ns - t0 >= 300000);
    NF_CHECK_EQ(fake.bias_mv, 1000);
    NF_CHECK(!fake_reply(&f));
}

static void test_pulse_read_uniform(void)
{
    fake_boot();
    uint8_t p[8 + 2 * NF_CELLS] = {0};
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    nf_put_u32(p + 4, 250);
    nf_put_i16(p + 8 + 2 * 3, -7500);
    nf_put_i16(p + 8 + 2 * 9, 5000);
    fake_send(NF_MSG_PULSE_READ_UNIFORM, 11, p, sizeof p);
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_PULSE_READ_UNIFORM | NF_REPLY_BIT);
    NF_CHECK_EQ(f.seq, 11);
    NF_CHECK_EQ(f.len, 4 + 5 * NF_CELLS);
    NF_CHECK_EQ(nf_get_u32(f.payload), 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(3)], 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(9)], 1);
    NF_CHECK_EQ(fake.pulses[fake_channel(4)], 0);
    NF_CHECK_EQ(fake.last_width_ns[fake_channel(3)], 250000);
    NF_CHECK_EQ(fake.last_width_ns[fake_channel(9)], 250000);
    /* the one width is checked for the first pulsed cell, like a per-cell width */
    nf_put_u32(p + 4, 0);
    fake_send(NF_MSG_PULSE_READ_UNIFORM, 12, p, sizeof p);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_LIMIT);
    NF_CHECK_EQ(f.payload[2], NF_FIELD_WIDTH);
    NF_CHECK_EQ(nf_get_u16(f.payload + 4), 3);
    NF_CHECK_EQ(fake.pulses[fake_channel(3)], 1); /* nothing applied */
    /* the wrong length for the type */
    fake_send(NF_MSG_PULSE_READ_UNIFORM, 13, p, sizeof p - 2);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_BAD_LENGTH);
}

static void test_sweep(void)
{
    fake_boot();
    uint8_t p[10 + 2 * 5];
    p[0] = 1;
    p[1] = 2;
    nf_put_i16(p + 2, 1000);
    nf_put_u32(p + 4, 5000);
    nf_put_u16(p + 8, 5);
    static const int16_t pts[5] = {-10000, -5000, 0, 5000, 10000};
    for (int k = 0; k < 5; k++) {
        nf_put_i16(p + 10 + 2 * k, pts[k]);
    }
    uint8_t ch = fake_channel(1 * NF_BOARD_COLS + 2);
    fake.current_a[ch] = 2e-6;
    uint64_t t0 = fake.now_ns;
    fake_send(NF_MSG_SWEEP, 5, p, sizeof p);
    NF_CHECK(nf_core_busy());
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_SWEEP | NF_REPLY_BIT);
    NF_CHECK_EQ(f.len, 25);
    for (int k = 0; k < 5; k++) {
        float got = nf_get_f32(f.payload + 4 * k);
        NF_CHECK(got > 1.98e-6f && got < 2.02e-6f);
    }
    NF_CHECK(fake.now_ns - t0 >= 5u * 5000000u);
    NF_CHECK_EQ(fake.max_abs_gate_on_mv, 10000);
    NF_CHECK(!fake.closed[ch]);
    NF_CHECK_EQ(fake.gate_mv[ch], 0);
    for (uint16_t c = 0; c < NF_BOARD_CHANNELS; c++) {
        if (c != ch) {
            NF_CHECK_EQ(fake.pulses[c], 0);
        }
    }
}

static void test_compliance_interlock(void)
{
    fake_boot();
    fake.current_a[fake_channel(3)] = 2e-3; /* above the 1 mA compliance: the TIA clips */
    uint8_t p[4];
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    fake_send(NF_MSG_READ, 1, p, 4);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_COMPLIANCE);
    NF_CHECK_EQ(f.payload[2], NF_FIELD_CURRENT);
    NF_CHECK_EQ(nf_get_u16(f.payload + 4), 3);
    NF_CHECK_EQ(fake.bias_mv, 0);
    /* latched: gate-driving requests refused until SAFE */
    int16_t amps[NF_CELLS] = {0};
    uint32_t widths[NF_CELLS] = {0};
    amps[0] = -1000;
    widths[0] = 10;
    uint8_t pp[6 * NF_CELLS];
    pulse_payload(pp, amps, widths);
    fake_send(NF_MSG_PULSE, 2, pp, sizeof pp);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_INTERLOCK);
    NF_CHECK_EQ(fake.pulses[fake_channel(0)], 0);
    fake_send(NF_MSG_STATUS, 3, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK(f.payload[1] & NF_FLAG_INTERLOCK);
    fake_send(NF_MSG_SAFE, 4, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_SAFE | NF_REPLY_BIT);
    fake.current_a[fake_channel(3)] = 1e-6;
    fake_send(NF_MSG_PULSE, 5, pp, sizeof pp);
    fake_run();
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_PULSE | NF_REPLY_BIT);
    NF_CHECK_EQ(fake.pulses[fake_channel(0)], 1);
}

static void test_sweep_compliance_trips_the_interlock(void)
{
    fake_boot();
    uint8_t p[10 + 2 * 3];
    p[0] = 2;
    p[1] = 3;
    nf_put_i16(p + 2, 1000);
    nf_put_u32(p + 4, 1000);
    nf_put_u16(p + 8, 3);
    nf_put_i16(p + 10, -1000);
    nf_put_i16(p + 12, -2000);
    nf_put_i16(p + 14, -3000);
    fake.current_a[fake_channel(2 * NF_BOARD_COLS + 3)] = 5e-3;
    fake_send(NF_MSG_SWEEP, 1, p, sizeof p);
    fake_run();
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_COMPLIANCE);
    NF_CHECK_EQ(nf_get_u16(f.payload + 4), 0); /* the first sweep point */
    NF_CHECK_EQ(fake.bias_mv, 0);
    NF_CHECK(!fake.closed[fake_channel(2 * NF_BOARD_COLS + 3)]);
    fake_send(NF_MSG_SWEEP, 2, p, sizeof p);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_INTERLOCK);
    /* an ADC fault mid-sweep ends it with HARDWARE, gates at 0 V */
    fake_send(NF_MSG_SAFE, 3, NULL, 0);
    NF_CHECK(fake_reply(&f));
    fake.current_a[fake_channel(2 * NF_BOARD_COLS + 3)] = 1e-6;
    fake_send(NF_MSG_SWEEP, 4, p, sizeof p);
    fake.adc_fault = true;
    fake_run();
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_HARDWARE);
    NF_CHECK(!fake.closed[fake_channel(2 * NF_BOARD_COLS + 3)]);
}

static void test_overlong_frame_is_a_framing_error(void)
{
    fake_boot();
    static uint8_t junk[NF_MAX_WIRE + 100];
    memset(junk, 0x42, sizeof junk);
    fake_send_wire(junk, sizeof junk);
    NF_CHECK_EQ(fake_pending_replies(), 0); /* nothing until the delimiter */
    const uint8_t zero = 0;
    fake_send_wire(&zero, 1);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_FRAMING);
    NF_CHECK_EQ(f.seq, NF_SEQ_UNKNOWN);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.rx_framing_errors, 1);
    fake_send(NF_MSG_HEARTBEAT, 1, NULL, 0); /* and the next frame is fine */
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_HEARTBEAT | NF_REPLY_BIT);
}

static void test_reply_frames_are_never_answered(void)
{
    fake_boot();
    /* our own replies echoed back by a line in cooked mode must not start a ping-pong */
    fake_send(NF_MSG_HELLO | NF_REPLY_BIT, 1, NULL, 0);
    fake_send(NF_MSG_ERROR, 2, (const uint8_t *)"\x05\x42\x00\x00\xff\xff\x42\x00\x00\x00", 10);
    NF_CHECK_EQ(fake.out_len, 0);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.rx_framing_errors, 2);
    /* a real unknown request type is still answered */
    fake_send(0x42, 3, NULL, 0);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.payload[0], NF_ERR_UNKNOWN_TYPE);
}

static void test_adc_fault(void)
{
    fake_boot();
    fake.adc_fault = true;
    uint8_t p[4];
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    fake_send(NF_MSG_READ, 1, p, 4);
    struct nf_frame f;
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_ERROR);
    NF_CHECK_EQ(f.payload[0], NF_ERR_HARDWARE);
}

static void test_status_heartbeat_wait(void)
{
    fake_boot();
    struct nf_frame f;
    fake_send(NF_MSG_HEARTBEAT, 1, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_HEARTBEAT | NF_REPLY_BIT);
    NF_CHECK_EQ(f.len, 8);
    uint8_t p[8];
    uint64_t us = 10000ull * 1000000ull; /* 1e4 s of retention */
    nf_put_u32(p, (uint32_t)us);
    nf_put_u32(p + 4, (uint32_t)(us >> 32));
    fake_send(NF_MSG_WAIT, 2, p, 8);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.type, NF_MSG_WAIT | NF_REPLY_BIT);
    NF_CHECK_EQ(fake.idle_ns, us * 1000u);
    nf_core_poll();
    fake_send(NF_MSG_STATUS, 3, NULL, 0);
    NF_CHECK(fake_reply(&f));
    NF_CHECK_EQ(f.len, NF_STATUS_PAYLOAD_SIZE);
    NF_CHECK_EQ(nf_get_u32(f.payload + 12), 0); /* a long WAIT is no host silence */
    NF_CHECK(nf_get_u32(f.payload + 4) >= 10000000u);
    NF_CHECK_EQ(nf_get_u32(f.payload + 32), 1000000ull * NF_LIMIT_DUTY_CYCLE_MAX_PPM / 1000000u);
}

int main(void)
{
    NF_RUN(test_error_vectors);
    NF_RUN(test_request_vectors_reach_hardware);
    NF_RUN(test_unchanged_amplitudes_are_not_rewritten);
    NF_RUN(test_hello_info);
    NF_RUN(test_set_vds_and_read);
    NF_RUN(test_under_and_over_range);
    NF_RUN(test_pulse_read_one_round_trip);
    NF_RUN(test_pulse_read_uniform);
    NF_RUN(test_sweep);
    NF_RUN(test_compliance_interlock);
    NF_RUN(test_sweep_compliance_trips_the_interlock);
    NF_RUN(test_overlong_frame_is_a_framing_error);
    NF_RUN(test_reply_frames_are_never_answered);
    NF_RUN(test_adc_fault);
    NF_RUN(test_status_heartbeat_wait);
    NF_TEST_MAIN_END();
}
