/* CRC-32/ISO-HDLC (zlib): poly 0x04C11DB7 reflected, init and xorout 0xFFFFFFFF. */
#ifndef NF_CRC32_H
#define NF_CRC32_H

#include <stddef.h>
#include <stdint.h>

/* Continue a CRC: start with crc = 0, feed chunks, the result is the CRC of all of them. */
uint32_t nf_crc32_update(uint32_t crc, const uint8_t *data, size_t n);

static inline uint32_t nf_crc32(const uint8_t *data, size_t n)
{
    return nf_crc32_update(0u, data, n);
}

#endif /* NF_CRC32_H */
