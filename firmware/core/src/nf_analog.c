#include "nf_analog.h"

#include <string.h>

#include "hal.h"

static const uint8_t channel_of_cell[NF_CELLS] = NF_CHANNEL_OF_CELL;
static const float gain_ohm[NF_TIA_GAIN_COUNT] = NF_TIA_GAINS_V_PER_A;
static const uint32_t settle_ns[NF_TIA_GAIN_COUNT] = NF_TIA_SETTLE_NS;

static uint8_t switches[NF_SWITCH_BYTES];
/* Last value written to each gate DAC: a frame rewrites only the channels that change. */
static int32_t dac_mv[NF_BOARD_CHANNELS];
static bool dacs_nonzero;
static uint8_t gains[NF_BOARD_CHANNELS];
static int32_t bias_mv;

#define ADC_FULL_SCALE ((int32_t)1 << (NF_ADC_BITS - 1))

static int32_t abs32(int32_t v)
{
    return v < 0 ? (v == INT32_MIN ? INT32_MAX : -v) : v;
}

void nf_analog_gates_off(void)
{
    memset(switches, 0, sizeof switches);
    hal_switch_set(switches);
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        hal_gate_set_mv(ch, 0);
        dac_mv[ch] = 0;
    }
    dacs_nonzero = false;
}

bool nf_analog_dacs_nonzero(void)
{
    return dacs_nonzero;
}

void nf_analog_safe(void)
{
    nf_analog_gates_off();
    bias_mv = 0;
    hal_bias_set_mv(0);
}

void nf_analog_init(void)
{
    /* least sensitive range first: a fresh board cannot clip its TIAs */
    memset(gains, 0, sizeof gains);
    hal_tia_set_gains(gains);
    nf_analog_safe();
}

bool nf_analog_set_gate(uint16_t cell, int32_t mv)
{
    if (cell >= NF_CELLS || mv > NF_LIMIT_VGS_MAX_ABS_MV || mv < -NF_LIMIT_VGS_MAX_ABS_MV) {
        return false;
    }
    uint8_t ch = channel_of_cell[cell];
    if (dac_mv[ch] != mv) {
        hal_gate_set_mv(ch, mv);
        dac_mv[ch] = mv;
    }
    dacs_nonzero = dacs_nonzero || mv != 0;
    return true;
}

void nf_analog_stage_switch(uint16_t cell, bool closed)
{
    if (cell >= NF_CELLS) {
        return;
    }
    uint8_t ch = channel_of_cell[cell];
    uint8_t bit = (uint8_t)(1u << (ch % 8u));
    if (closed) {
        switches[ch / 8u] |= bit;
    } else {
        switches[ch / 8u] &= (uint8_t)~bit;
    }
}

void nf_analog_latch(void)
{
    hal_switch_set(switches);
}

bool nf_analog_set_bias(int32_t mv)
{
    if (mv < NF_LIMIT_VDS_MIN_MV || mv > NF_LIMIT_VDS_MAX_MV) {
        return false;
    }
    if (mv != bias_mv) {
        bias_mv = mv;
        hal_bias_set_mv(mv);
    }
    return true;
}

int32_t nf_analog_bias_mv(void)
{
    return bias_mv;
}

/* Pick the next range for one reading; returns true if it changed. */
static bool choose_gain(uint8_t *g, int32_t code)
{
    int32_t mag = abs32(code);
    if (mag > ADC_FULL_SCALE / 10 * 9) {
        if (*g > 0) {
            (*g)--;
            return true;
        }
        return false;
    }
    uint8_t best = *g;
    for (uint8_t k = (uint8_t)(*g + 1u); k < NF_TIA_GAIN_COUNT; k++) {
        float predicted = (float)mag * gain_ohm[k] / gain_ohm[*g];
        if (predicted < (float)ADC_FULL_SCALE * 0.8f) {
            best = k;
        }
    }
    if (best != *g) {
        *g = best;
        return true;
    }
    return false;
}

uint8_t nf_analog_read(uint16_t only_cell, float *current_a, uint8_t *range, uint16_t *bad_cell,
                       int32_t *bad_na)
{
    int32_t codes[NF_BOARD_CHANNELS];
    uint16_t first = only_cell == NF_ALL_CELLS ? 0u : only_cell;
    uint16_t last = only_cell == NF_ALL_CELLS ? (uint16_t)(NF_CELLS - 1u) : only_cell;
    for (unsigned attempt = 0; attempt <= NF_TIA_GAIN_COUNT; attempt++) {
        memset(codes, 0, sizeof codes);
        if (!hal_adc_convert(codes)) {
            return NF_ERR_HARDWARE;
        }
        if (attempt == NF_TIA_GAIN_COUNT) {
            break;
        }
        bool changed = false;
        uint32_t settle = 0;
        for (uint16_t cell = first; cell <= last; cell++) {
            uint8_t ch = channel_of_cell[cell];
            if (choose_gain(&gains[ch], codes[ch])) {
                changed = true;
                if (settle_ns[gains[ch]] > settle) {
                    settle = settle_ns[gains[ch]];
                }
            }
        }
        if (!changed) {
            break;
        }
        hal_tia_set_gains(gains);
        hal_delay_ns(settle);
    }
    uint8_t result = NF_ERR_NONE;
    for (uint16_t cell = first; cell <= last; cell++) {
        uint8_t ch = channel_of_cell[cell];
        uint8_t g = gains[ch];
        int32_t code = codes[ch];
        float amps = (float)code / (float)ADC_FULL_SCALE * ((float)NF_ADC_RANGE_MV * 1e-3f) /
                     gain_ohm[g];
        uint8_t r = g & NF_RANGE_GAIN_MASK;
        int32_t mag = abs32(code);
        if (g == 0 && mag >= ADC_FULL_SCALE - 1) {
            r |= NF_RANGE_OVER;
        }
        if (g == NF_TIA_GAIN_COUNT - 1 && mag < ADC_FULL_SCALE / 100) {
            r |= NF_RANGE_UNDER;
        }
        current_a[cell] = amps;
        range[cell] = r;
        float mag_a = amps < 0 ? -amps : amps;
        if (result == NF_ERR_NONE && (mag_a > (float)NF_LIMIT_COMPLIANCE_A || (r & NF_RANGE_OVER))) {
            result = NF_ERR_COMPLIANCE;
            *bad_cell = cell;
            float na = mag_a * 1e9f;
            *bad_na = na > 2.0e9f ? INT32_MAX : (int32_t)(amps < 0 ? -na : na);
        }
    }
    return result;
}
