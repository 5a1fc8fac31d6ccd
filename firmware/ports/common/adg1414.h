/* ADG1414 octal SPST switches, daisy-chained: one byte per device, bit n = channel n closed.
 * Open switches hold their gate at 0 V. */
#ifndef NF_ADG1414_H
#define NF_ADG1414_H

#include <stdint.h>

/* Sets all switches of a chain of `devices` parts (<= 4) in one chip-select frame. */
void nf_adg1414_set(uint8_t dev, uint32_t closed_mask, uint8_t devices);

#endif
