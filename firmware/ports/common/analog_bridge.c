/* spi_bus.h over the analog bridge byte stream (firmware/BRIDGE.md). Writes are posted, so a
 * pulse edge costs one frame and no round trip; only reads wait for an answer. */
#include "analog_bridge.h"

#include "spi_bus.h"

static uint32_t bridge_errors;

static void put_le(uint8_t *p, uint64_t v, int n)
{
    for (int i = 0; i < n; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}

static void send_frame(uint8_t op, uint8_t dev, const uint8_t *payload, uint16_t n)
{
    uint8_t head[12];
    head[0] = op;
    head[1] = dev;
    put_le(&head[2], n, 2);
    put_le(&head[4], nf_bridge_port_time_ns(), 8);
    nf_bridge_port_write(head, sizeof head);
    if (n) {
        nf_bridge_port_write(payload, n);
    }
}

/* Reads the answer to `op` into rx (n bytes); a mismatching answer counts an error and
 * leaves zeros, so a confused bridge reads as "no current", never as a gate command. */
static int recv_reply(uint8_t op, uint8_t dev, uint8_t *rx, uint16_t n)
{
    uint8_t head[4];
    nf_bridge_port_read(head, sizeof head);
    uint16_t len = (uint16_t)(head[2] | (head[3] << 8));
    int ok = head[0] == (op | NF_BRIDGE_REPLY) && head[1] == dev && len == n;
    for (uint16_t i = 0; i < len; i++) {
        uint8_t b;
        nf_bridge_port_read(&b, 1);
        if (ok) {
            rx[i] = b;
        }
    }
    if (!ok) {
        bridge_errors++;
        for (uint16_t i = 0; i < n; i++) {
            rx[i] = 0;
        }
        return -1;
    }
    return 0;
}

void nf_spi_write(uint8_t dev, const uint8_t *tx, uint16_t n)
{
    send_frame(NF_BRIDGE_OP_SPI_WRITE, dev, tx, n);
}

void nf_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint16_t n)
{
    send_frame(NF_BRIDGE_OP_SPI_XFER, dev, tx, n);
    recv_reply(NF_BRIDGE_OP_SPI_XFER, dev, rx, n);
}

void nf_gpio_set(uint8_t line, int level)
{
    uint8_t v = level ? 1u : 0u;
    send_frame(NF_BRIDGE_OP_GPIO_SET, line, &v, 1);
}

int nf_gpio_get(uint8_t line)
{
    uint8_t v = 0;
    send_frame(NF_BRIDGE_OP_GPIO_GET, line, 0, 0);
    recv_reply(NF_BRIDGE_OP_GPIO_GET, line, &v, 1);
    return v != 0;
}

int nf_bridge_hello(uint8_t *channels)
{
    static const uint8_t hello[6] = {'N', 'F', 'A', 'B', NF_BRIDGE_VERSION, 0};
    uint8_t ans[7];
    send_frame(NF_BRIDGE_OP_HELLO, 0, hello, sizeof hello);
    if (recv_reply(NF_BRIDGE_OP_HELLO, 0, ans, sizeof ans) != 0) {
        return -1;
    }
    if (ans[0] != 'N' || ans[1] != 'F' || ans[2] != 'A' || ans[3] != 'B' ||
        ans[4] != NF_BRIDGE_VERSION || ans[5] != 0) {
        bridge_errors++;
        return -1;
    }
    if (channels) {
        *channels = ans[6];
    }
    return 0;
}

void nf_bridge_skip_ns(uint64_t ns)
{
    uint8_t p[8];
    put_le(p, ns, 8);
    send_frame(NF_BRIDGE_OP_SKIP, 0, p, sizeof p);
}

uint32_t nf_bridge_errors(void)
{
    return bridge_errors;
}
