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

/* Datasheet maximum conversion time without oversampling (t_CONV). */
#define NF_AD7606_TCONV_NS 4150u

/* One simultaneous conversion on `ndev` (<= 4) AD7606 sharing CONVST, then their results:
 * waits t_CONV, then checks BUSY and reads every device in one batch (nf_bus_batch), and
 * reads again while BUSY was still high. out[d][k] = channel k of devs[d]. Returns 0, or -1
 * when BUSY stayed high for max_tries batches (a hardware fault). */
int nf_ad7606_sample(const uint8_t *devs, uint8_t ndev, int16_t out[][8], uint32_t max_tries);

#endif
