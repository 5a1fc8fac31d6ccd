#include "analog_board.h"

#include "ad7606.h"
#include "adg1414.h"
#include "ltc2688.h"
#include "spi_bus.h"

static const uint8_t channel_of_cell[NF_BOARD_ROWS * NF_BOARD_COLS] = NF_CHANNEL_OF_CELL;
static const float tia_gain[NF_TIA_GAIN_COUNT] = NF_TIA_GAINS_V_PER_A;
static uint32_t switch_mask;
/* Last code written to each gate DAC channel (-1: unknown, write it). The DAC holds its code,
 * so rewriting an unchanged one only costs SPI time (and bridge bytes on emulated boards). */
static int32_t gate_code[NF_BOARD_CHANNELS];
/* Gate codes staged behind open switches, written as one bus batch before the next edge. */
static uint8_t staged_ch[NF_BOARD_CHANNELS];
static uint16_t staged_code[NF_BOARD_CHANNELS];
static uint8_t staged_count;

#define ADC_PER NF_ADC_CHANNELS_PER_DEVICE
#define ADC_BUSY_TRIES 100u
_Static_assert(NF_ADC_DEVICES >= 1 && NF_ADC_DEVICES <= 2, "the board has chip selects for two AD7606");

void nf_board_flush_gates(void)
{
    if (staged_count) {
        nf_ltc2688_write_many(NF_DEV_GATE_DAC, staged_ch, staged_code, staged_count, 1);
        staged_count = 0;
    }
}

uint8_t nf_board_staged_gates(void)
{
    return staged_count;
}

static bool gate_mv_ok(uint8_t channel, int32_t mv)
{
    return channel < NF_BOARD_CHANNELS && mv <= NF_LIMIT_VGS_MAX_ABS_MV && mv >= -NF_LIMIT_VGS_MAX_ABS_MV;
}

int nf_board_stage_gate_mv(uint8_t channel, int32_t mv)
{
    if (!gate_mv_ok(channel, mv)) {
        return -1;
    }
    if (switch_mask >> channel & 1u) { /* a gate that is on follows its DAC at once */
        return nf_board_set_gate_mv(channel, mv);
    }
    uint16_t code = nf_ltc2688_code(mv, NF_DAC_SPAN_MIN_MV, NF_DAC_SPAN_MAX_MV);
    if (gate_code[channel] == (int32_t)code) {
        return 0;
    }
    gate_code[channel] = code; /* what the DAC holds once the batch is out */
    for (uint8_t i = 0; i < staged_count; i++) {
        if (staged_ch[i] == channel) {
            staged_code[i] = code;
            return 0;
        }
    }
    staged_ch[staged_count] = channel;
    staged_code[staged_count] = code;
    staged_count++;
    return 0;
}

void nf_board_set_switches(uint32_t mask)
{
    nf_board_flush_gates(); /* the staged codes reach the DACs before any switch closes */
    switch_mask = mask & ((NF_BOARD_CHANNELS >= 32) ? 0xFFFFFFFFu : ((1u << NF_BOARD_CHANNELS) - 1u));
    nf_adg1414_set(NF_DEV_SWITCH, switch_mask, NF_SWITCH_DEVICES);
}

uint32_t nf_board_switches(void)
{
    return switch_mask;
}

int nf_board_set_gate_mv(uint8_t channel, int32_t mv)
{
    if (!gate_mv_ok(channel, mv)) {
        return -1;
    }
    nf_board_flush_gates(); /* in the order the core asked */
    uint16_t code = nf_ltc2688_code(mv, NF_DAC_SPAN_MIN_MV, NF_DAC_SPAN_MAX_MV);
    if (gate_code[channel] != (int32_t)code) {
        nf_ltc2688_write(NF_DEV_GATE_DAC, channel, code, 1);
        gate_code[channel] = code;
    }
    return 0;
}

