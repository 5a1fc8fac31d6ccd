/* The bus the analog drivers talk to. The real board implements it with SPI/GPIO registers,
 * the emulated boards with the analog bridge (analog_bridge.c, see firmware/BRIDGE.md), so
 * the LTC2688/ADG1414/AD7606 drivers are the same code everywhere. */
#ifndef NF_SPI_BUS_H
#define NF_SPI_BUS_H

#include <stdint.h>

enum nf_spi_dev {
    NF_DEV_GATE_DAC = 0, /* LTC2688, one channel per gate */
    NF_DEV_BIAS_DAC = 1, /* LTC2688, channel NF_BIAS_DAC_CHANNEL = common drain bias */
    NF_DEV_SWITCH = 2,   /* ADG1414 chain: bit n = pulse switch of channel n closed */
    NF_DEV_GAIN = 3,     /* 74HC595 chain: 2 bits per channel = TIA gain index */
    NF_DEV_ADC0 = 4,     /* AD7606, channels 0..7 */
    NF_DEV_ADC1 = 5,     /* AD7606, channels 8..15 */
    NF_DEV_COUNT
};

enum nf_gpio_line {
    NF_GPIO_CONVST = 0, /* output: rising edge starts a conversion on both ADCs */
    NF_GPIO_BUSY = 1,   /* input: high while converting */
};

/* One chip-select frame: n bytes out, nothing read back. */
void nf_spi_write(uint8_t dev, const uint8_t *tx, uint16_t n);
/* One chip-select frame: n bytes out, n bytes in. */
void nf_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint16_t n);
void nf_gpio_set(uint8_t line, int level);
int nf_gpio_get(uint8_t line);

/* Bus operations issued together. A real bus runs them one after another, in order; the
 * bridge client sends a run of writes to one device as one frame and every read of the batch
 * before it waits, so a whole readout costs one round trip to the simulated chip, and a DAC
 * update of every channel one frame, instead of one per chip-select frame. */
enum nf_bus_kind {
    NF_BUS_XFER = 0,     /* n bytes out, n bytes in */
    NF_BUS_GPIO_GET = 1, /* rx[0] = level of line dev */
    NF_BUS_WRITE = 2,    /* n bytes out, nothing read back (rx unused) */
};
struct nf_bus_op {
    uint8_t kind;      /* enum nf_bus_kind */
    uint8_t dev;       /* SPI device or GPIO line */
    const uint8_t *tx; /* XFER, WRITE: n bytes out (NULL: zeros) */
    uint8_t *rx;       /* XFER: n bytes in; GPIO_GET: rx[0] = level */
    uint16_t n;
};
void nf_bus_batch(const struct nf_bus_op *ops, uint8_t count);
/* Writes the bus layer may still hold go out now (the analog HAL calls it as each of its
 * calls ends). The bridge client collects frames until then; a real bus holds nothing, and
 * a port without an own definition gets a no-op (hal_analog.c). */
void nf_bus_flush(void);

#endif
