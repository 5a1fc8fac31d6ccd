/* Consistent Overhead Byte Stuffing (no 0x00 in the output; 0x00 delimits frames). */
#ifndef NF_COBS_H
#define NF_COBS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Encode n bytes into out (capacity cap). Returns the encoded length, or 0 if cap is too
 * small (a valid encoding is never empty). Does not append the delimiter. */
size_t nf_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);

/* Decode n bytes (no delimiter) into out (capacity cap). Returns false on invalid COBS or
 * overflow; *out_len gets the decoded length. in and out may be the same buffer. */
bool nf_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len);

#endif /* NF_COBS_H */
