/* The shared analog drivers against a recording SPI bus: the datasheet words they send, and
 * the board layer's own refusal of out-of-limit gate and bias values. Host and Cortex-M
 * (semihosting) alike; the exit code is the number of failed checks. */
#include <stdio.h>
#include <string.h>

#include "ad7606.h"
#include "adg1414.h"
#include "analog_board.h"
#include "ltc2688.h"
#include "spi_bus.h"
#include "../../../core/tests/nf_test.h"

/* The core tests' runner (no fake HAL here, so the counters live in this file). */
int nf_test_failures;
int nf_test_checks;

/* ----- recording bus ------------------------------------------------------------------- */
#define MAX_FRAMES 256
static struct {
    uint8_t dev;
    uint8_t n;
    uint8_t b[32];
} frames[MAX_FRAMES];
static int nframes;
static uint8_t adc_data[2][16];
static int busy_reads_high; /* BUSY reads high this many more times */
static int convst_edges;

static void record(uint8_t dev, const uint8_t *tx, uint16_t n)
{
    if (nframes < MAX_FRAMES) {
        frames[nframes].dev = dev;
        frames[nframes].n = (uint8_t)n;
        memcpy(frames[nframes].b, tx, n > 32 ? 32 : n);
        nframes++;
    }
}

void nf_spi_write(uint8_t dev, const uint8_t *tx, uint16_t n) { record(dev, tx, n); }

void nf_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint16_t n)
{
    record(dev, tx, n);
    memset(rx, 0, n);
    if ((dev == NF_DEV_ADC0 || dev == NF_DEV_ADC1) && n == 16) {
        memcpy(rx, adc_data[dev - NF_DEV_ADC0], 16);
    }
}

static int convst;
void nf_gpio_set(uint8_t line, int level)
{
    if (line == NF_GPIO_CONVST && level && !convst) {
        convst_edges++;
    }
    if (line == NF_GPIO_CONVST) {
        convst = level;
    }
}

int nf_gpio_get(uint8_t line)
{
    if (line == NF_GPIO_BUSY && busy_reads_high > 0) {
        busy_reads_high--;
        return 1;
    }
    return 0;
}

void nf_bus_batch(const struct nf_bus_op *ops, uint8_t count)
{
    static const uint8_t zeros[32];
    for (uint8_t i = 0; i < count; i++) {
        if (ops[i].kind == NF_BUS_GPIO_GET) {
            ops[i].rx[0] = (uint8_t)nf_gpio_get(ops[i].dev);
        } else if (ops[i].kind == NF_BUS_WRITE) {
            nf_spi_write(ops[i].dev, ops[i].tx ? ops[i].tx : zeros, ops[i].n);
        } else {
            nf_spi_xfer(ops[i].dev, ops[i].tx ? ops[i].tx : zeros, ops[i].rx, ops[i].n);
        }
    }
}

uint64_t hal_time_ns(void) { return 0; }
void hal_delay_ns(uint64_t ns) { (void)ns; }

static int count_dev(uint8_t dev)
{
    int k = 0;
    for (int i = 0; i < nframes; i++) {
        k += frames[i].dev == dev;
    }
    return k;
}

/* ----- tests --------------------------------------------------------------------------- */
static void test_ltc2688_codes(void)
{
    NF_CHECK(nf_ltc2688_code(-15000, -15000, 15000) == 0);
    NF_CHECK(nf_ltc2688_code(0, -15000, 15000) == 0x8000);
    NF_CHECK(nf_ltc2688_code(15000, -15000, 15000) == 0xFFFF);
    NF_CHECK(nf_ltc2688_code(-99999, -15000, 15000) == 0); /* saturates, never wraps */
    NF_CHECK(nf_ltc2688_code(99999, -15000, 15000) == 0xFFFF);
    for (int32_t mv = -15000; mv <= 15000; mv += 1250) {
        int32_t back = nf_ltc2688_mv(nf_ltc2688_code(mv, -15000, 15000), -15000, 15000);
        NF_CHECK(back - mv <= 1 && mv - back <= 1);
    }
    nframes = 0;
    nf_ltc2688_write(NF_DEV_GATE_DAC, 5, 0x1234, 1);
    nf_ltc2688_set_span(NF_DEV_GATE_DAC, 7, NF_LTC2688_SPAN_PM15);
    NF_CHECK(nframes == 2);
    NF_CHECK(frames[0].n == 3 && frames[0].b[0] == 0x45 && frames[0].b[1] == 0x12 && frames[0].b[2] == 0x34);
    NF_CHECK(frames[1].b[0] == 0x17 && frames[1].b[1] == 0 && frames[1].b[2] == 4);
}

static void test_adg1414_chain_order(void)
{
    nframes = 0;
    nf_adg1414_set(NF_DEV_SWITCH, 0x8001u, 2);
    NF_CHECK(nframes == 1 && frames[0].n == 2);
    NF_CHECK(frames[0].b[0] == 0x80 && frames[0].b[1] == 0x01); /* far device (ch 8..15) first */
}

static void test_ad7606_sample_waits_for_busy(void)
{
    static const uint8_t devs[2] = {NF_DEV_ADC0, NF_DEV_ADC1};
    int16_t out[2][8];
    adc_data[0][0] = 0x80; /* V1 = -32768 */
    adc_data[0][1] = 0x00;
    adc_data[1][14] = 0x7F; /* V8 of ADC1 = 32767 */
    adc_data[1][15] = 0xFF;
    busy_reads_high = 2;
    convst_edges = 0;
    NF_CHECK(nf_ad7606_sample(devs, 2, out, 10) == 0);
    NF_CHECK(convst_edges == 1);
    NF_CHECK(out[0][0] == -32768 && out[1][7] == 32767 && out[0][1] == 0);
    busy_reads_high = 100; /* stuck BUSY: a fault, not garbage data */
    NF_CHECK(nf_ad7606_sample(devs, 2, out, 5) == -1);
    busy_reads_high = 0;
}

static void test_board_refuses_beyond_limits_and_caches(void)
{
    nf_board_init();
    nframes = 0;
    NF_CHECK(nf_board_set_gate_mv(0, NF_LIMIT_VGS_MAX_ABS_MV + 1) == -1);
    NF_CHECK(nf_board_set_gate_mv(0, -NF_LIMIT_VGS_MAX_ABS_MV - 1) == -1);
    NF_CHECK(nf_board_set_gate_mv(NF_BOARD_CHANNELS, 0) == -1);
    NF_CHECK(nf_board_set_vds_mv(NF_LIMIT_VDS_MAX_MV + 1) == -1);
    NF_CHECK(nframes == 0); /* a refused value never reaches a part */
    NF_CHECK(nf_board_set_gate_mv(3, -7500) == 0);
    NF_CHECK(nf_board_set_gate_mv(3, -7500) == 0); /* unchanged code: not written again */
    NF_CHECK(count_dev(NF_DEV_GATE_DAC) == 1);
    nframes = 0;
    nf_board_safe(); /* the path of last resort trusts no cache */
    NF_CHECK(count_dev(NF_DEV_GATE_DAC) == NF_BOARD_CHANNELS);
    NF_CHECK(frames[0].dev == NF_DEV_SWITCH && frames[0].b[0] == 0 && frames[0].b[1] == 0);
    NF_CHECK(nf_board_switches() == 0);
}

int main(void)
{
    NF_RUN(test_ltc2688_codes);
    NF_RUN(test_adg1414_chain_order);
    NF_RUN(test_ad7606_sample_waits_for_busy);
    NF_RUN(test_board_refuses_beyond_limits_and_caches);
    NF_TEST_MAIN_END();
}
