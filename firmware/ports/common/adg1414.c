#include "adg1414.h"

#include "spi_bus.h"

void nf_adg1414_set(uint8_t dev, uint32_t closed_mask, uint8_t devices)
{
    uint8_t tx[4];
    if (devices > 4) {
        devices = 4;
    }
    /* The byte shifted first ends up in the far end of the chain: highest channels first. */
    for (uint8_t i = 0; i < devices; i++) {
        tx[i] = (uint8_t)(closed_mask >> (8 * (devices - 1 - i)));
    }
    nf_spi_write(dev, tx, devices);
}
