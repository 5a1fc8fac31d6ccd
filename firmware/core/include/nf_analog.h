/* The analog side as the core sees it: gate/switch/bias state kept in step with the HAL, and
 * the array readout with per-cell current-range switching. Values reaching these functions
 * have been checked against the board limits; the gate and bias setters check once more and
 * refuse (return false) rather than drive anything beyond them. */
#ifndef NF_ANALOG_H
#define NF_ANALOG_H

#include <stdbool.h>
#include <stdint.h>

#include "nf_core.h"

/* Every switch open, every gate DAC and the drain bias at 0 V. */
void nf_analog_safe(void);
/* Gates only: every switch open and every gate DAC at 0 V (drain bias kept). */
void nf_analog_gates_off(void);
/* Gate DAC of one cell (written only if it changes); false, and nothing written, beyond the
 * |V_gs| limit. */
bool nf_analog_set_gate(uint16_t cell, int32_t mv);
/* True while some gate DAC holds a non-zero value (behind its switch or not). */
bool nf_analog_dacs_nonzero(void);
/* Close (true) or open the switch of one cell; call nf_analog_latch() to apply. */
void nf_analog_stage_switch(uint16_t cell, bool closed);
void nf_analog_latch(void);
bool nf_analog_set_bias(int32_t mv);
int32_t nf_analog_bias_mv(void);
/* Readout (PROTOCOL.md 4.4). only_cell = NF_ALL_CELLS reads every cell, else only that one
 * drives the range search. Fills current_a[cell] and range[cell]. Returns NF_ERR_NONE,
 * NF_ERR_HARDWARE, or NF_ERR_COMPLIANCE (with *bad_cell and *bad_na set; the caller puts
 * everything at 0 V). */
#define NF_ALL_CELLS 0xFFFFu
uint8_t nf_analog_read(uint16_t only_cell, float *current_a, uint8_t *range, uint16_t *bad_cell,
                       int32_t *bad_na);
void nf_analog_init(void);

#endif /* NF_ANALOG_H */
