#include "ad7606.h"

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
