/* Cost of the core itself per frame on this machine (fake hardware layer, no link): decode,
 * checks, scheduler, readout, reply encode. Prints JSON: medians over batches, in ns. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fake_hal.h"
#include "nf_wire.h"

#define BATCHES 9
#define FRAMES 20000

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static uint8_t wire[NF_MAX_WIRE];
static uint8_t frame[NF_MAX_FRAME];

static size_t build(uint8_t type, uint16_t seq, const uint8_t *payload, uint16_t len)
{
    memcpy(frame + NF_HEADER_SIZE, payload, len);
    return nf_frame_finish(frame, type, seq, len, wire, sizeof wire);
}

/* median ns per frame of `kind`: 0 pulse-read (new seq each), 1 retry (same seq), 2 read,
 * 3 a corrupted frame */
static double measure(int kind)
{
    uint8_t p[4 + 6 * NF_CELLS];
    nf_put_i16(p, 1000);
    nf_put_i16(p + 2, 0);
    for (uint16_t c = 0; c < NF_CELLS; c++) {
        nf_put_i16(p + 4 + 2 * c, (int16_t)(c % 2 ? -7500 : 7500));
        nf_put_u32(p + 4 + 2 * NF_CELLS + 4 * c, 100);
    }
    double per[BATCHES];
    for (int b = 0; b < BATCHES; b++) {
        fake_boot();
        size_t n = build(NF_MSG_PULSE_READ, 1, p, sizeof p);
        double t0 = now_ns();
        for (uint32_t i = 0; i < FRAMES; i++) {
            if (kind == 0) {
                n = build(NF_MSG_PULSE_READ, (uint16_t)(i % 0xFFFEu), p, sizeof p);
            } else if (kind == 2) {
                n = build(NF_MSG_READ, (uint16_t)(i % 0xFFFEu), p, 4);
            } else if (kind == 3) {
                n = build(NF_MSG_PULSE_READ, (uint16_t)i, p, sizeof p);
                wire[5] ^= 0x40;
            }
            nf_core_rx(wire, n);
            fake_run();
            fake_clear_output();
        }
        per[b] = (now_ns() - t0) / FRAMES;
    }
    qsort(per, BATCHES, sizeof per[0], cmp);
    return per[BATCHES / 2];
}

int main(void)
{
    double pr = measure(0), retry = measure(1), rd = measure(2), bad = measure(3);
    printf("{\"bench\": \"firmware_core\", \"board\": \"%s\", \"cells\": %u, \"batches\": %d, "
           "\"frames_per_batch\": %d, \"pulse_read_ns\": %.0f, \"retry_from_cache_ns\": %.0f, "
           "\"read_ns\": %.0f, \"corrupted_frame_ns\": %.0f, \"core_pulse_read_frames_per_s\": %.0f}\n",
           NF_BOARD_NAME, (unsigned)NF_CELLS, BATCHES, FRAMES, pr, retry, rd, bad, 1e9 / pr);
    return 0;
}
