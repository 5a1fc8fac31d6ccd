#include "ltc2688.h"

#include "spi_bus.h"

uint16_t nf_ltc2688_code(int32_t mv, int32_t min_mv, int32_t max_mv)
{
    if (mv <= min_mv) {
        return 0;
    }
    if (mv >= max_mv) {
        return 0xFFFFu;
    }
    int64_t span = (int64_t)max_mv - min_mv;
    int64_t code = (((int64_t)mv - min_mv) * 65536 + span / 2) / span;
    return code > 0xFFFF ? 0xFFFFu : (uint16_t)code;
}

int32_t nf_ltc2688_mv(uint16_t code, int32_t min_mv, int32_t max_mv)
{
    int64_t span = (int64_t)max_mv - min_mv;
    return (int32_t)(min_mv + ((int64_t)code * span + 32768) / 65536);
}

static void frame(uint8_t dev, uint8_t cmd, uint16_t data)
{
    uint8_t tx[3] = {cmd, (uint8_t)(data >> 8), (uint8_t)data};
    nf_spi_write(dev, tx, sizeof tx);
}

void nf_ltc2688_set_span(uint8_t dev, uint8_t ch, uint8_t span)
{
    frame(dev, (uint8_t)NF_LTC2688_CMD_SETTING(ch & 0xFu), (uint16_t)(span & 0x7u));
}

void nf_ltc2688_write(uint8_t dev, uint8_t ch, uint16_t code, int update)
{
    uint8_t cmd = update ? NF_LTC2688_CMD_CODE_UPDATE(ch & 0xFu) : NF_LTC2688_CMD_CODE(ch & 0xFu);
    frame(dev, cmd, code);
}

void nf_ltc2688_write_many(uint8_t dev, const uint8_t *ch, const uint16_t *code, uint8_t n,
                           int update)
{
    enum { CHUNK = 16 };
    uint8_t tx[CHUNK][3];
    struct nf_bus_op ops[CHUNK];
    for (uint8_t done = 0; done < n;) {
        uint8_t k = 0;
        for (; k < CHUNK && done < n; k++, done++) {
            uint8_t c = ch[done] & 0xFu;
            tx[k][0] = (uint8_t)(update ? NF_LTC2688_CMD_CODE_UPDATE(c) : NF_LTC2688_CMD_CODE(c));
            tx[k][1] = (uint8_t)(code[done] >> 8);
            tx[k][2] = (uint8_t)code[done];
            ops[k] = (struct nf_bus_op){NF_BUS_WRITE, dev, tx[k], 0, 3};
        }
        nf_bus_batch(ops, k);
    }
}

void nf_ltc2688_update_all(uint8_t dev)
{
    frame(dev, NF_LTC2688_CMD_UPDATE_ALL, 0);
}

uint16_t nf_ltc2688_read(uint8_t dev, uint8_t reg)
{
    uint8_t tx[3] = {(uint8_t)(NF_LTC2688_READ | reg), 0, 0};
    uint8_t rx[3];
    nf_spi_xfer(dev, tx, rx, sizeof tx);
    tx[0] = NF_LTC2688_CMD_NOOP;
    nf_spi_xfer(dev, tx, rx, sizeof tx);
    return (uint16_t)((rx[1] << 8) | rx[2]);
}
