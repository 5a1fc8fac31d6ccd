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

/* Frames are collected here and handed to the port in one write when the client waits for
 * an answer or a HAL call is over (nf_bus_flush): a pulse-and-read is three port writes, not a
 * dozen (on semihosting pipes each one is a trap and a wake-up of the bridge). */
static uint8_t out_buf[512];
static uint16_t out_len;

static void out_flush(void)
{
    if (out_len) {
        nf_bridge_port_write(out_buf, out_len);
        out_len = 0;
    }
}

static void out_put(const uint8_t *p, uint16_t n)
{
    if (out_len + n > sizeof out_buf) {
        out_flush();
    }
    for (uint16_t i = 0; i < n; i++) {
        out_buf[out_len + i] = p[i];
    }
    out_len = (uint16_t)(out_len + n);
}

void nf_bus_flush(void)
{
    out_flush();
}

/* Every wait for an answer sends what is collected first. */
static int port_read(uint8_t *buf, uint16_t n)
{
    out_flush();
    return nf_bridge_port_read(buf, n);
}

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
    out_put(head, k);
    out_put(payload, n);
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
    if (port_read(head, sizeof head) != 0 ||
        head[0] != (uint8_t)((op << 4) | (dev & 0x0Fu)) || head[1] != n ||
        (n && port_read(rx, n) != 0)) {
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
        if (port_read(&b, 1) != 0) {
            resync_failed = 1;
            return;
        }
        matched = b == want[matched] ? (uint16_t)(matched + 1u) : (b == want[0] ? 1u : 0u);
    }
    if (port_read(&bridge_channels, 1) != 0) {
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

/* One READS item: what the request says about a read, and how many answer bytes it gets. */
static uint8_t read_item(const struct nf_bus_op *op, uint8_t *out, uint8_t *answer_len)
{
    if (op->kind == NF_BUS_GPIO_GET) {
        out[0] = (uint8_t)((NF_BRIDGE_OP_GPIO_GET << 4) | (op->dev & 0x0Fu));
        *answer_len = 1;
        return 1;
    }
    uint8_t n = (uint8_t)op->n;
    *answer_len = n;
    if (op->tx == 0) { /* MOSI all zeros (an ADC readout): say only how many */
        out[0] = (uint8_t)((NF_BRIDGE_OP_SPI_READ << 4) | (op->dev & 0x0Fu));
        out[1] = n;
        return 2;
    }
    out[0] = (uint8_t)((NF_BRIDGE_OP_SPI_XFER << 4) | (op->dev & 0x0Fu));
    out[1] = n;
    for (uint8_t k = 0; k < n; k++) {
        out[2 + k] = op->tx[k];
    }
    return (uint8_t)(2 + n);
}

static int fits(const struct nf_bus_op *op)
{
    return op->kind == NF_BUS_GPIO_GET || op->n <= NF_BRIDGE_MAX_PAYLOAD - 2u;
}

/* Sends ops[i..] that are writes to one device with one length as one frame (SPI_WRITES, or
 * SPI_WRITE for a single one); returns the index after them. */
static uint8_t send_writes(const struct nf_bus_op *ops, uint8_t i, uint8_t count)
{
    static const uint8_t zeros[NF_BRIDGE_MAX_PAYLOAD];
    uint8_t buf[NF_BRIDGE_MAX_PAYLOAD];
    const struct nf_bus_op *first = &ops[i];
    uint16_t size = first->n;
    if (size == 0 || size >= NF_BRIDGE_MAX_PAYLOAD) {
        if (size) {
            bridge_errors++; /* no analog part takes a frame this long */
        }
        return (uint8_t)(i + 1u);
    }
    uint16_t len = 1;
    uint8_t j = i;
    buf[0] = (uint8_t)size;
    while (j < count && ops[j].kind == NF_BUS_WRITE && ops[j].dev == first->dev && ops[j].n == size &&
           len + size <= NF_BRIDGE_MAX_PAYLOAD) {
        const uint8_t *tx = ops[j].tx ? ops[j].tx : zeros;
        for (uint16_t k = 0; k < size; k++) {
            buf[len + k] = tx[k];
        }
        len = (uint16_t)(len + size);
        j++;
    }
    if (j == i + 1u) {
        send_frame(NF_BRIDGE_OP_SPI_WRITE, first->dev, buf + 1, (uint8_t)size);
    } else {
        send_frame(NF_BRIDGE_OP_SPI_WRITES, first->dev, buf, (uint8_t)len);
    }
    return j;
}

/* Sends the reads ops[i..] (up to the next write, or as many as one frame and its answers
 * hold) as one READS frame; returns the index after them. */
static uint8_t send_reads(const struct nf_bus_op *ops, uint8_t i, uint8_t count)
{
    uint8_t buf[NF_BRIDGE_MAX_PAYLOAD];
    uint16_t len = 0, ans = 0;
    uint8_t j = i;
    while (j < count && ops[j].kind != NF_BUS_WRITE && fits(&ops[j])) {
        uint8_t item[NF_BRIDGE_MAX_PAYLOAD];
        uint8_t a;
        uint8_t k = read_item(&ops[j], item, &a);
        if (len + k > NF_BRIDGE_MAX_PAYLOAD || ans + a > NF_BRIDGE_MAX_PAYLOAD) {
            break;
        }
        for (uint8_t b = 0; b < k; b++) {
            buf[len + b] = item[b];
        }
        len = (uint16_t)(len + k);
        ans = (uint16_t)(ans + a);
        j++;
    }
    if (j > i) {
        send_frame(NF_BRIDGE_OP_READS, 0, buf, (uint8_t)len);
    }
    return j;
}

/* Reads the answers to the READS frame of ops[i..j) and hands them out. The bridge answers
 * with one frame per SPI item, led by the levels of the GPIO_GET items before it (and one
 * frame for levels after the last SPI item): a byte lost in any frame but the last shows at
 * once as the next frame's wrong header instead of costing a timeout. */
static void recv_reads(const struct nf_bus_op *ops, uint8_t i, uint8_t j)
{
    uint8_t ans[NF_BRIDGE_MAX_PAYLOAD];
    uint8_t first = i; /* first op of the answer frame being collected */
    uint16_t len = 0;
    for (uint8_t k = i; k <= j; k++) {
        if (k < j) {
            len = (uint16_t)(len + (ops[k].kind == NF_BUS_GPIO_GET ? 1u : ops[k].n));
        }
        if (k < j ? ops[k].kind == NF_BUS_GPIO_GET : len == 0) {
            continue; /* levels wait for the next SPI item's frame */
        }
        uint8_t end = k < j ? (uint8_t)(k + 1u) : j;
        recv_reply(NF_BRIDGE_OP_READS, 0, ans, (uint8_t)len, 0);
        uint16_t at = 0;
        for (uint8_t m = first; m < end; m++) {
            if (ops[m].kind == NF_BUS_GPIO_GET) {
                ops[m].rx[0] = ans[at++] != 0;
            } else {
                for (uint16_t b = 0; b < ops[m].n; b++) {
                    ops[m].rx[b] = ans[at + b];
                }
                at = (uint16_t)(at + ops[m].n);
            }
        }
        first = end;
        len = 0;
    }
}

/* Writes go out as they come (a run to one device in one frame), reads as one READS frame per
 * run of reads; then the answers are read in order, so a batch costs one round trip. */
void nf_bus_batch(const struct nf_bus_op *ops, uint8_t count)
{
    enum { MAX_RUNS = 8 };
    uint8_t run_start[MAX_RUNS], run_end[MAX_RUNS];
    uint8_t runs = 0;
    int reads = 0;
    for (uint8_t i = 0; i < count; i++) {
        reads |= ops[i].kind != NF_BUS_WRITE;
    }
    if (reads) {
        before_read();
    }
    uint8_t i = 0;
    while (i < count) {
        if (ops[i].kind == NF_BUS_WRITE) {
            i = send_writes(ops, i, count);
        } else if (!fits(&ops[i]) || runs == MAX_RUNS) {
            bridge_errors++; /* no analog part takes a frame this long */
            if (ops[i].kind == NF_BUS_GPIO_GET) {
                ops[i].rx[0] = 1; /* BUSY high: no data */
            } else {
                for (uint16_t k = 0; k < ops[i].n; k++) {
                    ops[i].rx[k] = 0;
                }
            }
            i++;
        } else {
            run_start[runs] = i;
            i = send_reads(ops, i, count);
            run_end[runs] = i;
            runs++;
        }
    }
    for (uint8_t r = 0; r < runs; r++) {
        recv_reads(ops, run_start[r], run_end[r]);
    }
    if (lost) {
        /* An answer of this batch went wrong, so an earlier one may have been read out of
         * step: trust none of them. BUSY high tells the ADC driver there is no data yet. */
        for (uint8_t k = 0; k < count; k++) {
            if (ops[k].kind == NF_BUS_GPIO_GET) {
                ops[k].rx[0] = 1;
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
    out_flush();
}

uint32_t nf_bridge_errors(void)
{
    return bridge_errors;
}

uint32_t nf_bridge_resyncs(void)
{
    return bridge_resyncs;
}
