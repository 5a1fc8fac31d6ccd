#include "nf_cobs.h"

size_t nf_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    if (cap == 0) {
        return 0;
    }
    size_t code_at = 0; /* where the current group's code byte goes */
    size_t o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] != 0) {
            if (o >= cap) {
                return 0;
            }
            out[o++] = in[i];
            code++;
        }
        if (in[i] == 0 || code == 0xFF) {
            out[code_at] = code;
            code = 1;
            code_at = o;
            /* canonical: a full block that ends the input opens no empty group */
            if (in[i] == 0 || i + 1 < n) {
                if (o >= cap) {
                    return 0;
                }
                o++;
            }
        }
    }
    if (code_at < o) {
        out[code_at] = code;
    }
    return o;
}

bool nf_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len)
{
    size_t i = 0;
    size_t o = 0;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0 || (size_t)code > n - i) {
            return false;
        }
        i++;
        for (uint8_t k = 1; k < code; k++) {
            if (in[i] == 0 || o >= cap) {
                return false;
            }
            out[o++] = in[i++];
        }
        if (code != 0xFF && i < n) {
            if (o >= cap) {
                return false;
            }
            out[o++] = 0;
        }
    }
    *out_len = o;
    return true;
}
