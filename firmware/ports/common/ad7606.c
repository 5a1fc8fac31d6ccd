#include "ad7606.h"

#include "hal.h"
#include "spi_bus.h"

int nf_ad7606_convert(uint32_t max_polls)
{
    nf_gpio_set(NF_GPIO_CONVST, 0);
    nf_gpio_set(NF_GPIO_CONVST, 1);
    for (uint32_t i = 0; i < max_polls; i++) {
        if (!nf_gpio_get(NF_GPIO_BUSY)) {
            return 0;
        }
    }
    return -1;
}

void nf_ad7606_read(uint8_t dev, int16_t out[8])
{
    uint8_t tx[16] = {0};
    uint8_t rx[16];
    nf_spi_xfer(dev, tx, rx, sizeof rx);
    for (int i = 0; i < 8; i++) {
        out[i] = (int16_t)(uint16_t)((rx[2 * i] << 8) | rx[2 * i + 1]);
    }
}


static void decode(const uint8_t *rx, int16_t out[8])
{
    for (int i = 0; i < 8; i++) {
        out[i] = (int16_t)(uint16_t)((rx[2 * i] << 8) | rx[2 * i + 1]);
    }
}

int nf_ad7606_sample(const uint8_t *devs, uint8_t ndev, int16_t out[][8], uint32_t max_tries)
{
    uint8_t busy = 1;
    uint8_t rx[4][16];
    struct nf_bus_op ops[5];
    if (ndev > 4) {
        ndev = 4;
    }
    ops[0] = (struct nf_bus_op){NF_BUS_GPIO_GET, NF_GPIO_BUSY, 0, &busy, 1};
    for (uint8_t d = 0; d < ndev; d++) {
        ops[1 + d] = (struct nf_bus_op){NF_BUS_XFER, devs[d], 0, rx[d], 16};
    }
    nf_gpio_set(NF_GPIO_CONVST, 0);
    nf_gpio_set(NF_GPIO_CONVST, 1);
    hal_delay_ns(NF_AD7606_TCONV_NS);
    for (uint32_t t = 0; t < max_tries; t++) {
        /* BUSY is checked before the reads in the same batch: low there means the data
         * clocked out after it belongs to this conversion */
        nf_bus_batch(ops, (uint8_t)(1 + ndev));
        if (!busy) {
            for (uint8_t d = 0; d < ndev; d++) {
                decode(rx[d], out[d]);
            }
            return 0;
        }
    }
    return -1;
}
