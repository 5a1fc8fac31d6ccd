/* The analog side of a neuroflow board (gate DAC, pulse switches, drain bias, TIA gains,
 * ADCs), in board units: millivolts, channel numbers, TIA gain indices, raw ADC codes.
 * Built on the datasheet drivers; board.h (generated from boards/<board>.toml) gives the
 * spans, channel count and limits. Every gate write is checked against NF_LIMIT_VGS_MAX_ABS_MV
 * here too, below whatever the core checked: no caller can reach a gate past the limit. */
#ifndef NF_ANALOG_BOARD_H
#define NF_ANALOG_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "board.h"

/* Spans, all gates and the drain bias to 0 V, all switches open, lowest TIA gain. */
void nf_board_init(void);
/* Every switch open, every gate DAC and the drain bias at 0 V. */
void nf_board_safe(void);
/* Stages a gate voltage (DAC output updated, switch untouched). -1 if beyond the limit. */
int nf_board_set_gate_mv(uint8_t channel, int32_t mv);
/* Like nf_board_set_gate_mv for a gate whose switch is open: the code is staged and written,
 * with every other staged one as one bus batch, before the next switch edge (or any other
 * board call). A gate that is on is written at once. -1 if beyond the limit. */
int nf_board_stage_gate_mv(uint8_t channel, int32_t mv);
/* Writes the staged gate codes now (every other board call does it first). */
void nf_board_flush_gates(void);
uint8_t nf_board_staged_gates(void);
/* Closes the switches of the channels in `mask`, opens the others. */
void nf_board_set_switches(uint32_t mask);
uint32_t nf_board_switches(void);
/* Drain bias; -1 if outside NF_LIMIT_VDS_MIN_MV..NF_LIMIT_VDS_MAX_MV. */
int nf_board_set_vds_mv(int32_t mv);
/* TIA gain index per channel (0 = lowest gain = largest currents). */
void nf_board_set_gains(const uint8_t gain_index[NF_BOARD_CHANNELS]);
/* One simultaneous conversion of every channel. -1 on an ADC fault. */
int nf_board_convert(int16_t codes[NF_BOARD_CHANNELS]);
/* Current in amperes from an ADC code taken at TIA gain index g. */
float nf_board_code_to_amps(int16_t code, uint8_t g);
/* Channel of cell (row, col), from the board's channel map. */
uint8_t nf_board_channel_of_cell(uint8_t row, uint8_t col);
/* True once hal_analog.c refused a gate or bias value (it then held that output at 0 V). */
bool nf_board_fault(void);
/* Called by the analog HAL before a gate is driven (weak no-op unless a port defines it). */
void nf_port_hold_clock(void);

#endif
