#include "nf_frame.h"

#include "nf_cobs.h"
#include "nf_crc32.h"
#include "nf_wire.h"

enum nf_error_code nf_frame_parse(const uint8_t *d, size_t n, struct nf_frame *f, int32_t *value)
{
    f->version = 0;
    f->type = 0;
    f->seq = NF_SEQ_UNKNOWN;
    f->len = 0;
    f->payload = NULL;
    f->crc = 0;
    *value = 0;
    if (n < NF_FRAME_OVERHEAD) {
        *value = (int32_t)n;
        return NF_ERR_BAD_LENGTH;
    }
    uint32_t crc = nf_get_u32(d + n - NF_CRC_SIZE);
    if (nf_crc32(d, n - NF_CRC_SIZE) != crc) {
        return NF_ERR_BAD_CRC;
    }
    f->version = d[0];
    f->type = d[1];
    f->seq = nf_get_u16(d + 2);
    f->len = nf_get_u16(d + 4);
    f->crc = crc;
    f->payload = d + NF_HEADER_SIZE;
    if (f->version != NF_PROTOCOL_VERSION) {
        *value = f->version;
        return NF_ERR_VERSION;
    }
    if ((size_t)f->len != n - NF_FRAME_OVERHEAD) {
        *value = (int32_t)(n - NF_FRAME_OVERHEAD);
        return NF_ERR_BAD_LENGTH;
    }
    return NF_ERR_NONE;
}

size_t nf_frame_finish(uint8_t *frame, uint8_t type, uint16_t seq, uint16_t len, uint8_t *wire,
                       size_t wire_cap)
{
    frame[0] = NF_PROTOCOL_VERSION;
    frame[1] = type;
    nf_put_u16(frame + 2, seq);
    nf_put_u16(frame + 4, len);
    size_t body = NF_HEADER_SIZE + (size_t)len;
    nf_put_u32(frame + body, nf_crc32(frame, body));
    if (wire_cap < 1) {
        return 0;
    }
    size_t enc = nf_cobs_encode(frame, body + NF_CRC_SIZE, wire, wire_cap - 1);
    if (enc == 0) {
        return 0;
    }
    wire[enc] = 0x00;
    return enc + 1;
}

void nf_rx_reset(struct nf_rx *rx)
{
    rx->len = 0;
    rx->overflow = false;
}

enum nf_rx_event nf_rx_push(struct nf_rx *rx, uint8_t byte)
{
    if (byte == 0x00) {
        if (rx->overflow) {
            nf_rx_reset(rx);
            return NF_RX_OVERFLOW;
        }
        /* an empty collection is a flush from the sender, not a frame */
        return rx->len ? NF_RX_FRAME : NF_RX_NONE;
    }
    if (rx->overflow) {
        return NF_RX_NONE;
    }
    if (rx->len >= rx->cap) {
        rx->overflow = true;
        return NF_RX_NONE;
    }
    rx->buf[rx->len++] = byte;
    return NF_RX_NONE;
}
