/* spi_bus.h over the analog bridge byte stream (firmware/BRIDGE.md). Writes are posted, so a
 * pulse edge costs one frame and no round trip; only reads wait for an answer. */
#include "analog_bridge.h"

#include "spi_bus.h"

static uint32_t bridge_errors;

static uint64_t last_t_ns;

static void put_le(uint8_t *p, uint64_t v, int n)
{
    for (int i = 0; i < n; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}

static void send_frame(uint8_t op, uint8_t dev, const uint8_t *payload, uint8_t n)
{
    uint8_t head[2 + 10];
    uint64_t now = nf_bridge_port_time_ns();
    uint64_t dt = now > last_t_ns ? now - last_t_ns : 0; /* never backwards */
    last_t_ns += dt;
    uint16_t k = 0;
    head[k++] = (uint8_t)((op << 4) | (dev & 0x0Fu));
    head[k++] = n;
    do { /* LEB128 */
        uint8_t b = (uint8_t)(dt & 0x7Fu);
        dt >>= 7;
        head[k++] = dt ? (uint8_t)(b | 0x80u) : b;
    } while (dt);
    nf_bridge_port_write(head, k);
    if (n) {
        nf_bridge_port_write(payload, n);
    }
}

/* Reads the answer to (op, dev) into rx (n bytes); a mismatching answer counts an error and
 * leaves zeros, so a confused bridge reads as "no current", never as a gate command. */
static int recv_reply(uint8_t op, uint8_t dev, uint8_t *rx, uint8_t n)
{
    uint8_t head[2];
    nf_bridge_port_read(head, sizeof head);
    int ok = head[0] == (uint8_t)((op << 4) | (dev & 0x0Fu)) && head[1] == n;
    for (uint16_t i = 0; i < head[1]; i++) {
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
    if (n <= NF_BRIDGE_MAX_PAYLOAD) {
        send_frame(NF_BRIDGE_OP_SPI_WRITE, dev, tx, (uint8_t)n);
    } else {
        bridge_errors++; /* no analog part takes a frame this long */
    }
}

void nf_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint16_t n)
{
    if (n > NF_BRIDGE_MAX_PAYLOAD) {
        bridge_errors++;
        for (uint16_t i = 0; i < n; i++) {
            rx[i] = 0;
        }
        return;
    }
    send_frame(NF_BRIDGE_OP_SPI_XFER, dev, tx, (uint8_t)n);
    recv_reply(NF_BRIDGE_OP_SPI_XFER, dev, rx, (uint8_t)n);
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

void nf_bus_batch(const struct nf_bus_op *ops, uint8_t count)
{
    static const uint8_t zeros[NF_BRIDGE_MAX_PAYLOAD];
    for (uint8_t i = 0; i < count; i++) {
        const struct nf_bus_op *op = &ops[i];
        if (op->kind == NF_BUS_GPIO_GET) {
            send_frame(NF_BRIDGE_OP_GPIO_GET, op->dev, 0, 0);
        } else if (op->n <= NF_BRIDGE_MAX_PAYLOAD) {
            send_frame(NF_BRIDGE_OP_SPI_XFER, op->dev, op->tx ? op->tx : zeros, (uint8_t)op->n);
        }
    }
    for (uint8_t i = 0; i < count; i++) {
        const struct nf_bus_op *op = &ops[i];
        if (op->kind == NF_BUS_GPIO_GET) {
            uint8_t v = 0;
            recv_reply(NF_BRIDGE_OP_GPIO_GET, op->dev, &v, 1);
            op->rx[0] = v != 0;
        } else if (op->n <= NF_BRIDGE_MAX_PAYLOAD) {
            recv_reply(NF_BRIDGE_OP_SPI_XFER, op->dev, op->rx, (uint8_t)op->n);
        } else {
            bridge_errors++;
            for (uint16_t k = 0; k < op->n; k++) {
                op->rx[k] = 0;
            }
        }
    }
}

int nf_bridge_hello(uint8_t *channels)
{
    static const uint8_t hello[6] = {'N', 'F', 'A', 'B', NF_BRIDGE_VERSION, 0};
    uint8_t ans[7];
    last_t_ns = 0; /* a new connection counts time from the firmware's clock 0 */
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
