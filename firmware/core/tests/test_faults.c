/* The core behind a faulty link: 10,000 pulse-and-read frames with 1 % of the bytes corrupted,
 * dropped or duplicated, in both directions. A stop-and-wait host retries each frame
 * with the same sequence number until a good reply arrives. Every frame must be applied
 * exactly once: never twice (a retry re-applying it) and never lost. */
#include <string.h>

#include "fake_hal.h"
#include "nf_cobs.h"
#include "nf_test.h"
#include "nf_wire.h"

#define FRAMES 10000u
#define MAX_ATTEMPTS 500 /* ~12 % of attempts get through both ways: P(500 fail) ~ 1e-28 */

static uint32_t rng_state = 0x9E3779B9u;
static uint32_t rng(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static uint32_t corrupted, dropped, duplicated;

/* Pass bytes through the faulty link: 1 % of the bytes hit, per byte 0.8 % corrupted,
 * 0.1 % dropped, 0.1 % doubled. */
static size_t faulty(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t o = 0;
    for (size_t i = 0; i < n; i++) {
        uint32_t r = rng() % 10000u;
        if (r < 80u) {
            out[o++] = (uint8_t)(in[i] ^ (uint8_t)(1u + rng() % 255u));
            corrupted++;
        } else if (r < 90u) {
            dropped++;
        } else if (r < 100u) {
            out[o++] = in[i];
            out[o++] = in[i];
            duplicated++;
        } else {
            out[o++] = in[i];
        }
    }
    return o;
}

static uint8_t host_rx[FAKE_OUT_CAP * 2];
static size_t host_rx_len;

/* Look for a good reply with `seq` in what the host has received; consume what was parsed. */
static bool host_find_reply(uint16_t seq, uint32_t *frames_applied)
{
    static uint8_t dec[NF_MAX_FRAME + 16];
    bool found = false;
    size_t start = 0;
    for (size_t i = 0; i < host_rx_len; i++) {
        if (host_rx[i] != 0) {
            continue;
        }
        size_t n = 0;
        struct nf_frame f;
        int32_t value;
        if (i > start && nf_cobs_decode(host_rx + start, i - start, dec, sizeof dec, &n) &&
            nf_frame_parse(dec, n, &f, &value) == NF_ERR_NONE && f.seq == seq &&
            f.type == (NF_MSG_PULSE_READ | NF_REPLY_BIT)) {
            *frames_applied = nf_get_u32(f.payload);
            found = true;
        }
        start = i + 1;
    }
    memmove(host_rx, host_rx + start, host_rx_len - start);
    host_rx_len -= start;
    return found;
}

static void test_every_frame_applied_exactly_once(void)
{
    fake_boot();
    static uint8_t frame[NF_MAX_FRAME], wire[NF_MAX_WIRE + 1], noisy[2 * NF_MAX_WIRE + 2];
    uint8_t p[4 + 6 * NF_CELLS];
    uint32_t retries = 0, worst = 0, twice = 0, lost = 0;
    for (uint32_t i = 0; i < FRAMES; i++) {
        nf_put_i16(p, 1000);
        nf_put_i16(p + 2, 0);
        for (uint16_t c = 0; c < NF_CELLS; c++) {
            nf_put_i16(p + 4 + 2 * c, (int16_t)((i + c) % 2 ? -7500 : 7500));
            nf_put_u32(p + 4 + 2 * NF_CELLS + 4 * c, 100);
        }
        uint16_t seq = (uint16_t)(i % 0xFFFFu); /* 0xFFFF is reserved */
        memcpy(frame + NF_HEADER_SIZE, p, sizeof p);
        wire[0] = 0; /* the flush byte a host puts before every request */
        size_t n = 1 + nf_frame_finish(frame, NF_MSG_PULSE_READ, seq, sizeof p, wire + 1,
                                       sizeof wire - 1);
        uint32_t applied = 0;
        bool ok = false;
        uint32_t attempts = 0;
        while (!ok && attempts < MAX_ATTEMPTS) {
            attempts++;
            size_t m = faulty(wire, n, noisy);
            nf_core_rx(noisy, m);
            fake_run();
            size_t back = faulty(fake.out, fake.out_len, host_rx + host_rx_len);
            host_rx_len += back;
            fake_clear_output();
            ok = host_find_reply(seq, &applied);
        }
        retries += attempts - 1;
        if (attempts > worst) {
            worst = attempts;
        }
        NF_CHECK(ok);
        uint32_t pulses = fake.pulses[fake_channel(0)];
        if (pulses > i + 1) {
            twice++;
        } else if (pulses < i + 1) {
            lost++;
        }
        if (ok && applied != i + 1) {
            twice += applied > i + 1;
            lost += applied < i + 1;
        }
        if (twice || lost) {
            break;
        }
    }
    NF_CHECK_EQ(twice, 0);
    NF_CHECK_EQ(lost, 0);
    struct nf_core_status st;
    nf_core_get_status(&st);
    NF_CHECK_EQ(st.frames_applied, FRAMES);
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        NF_CHECK_EQ(fake.pulses[ch], FRAMES);
    }
    NF_CHECK(corrupted > 10000u && dropped > 1000u && duplicated > 1000u); /* really bad */
    NF_CHECK(retries > 1000u);
    printf("     %u frames, %u retries (worst %u attempts), %u bytes corrupted, %u dropped, "
           "%u doubled; CRC errors %u, framing errors %u, served from cache %u\n",
           (unsigned)FRAMES, (unsigned)retries, (unsigned)worst, (unsigned)corrupted,
           (unsigned)dropped, (unsigned)duplicated, (unsigned)st.rx_crc_errors,
           (unsigned)st.rx_framing_errors, (unsigned)st.retries_served);
}

int main(void)
{
    NF_RUN(test_every_frame_applied_exactly_once);
    NF_TEST_MAIN_END();
}
