/* LTC2688 16-channel 16-bit SoftSpan DAC: 24-bit SPI frames [command][data MSB][data LSB]. */
#ifndef NF_LTC2688_H
#define NF_LTC2688_H

#include <stdint.h>

#define NF_LTC2688_CMD_CODE(n) (0x00u + (n))
#define NF_LTC2688_CMD_SETTING(n) (0x10u + (n))
#define NF_LTC2688_CMD_CODE_UPDATE(n) (0x40u + (n))
#define NF_LTC2688_CMD_UPDATE(n) (0x60u + (n))
#define NF_LTC2688_CMD_CONFIG 0x70u
#define NF_LTC2688_CMD_UPDATE_ALL 0x7Cu
#define NF_LTC2688_CMD_NOOP 0xFFu
#define NF_LTC2688_READ 0x80u

/* SoftSpan codes of the channel-settings register (bits 2..0) */
enum { NF_LTC2688_SPAN_0_5 = 0, NF_LTC2688_SPAN_0_10, NF_LTC2688_SPAN_PM5, NF_LTC2688_SPAN_PM10,
       NF_LTC2688_SPAN_PM15 };

/* Code for mv in span [min_mv, max_mv]; saturates at the span ends. */
uint16_t nf_ltc2688_code(int32_t mv, int32_t min_mv, int32_t max_mv);
/* Inverse of nf_ltc2688_code, rounded to the nearest mV. */
int32_t nf_ltc2688_mv(uint16_t code, int32_t min_mv, int32_t max_mv);

void nf_ltc2688_set_span(uint8_t dev, uint8_t ch, uint8_t span);
/* Writes the input register of ch; update != 0 also moves it to the output at once. */
void nf_ltc2688_write(uint8_t dev, uint8_t ch, uint16_t code, int update);
/* nf_ltc2688_write for n channels: one datasheet frame each, issued as one bus batch. */
void nf_ltc2688_write_many(uint8_t dev, const uint8_t *ch, const uint16_t *code, uint8_t n,
                           int update);
void nf_ltc2688_update_all(uint8_t dev);
/* Reads a register back (two frames: the read command, then a no-op that clocks it out). */
uint16_t nf_ltc2688_read(uint8_t dev, uint8_t reg);

#endif
