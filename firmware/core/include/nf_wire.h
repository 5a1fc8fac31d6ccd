/* Little-endian field access on byte buffers (alignment-free, host-endian independent). */
#ifndef NF_WIRE_H
#define NF_WIRE_H

#include <stdint.h>
#include <string.h>

static inline uint16_t nf_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}
static inline int16_t nf_get_i16(const uint8_t *p)
{
    return (int16_t)nf_get_u16(p);
}
static inline uint32_t nf_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}
static inline uint64_t nf_get_u64(const uint8_t *p)
{
    return (uint64_t)nf_get_u32(p) | ((uint64_t)nf_get_u32(p + 4) << 32);
}
static inline void nf_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static inline void nf_put_i16(uint8_t *p, int16_t v)
{
    nf_put_u16(p, (uint16_t)v);
}
static inline void nf_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static inline void nf_put_i32(uint8_t *p, int32_t v)
{
    nf_put_u32(p, (uint32_t)v);
}
static inline void nf_put_f32(uint8_t *p, float f)
{
    uint32_t v;
    memcpy(&v, &f, sizeof v);
    nf_put_u32(p, v);
}
static inline float nf_get_f32(const uint8_t *p)
{
    uint32_t v = nf_get_u32(p);
    float f;
    memcpy(&f, &v, sizeof f);
    return f;
}

#endif /* NF_WIRE_H */