int nf_board_set_vds_mv(int32_t mv)
{
    if (mv < NF_LIMIT_VDS_MIN_MV || mv > NF_LIMIT_VDS_MAX_MV) {
        return -1;
    }
    nf_board_flush_gates();
    nf_ltc2688_write(NF_DEV_BIAS_DAC, NF_BIAS_DAC_CHANNEL,
                     nf_ltc2688_code(mv, NF_BIAS_DAC_SPAN_MIN_MV, NF_BIAS_DAC_SPAN_MAX_MV), 1);
    return 0;
}

void nf_board_safe(void)
{
    /* Switches first: the gates go to 0 V at once, whatever the DACs still hold (codes still
     * staged never reach them). And every DAC code is written again, not trusted from the
     * cache: this is the path of last resort. */
    staged_count = 0;
    nf_board_set_switches(0);
    uint8_t ch_list[NF_BOARD_CHANNELS];
    uint16_t zero[NF_BOARD_CHANNELS];
    uint16_t code0 = nf_ltc2688_code(0, NF_DAC_SPAN_MIN_MV, NF_DAC_SPAN_MAX_MV);
    for (uint8_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        ch_list[ch] = ch;
        zero[ch] = code0;
        gate_code[ch] = code0;
    }
    nf_ltc2688_write_many(NF_DEV_GATE_DAC, ch_list, zero, NF_BOARD_CHANNELS, 1);
    nf_board_set_vds_mv(NF_LIMIT_VDS_MIN_MV > 0 ? NF_LIMIT_VDS_MIN_MV : 0);
}

void nf_board_set_gains(const uint8_t gain_index[NF_BOARD_CHANNELS])
{
    uint32_t word = 0;
    for (uint8_t ch = 0; ch < NF_BOARD_CHANNELS && ch < 16; ch++) {
        uint32_t g = gain_index[ch] < NF_TIA_GAIN_COUNT ? gain_index[ch] : NF_TIA_GAIN_COUNT - 1;
        word |= g << (2 * ch);
    }
    uint8_t tx[4] = {(uint8_t)(word >> 24), (uint8_t)(word >> 16), (uint8_t)(word >> 8), (uint8_t)word};
    nf_board_flush_gates();
    nf_spi_write(NF_DEV_GAIN, tx, sizeof tx);
}

int nf_board_convert(int16_t codes[NF_BOARD_CHANNELS])
{
    static const uint8_t devs[2] = {NF_DEV_ADC0, NF_DEV_ADC1};
    int16_t out[2][8];
    nf_board_flush_gates();
    if (nf_ad7606_sample(devs, NF_ADC_DEVICES, out, ADC_BUSY_TRIES) != 0) {
        return -1;
    }
    for (uint8_t d = 0; d < NF_ADC_DEVICES; d++) {
        for (uint8_t i = 0; i < ADC_PER && d * ADC_PER + i < NF_BOARD_CHANNELS; i++) {
            codes[d * ADC_PER + i] = out[d][i];
        }
    }
    return 0;
}

float nf_board_code_to_amps(int16_t code, uint8_t g)
{
    if (g >= NF_TIA_GAIN_COUNT) {
        g = NF_TIA_GAIN_COUNT - 1;
    }
    float volts = (float)code * (float)NF_ADC_RANGE_V / (float)(1 << (NF_ADC_BITS - 1));
    return volts / tia_gain[g];
}

uint8_t nf_board_channel_of_cell(uint8_t row, uint8_t col)
{
    return channel_of_cell[row * NF_BOARD_COLS + col];
}

void nf_board_init(void)
{
    staged_count = 0;
    for (uint8_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        gate_code[ch] = -1;
    }
    for (uint8_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        nf_ltc2688_set_span(NF_DEV_GATE_DAC, ch, NF_DAC_SPAN_CODE);
    }
    nf_ltc2688_set_span(NF_DEV_BIAS_DAC, NF_BIAS_DAC_CHANNEL, NF_BIAS_DAC_SPAN_CODE);
    uint8_t g[NF_BOARD_CHANNELS] = {0};
    nf_board_set_gains(g);
    nf_board_safe();
}
