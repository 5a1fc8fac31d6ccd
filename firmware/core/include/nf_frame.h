/* Frame layer: delimiter accumulation, COBS, header, CRC (PROTOCOL.md sections 1-2). */
#ifndef NF_FRAME_H
#define NF_FRAME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "nf_proto.h"

struct nf_frame {
    uint8_t version;
    uint8_t type;
    uint16_t seq; /* NF_SEQ_UNKNOWN when the header cannot be trusted */
    uint16_t len;
    const uint8_t *payload;
    uint32_t crc;
};

/* Check a decoded frame (steps 2-5 of PROTOCOL.md section 2). Returns NF_ERR_NONE or the
 * error code; *f is filled as far as it can be trusted (value = what to report). */
enum nf_error_code nf_frame_parse(const uint8_t *decoded, size_t n, struct nf_frame *f,
                                  int32_t *value);

/* Build a reply in `frame` (payload already at frame + NF_HEADER_SIZE, `len` bytes), then
 * COBS-encode it plus the 0x00 delimiter into `wire`. Returns the wire length, 0 if it does
 * not fit. */
size_t nf_frame_finish(uint8_t *frame, uint8_t type, uint16_t seq, uint16_t len, uint8_t *wire,
                       size_t wire_cap);

/* Delimiter accumulator: collects bytes until 0x00. */
struct nf_rx {
    uint8_t *buf;
    size_t cap;
    size_t len;
    bool overflow;
};

enum nf_rx_event { NF_RX_NONE, NF_RX_FRAME, NF_RX_OVERFLOW };

/* Feed one byte. NF_RX_FRAME: buf[0..len) holds one encoded frame (reset with
 * nf_rx_reset()); NF_RX_OVERFLOW: a frame longer than cap was discarded. */
enum nf_rx_event nf_rx_push(struct nf_rx *rx, uint8_t byte);
void nf_rx_reset(struct nf_rx *rx);

#endif /* NF_FRAME_H */
