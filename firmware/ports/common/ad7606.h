/* AD7606 8-channel simultaneous-sampling 16-bit ADC in serial mode (DOUTA only): CONVST
 * rising edge starts all channels, BUSY falls when done, then 128 SCLKs clock out V1..V8 as
 * 16-bit two's complement, MSB first. */
#ifndef NF_AD7606_H
#define NF_AD7606_H

#include <stdint.h>

/* Starts a conversion on every AD7606 sharing CONVST and waits for BUSY to fall.
 * Returns 0, or -1 when BUSY stayed high for max_polls reads (a hardware fault). */
int nf_ad7606_convert(uint32_t max_polls);
/* Reads the 8 results of one device. */
void nf_ad7606_read(uint8_t dev, int16_t out[8]);

#endif
