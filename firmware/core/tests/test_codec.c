/* Codec against the byte-exact vectors: CRC, COBS, every frame of PROTOCOL.md, and the
 * delimiter accumulator's resynchronisation. */
#include <string.h>

#include "fake_hal.h"
#include "nf_cobs.h"
#include "nf_crc32.h"
#include "nf_frame.h"
#include "nf_test.h"
#include "nf_vectors.h"

static uint8_t a[2048], b[2048], c[2048];

static void test_crc_vectors(void)
{
    for (size_t i = 0; i < NF_VEC_COUNT(nf_vec_crc); i++) {
        long n = fake_unhex(nf_vec_crc[i].data_hex, a, sizeof a);
        NF_CHECK(n >= 0);
        NF_CHECK_EQ(nf_crc32(a, (size_t)n), nf_vec_crc[i].crc);
        /* chunked updates give the same CRC */
        size_t half = (size_t)n / 2;
        NF_CHECK_EQ(nf_crc32_update(nf_crc32(a, half), a + half, (size_t)n - half),
                    nf_vec_crc[i].crc);
    }
}

static void test_cobs_vectors(void)
{
    for (size_t i = 0; i < NF_VEC_COUNT(nf_vec_cobs); i++) {
        const struct nf_vec_cobs *v = &nf_vec_cobs[i];
        long ne = fake_unhex(v->encoded_hex, a, sizeof a);
        size_t nd = 0;
        if (!v->valid) {
            NF_CHECK(!nf_cobs_decode(a, (size_t)ne, b, sizeof b, &nd));
            continue;
        }
        long n = fake_unhex(v->decoded_hex, b, sizeof b);
        size_t enc = nf_cobs_encode(b, (size_t)n, c, sizeof c);
        NF_CHECK_EQ(enc, ne);
        NF_CHECK(memcmp(c, a, (size_t)ne) == 0);
        NF_CHECK(memchr(c, 0, enc) == NULL);
        NF_CHECK(enc <= NF_COBS_MAX_ENCODED((size_t)n));
        NF_CHECK(nf_cobs_decode(a, (size_t)ne, c, sizeof c, &nd));
        NF_CHECK_EQ(nd, n);
        NF_CHECK(memcmp(c, b, nd) == 0);
        /* in place */
        memcpy(c, a, (size_t)ne);
        NF_CHECK(nf_cobs_decode(c, (size_t)ne, c, sizeof c, &nd));
        NF_CHECK(memcmp(c, b, nd) == 0);
        /* too small an output buffer is refused, never overrun */
        if (n > 0) {
            NF_CHECK_EQ(nf_cobs_encode(b, (size_t)n, c, (size_t)ne - 1), 0);
            NF_CHECK(!nf_cobs_decode(a, (size_t)ne, c, (size_t)n - 1, &nd));
        }
    }
    /* the non-canonical trailing 01 group decodes to the same bytes */
    for (size_t k = 0; k < 254; k++) {
        b[k] = (uint8_t)(k + 1);
    }
    size_t enc = nf_cobs_encode(b, 254, a, sizeof a);
    a[enc] = 0x01;
    size_t nd = 0;
    NF_CHECK(nf_cobs_decode(a, enc + 1, c, sizeof c, &nd));
    NF_CHECK_EQ(nd, 254);
}

static void test_frame_vectors(void)
{
    for (size_t i = 0; i < NF_VEC_COUNT(nf_vec_frames); i++) {
        const struct nf_vec_frame *v = &nf_vec_frames[i];
        long np = fake_unhex(v->payload_hex, b + NF_HEADER_SIZE, sizeof b - 16);
        long nw = fake_unhex(v->wire_hex, a, sizeof a);
        size_t n = nf_frame_finish(b, v->type, v->seq, (uint16_t)np, c, sizeof c);
        NF_CHECK_EQ(n, nw);
        NF_CHECK(memcmp(c, a, (size_t)nw) == 0);
        if (n != (size_t)nw || memcmp(c, a, (size_t)nw) != 0) {
            printf("  vector %s differs\n", v->name);
        }
        /* decode the wire form back */
        long nf = fake_unhex(v->frame_hex, c, sizeof c);
        size_t nd = 0;
        NF_CHECK(a[nw - 1] == 0);
        NF_CHECK(nf_cobs_decode(a, (size_t)nw - 1, b, sizeof b, &nd));
        NF_CHECK_EQ(nd, nf);
        NF_CHECK(memcmp(b, c, nd) == 0);
        struct nf_frame f;
        int32_t value;
        NF_CHECK_EQ(nf_frame_parse(b, nd, &f, &value), NF_ERR_NONE);
        NF_CHECK_EQ(f.type, v->type);
        NF_CHECK_EQ(f.seq, v->seq);
        NF_CHECK_EQ(f.len, np);
    }
}

static void test_parse_errors(void)
{
    struct nf_frame f;
    int32_t value;
    uint8_t frame[32];
    size_t n = nf_frame_finish(frame, NF_MSG_HELLO, 7, 0, a, sizeof a);
    size_t nd = 0;
    NF_CHECK(nf_cobs_decode(a, n - 1, b, sizeof b, &nd));
    for (size_t byte = 0; byte < nd; byte++) {
        for (int bit = 0; bit < 8; bit++) {
            memcpy(c, b, nd);
            c[byte] ^= (uint8_t)(1u << bit);
            /* every single-bit error is caught by the CRC */
            NF_CHECK_EQ(nf_frame_parse(c, nd, &f, &value), NF_ERR_BAD_CRC);
            NF_CHECK_EQ(f.seq, NF_SEQ_UNKNOWN);
        }
    }
    NF_CHECK_EQ(nf_frame_parse(b, 9, &f, &value), NF_ERR_BAD_LENGTH);
    NF_CHECK_EQ(f.seq, NF_SEQ_UNKNOWN);
}

static void test_rx_resync(void)
{
    uint8_t buf[64];
    struct nf_rx rx = {buf, sizeof buf, 0, false};
    int frames = 0, overflows = 0;
    /* garbage, a flush, then a frame */
    const uint8_t stream[] = {0x55, 0x66, 0x00, 0x00, 0x00, 0x03, 0x11, 0x22, 0x00};
    for (size_t i = 0; i < sizeof stream; i++) {
        enum nf_rx_event ev = nf_rx_push(&rx, stream[i]);
        if (ev == NF_RX_FRAME) {
            frames++;
            if (frames == 2) {
                NF_CHECK_EQ(rx.len, 3);
                NF_CHECK_EQ(rx.buf[0], 0x03);
            }
            nf_rx_reset(&rx);
        }
    }
    NF_CHECK_EQ(frames, 2); /* the garbage collection and the frame; empty ones ignored */
    /* an overlong collection is discarded up to the next delimiter */
    for (int i = 0; i < 200; i++) {
        NF_CHECK_EQ(nf_rx_push(&rx, 0x42), NF_RX_NONE);
    }
    if (nf_rx_push(&rx, 0) == NF_RX_OVERFLOW) {
        overflows++;
    }
    NF_CHECK_EQ(overflows, 1);
    NF_CHECK_EQ(nf_rx_push(&rx, 0x01), NF_RX_NONE);
    NF_CHECK_EQ(nf_rx_push(&rx, 0x00), NF_RX_FRAME);
    NF_CHECK_EQ(rx.len, 1);
}

int main(void)
{
    NF_RUN(test_crc_vectors);
    NF_RUN(test_cobs_vectors);
    NF_RUN(test_frame_vectors);
    NF_RUN(test_parse_errors);
    NF_RUN(test_rx_resync);
    NF_TEST_MAIN_END();
}
