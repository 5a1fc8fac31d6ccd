/* spi_bus.h over the analog bridge byte stream (firmware/BRIDGE.md). Writes are posted, so a
 * pulse edge costs one frame and no round trip; only reads wait for an answer. */
#include "analog_bridge.h"

#include "spi_bus.h"

static uint32_t bridge_errors;
static uint32_t bridge_resyncs;
/* The answer stream is out of step (a lost or late byte): no answer can be trusted until a
 * HELLO answer has been found in it again. */
static int lost;
/* A resynchronisation inside an operation found no answer: the rest of the operation fails
 * fast instead of waiting a timeout per read; the main loop tries again (nf_bridge_poll). */
static int resync_failed;
static uint8_t bridge_channels;

static uint64_t last_t_ns;

static void put_le(uint8_t *p, uint64_t v, int n)
{
    for (int i = 0; i < n; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}

static void emit(uint8_t op, uint8_t dev, const uint8_t *payload, uint8_t n, uint64_t now)
{
    uint8_t head[2 + 10];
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

static void send_frame(uint8_t op, uint8_t dev, const uint8_t *payload, uint8_t n)
{
    emit(op, dev, payload, n, nf_bridge_port_time_ns());
}

static void fail(uint8_t *rx, uint8_t n, uint8_t fill)
{
    for (uint16_t i = 0; i < n; i++) {
        rx[i] = fill;
    }
}

/* Reads the answer to (op, dev) into rx (n bytes). A late, missing or mismatching answer
 * counts an error, marks the stream lost and leaves `fill` (chosen by the caller so that a
 * failed read means "no data", never a gate command); no later answer is read until the
 * stream is resynchronised. */
static int recv_reply(uint8_t op, uint8_t dev, uint8_t *rx, uint8_t n, uint8_t fill)
{
    uint8_t head[2];
    if (lost) {
        fail(rx, n, fill);
        return -1;
    }
    if (nf_bridge_port_read(head, sizeof head) != 0 ||
        head[0] != (uint8_t)((op << 4) | (dev & 0x0Fu)) || head[1] != n ||
        (n && nf_bridge_port_read(rx, n) != 0)) {
        bridge_errors++;
        lost = 1;
        fail(rx, n, fill);
        return -1;
    }
    return 0;
}

static const uint8_t hello_req[6] = {'N', 'F', 'A', 'B', NF_BRIDGE_VERSION, 0};

/* Find our place in the answer stream again: ask SYNC (or HELLO) and skip everything up to
 * its answer (answers to earlier requests, the rest of a frame a lost byte cut short). The
 * time count carries on, so the bridge's clock stays the firmware's. */
static void resync_with(uint8_t op)
{
    const uint8_t want[8] = {(uint8_t)(op << 4), 7, 'N', 'F', 'A', 'B', NF_BRIDGE_VERSION, 0};
    send_frame(op, 0, hello_req, sizeof hello_req);
    uint16_t matched = 0;
    while (matched < sizeof want) {
        uint8_t b;
        if (nf_bridge_port_read(&b, 1) != 0) {
            resync_failed = 1;
            return;
        }
        matched = b == want[matched] ? (uint16_t)(matched + 1u) : (b == want[0] ? 1u : 0u);
    }
    if (nf_bridge_port_read(&bridge_channels, 1) != 0) {
        resync_failed = 1;
        return;
    }
    lost = 0;
    resync_failed = 0;
    bridge_resyncs++;
}

/* SYNC changes nothing on the bridge (a gate that is on stays on); HELLO restarts it. */
static void resync(void)
{
    resync_with(NF_BRIDGE_OP_SYNC);
}

/* Before requests that want an answer. */
static void before_read(void)
{
    if (lost && !resync_failed) {
        resync();
    }
}

void nf_bridge_poll(void)
{
    if (lost) {
        resync();
    }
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
    before_read();
    send_frame(NF_BRIDGE_OP_SPI_XFER, dev, tx, (uint8_t)n);
    recv_reply(NF_BRIDGE_OP_SPI_XFER, dev, rx, (uint8_t)n, 0);
}

void nf_gpio_set(uint8_t line, int level)
{
    uint8_t v = level ? 1u : 0u;
    send_frame(NF_BRIDGE_OP_GPIO_SET, line, &v, 1);
}

int nf_gpio_get(uint8_t line)
{
    uint8_t v = 0;
    before_read();
    send_frame(NF_BRIDGE_OP_GPIO_GET, line, 0, 0);
    recv_reply(NF_BRIDGE_OP_GPIO_GET, line, &v, 1, 1); /* lost: BUSY stays high, no data */
    return v != 0;
}

void nf_bus_batch(const struct nf_bus_op *ops, uint8_t count)
{
    before_read();
    for (uint8_t i = 0; i < count; i++) {
        const struct nf_bus_op *op = &ops[i];
        if (op->kind == NF_BUS_GPIO_GET) {
            send_frame(NF_BRIDGE_OP_GPIO_GET, op->dev, 0, 0);
        } else if (op->n <= NF_BRIDGE_MAX_PAYLOAD && op->tx == 0) {
            uint8_t len = (uint8_t)op->n; /* MOSI all zeros (an ADC readout): say only how many */
            send_frame(NF_BRIDGE_OP_SPI_READ, op->dev, &len, 1);
        } else if (op->n <= NF_BRIDGE_MAX_PAYLOAD) {
            send_frame(NF_BRIDGE_OP_SPI_XFER, op->dev, op->tx, (uint8_t)op->n);
        }
    }
    for (uint8_t i = 0; i < count; i++) {
        const struct nf_bus_op *op = &ops[i];
        if (op->kind == NF_BUS_GPIO_GET) {
            uint8_t v = 0;
            recv_reply(NF_BRIDGE_OP_GPIO_GET, op->dev, &v, 1, 1);
            op->rx[0] = v != 0;
        } else if (op->n <= NF_BRIDGE_MAX_PAYLOAD) {
            recv_reply(op->tx ? NF_BRIDGE_OP_SPI_XFER : NF_BRIDGE_OP_SPI_READ, op->dev, op->rx,
                       (uint8_t)op->n, 0);
        } else {
            bridge_errors++;
            for (uint16_t k = 0; k < op->n; k++) {
                op->rx[k] = 0;
            }
        }
    }
    if (lost) {
        /* An answer of this batch went wrong, so an earlier one may have been read out of
         * step: trust none of them. BUSY high tells the ADC driver there is no data yet. */
        for (uint8_t i = 0; i < count; i++) {
            if (ops[i].kind == NF_BUS_GPIO_GET) {
                ops[i].rx[0] = 1;
            }
        }
    }
}

int nf_bridge_hello(uint8_t *channels)
{
    last_t_ns = 0; /* a new connection counts time from the firmware's clock 0 */
    resync_failed = 0;
    lost = 1;      /* found by the same scan, so a late answer to an earlier try is skipped */
    resync_with(NF_BRIDGE_OP_HELLO);
    if (lost) {
        return -1;
    }
    bridge_resyncs--; /* the first contact is no resynchronisation */
    if (channels) {
        *channels = bridge_channels;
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

uint32_t nf_bridge_resyncs(void)
{
    return bridge_resyncs;
}
