/* libFuzzer target: the frame decoder and dispatcher, on the fake hardware layer.
 *
 * Input byte 0 picks the mode:
 *   even  the rest is a raw byte stream from the host (garbage, COBS, CRC, everything);
 *   odd   the rest is a list of requests [type][seq u16][len u16][payload...] that the harness
 *         frames with a correct CRC, so mutations reach the dispatcher, scheduler and limits
 *         instead of dying at the CRC check.
 * After every frame the pulse timer runs (to the end, or part way, so busy paths are hit).
 * Invariants checked on every input (a violation aborts = a finding):
 *   - no gate DAC is ever set beyond the board's |V_gs| limit, no bias beyond its range;
 *   - every byte the firmware sends is a well-formed frame with a valid CRC;
 *   - once the last request has completed and the host goes silent, every switch opens and
 *     every gate and the bias are 0 V within the watchdog timeout. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fake_hal.h"
#include "nf_cobs.h"
#include "nf_frame.h"
#include "nf_wire.h"

#define WD_NS ((uint64_t)NF_LIMIT_WATCHDOG_TIMEOUT_MS * 1000000u)

static void require(int ok, const char *what)
{
    if (!ok) {
        fprintf(stderr, "invariant violated: %s\n", what);
        abort();
    }
}

static void check_output(void)
{
    static uint8_t decoded[NF_MAX_FRAME + 16];
    size_t start = 0;
    for (size_t i = 0; i < fake.out_len; i++) {
        if (fake.out[i] != 0) {
            continue;
        }
        size_t n = 0;
        require(i > start, "empty reply frame");
        require(nf_cobs_decode(fake.out + start, i - start, decoded, sizeof decoded, &n),
                "reply is not valid COBS");
        struct nf_frame f;
        int32_t value;
        require(nf_frame_parse(decoded, n, &f, &value) == NF_ERR_NONE, "reply fails its CRC");
        require((f.type & NF_REPLY_BIT) != 0, "reply type without the reply bit");
        start = i + 1;
    }
    require(start == fake.out_len, "reply not terminated by a delimiter");
    fake_clear_output();
}

static void check_safety(void)
{
    require(fake.limit_violations == 0, "a gate or bias beyond the board limits");
    require(fake.max_abs_gate_mv <= NF_LIMIT_VGS_MAX_ABS_MV, "gate beyond |V_gs| limit");
}

static void after_frame(unsigned salt)
{
    if (salt % 3 == 0) {
        fake_advance((uint64_t)(salt % 7) * 100000u); /* part way: the op may still run */
    } else {
        fake_run();
    }
    check_output();
    check_safety();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static uint8_t frame[NF_MAX_FRAME + 16];
    static uint8_t wire[NF_MAX_WIRE + 16];
    if (size == 0) {
        return 0;
    }
    fake_boot();
    if ((data[0] & 1u) == 0) {
        size_t start = 1;
        for (size_t i = 1; i < size; i++) {
            if (data[i] == 0 || i + 1 == size) {
                nf_core_rx(data + start, i + 1 - start);
                after_frame((unsigned)(i - start));
                start = i + 1;
            }
        }
    } else {
        size_t i = 1;
        while (i + 5 <= size) {
            uint8_t type = data[i];
            uint16_t seq = nf_get_u16(data + i + 1);
            size_t len = nf_get_u16(data + i + 3);
            i += 5;
            if (len > size - i) {
                len = size - i;
            }
            if (len > NF_MAX_PAYLOAD) {
                len = NF_MAX_PAYLOAD;
            }
            memcpy(frame + NF_HEADER_SIZE, data + i, len);
            i += len;
            size_t n = nf_frame_finish(frame, type, seq, (uint16_t)len, wire, sizeof wire);
            require(n > 0, "a maximal frame does not fit the wire buffer");
            nf_core_rx(wire, n);
            after_frame((unsigned)(seq ^ len));
        }
    }
    /* the host goes silent once its last request has completed (while a pulse or sweep it
     * asked for runs, it is waiting, not silent): everything back at 0 V within the timeout */
    fake_run();
    check_output();
    fake_advance(WD_NS + 2000000u);
    check_output();
    check_safety();
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        require(!fake.closed[ch], "a switch still closed after the watchdog timeout");
        require(fake.gate_mv[ch] == 0, "a gate DAC not at 0 V after the watchdog timeout");
    }
    require(fake.bias_mv == 0, "drain bias not at 0 V after the watchdog timeout");
    return 0;
}
