/* The bridge client (analog_bridge.c) and the analog HAL above it, against a scripted bridge:
 * which frames a pulse and a conversion put on the wire (firmware/BRIDGE.md, version 5), and
 * how a lost answer byte is found at once and resynchronised. Runs on the host with
 * sanitizers; the exit code is the number of failed checks. */
#include <stdio.h>
#include <string.h>

#include "analog_board.h"
#include "analog_bridge.h"
#include "hal.h"
#include "ltc2688.h"
#include "spi_bus.h"
#include "../../../core/tests/nf_test.h"

/* The core tests' runner (no fake HAL here, so the counters live in this file). */
int nf_test_failures;
int nf_test_checks;

/* ----- scripted port --------------------------------------------------------------------- */
static uint8_t sent[8192];
static size_t sent_len;
static int port_writes;
static uint8_t script[1024]; /* what the bridge answers, in order */
static size_t script_len, script_pos;
static int timeouts; /* reads that asked for more than the script holds */
static uint64_t clock_ns;

void nf_bridge_port_write(const uint8_t *buf, uint16_t n)
{
    port_writes++;
    if (sent_len + n <= sizeof sent) {
        memcpy(sent + sent_len, buf, n);
        sent_len += n;
    }
}

int nf_bridge_port_read(uint8_t *buf, uint16_t n)
{
    if (script_len - script_pos < n) {
        script_pos = script_len; /* the bytes that did arrive are consumed */
        timeouts++;
        return -1;
    }
    memcpy(buf, script + script_pos, n);
    script_pos += n;
    return 0;
}

uint64_t nf_bridge_port_time_ns(void) { return clock_ns; }
uint64_t hal_time_ns(void) { return clock_ns; }
void hal_delay_ns(uint64_t ns) { clock_ns += ns; }

static void answer(const uint8_t *b, size_t n)
{
    memcpy(script + script_len, b, n);
    script_len += n;
}

static void answer_hello(uint8_t op)
{
    const uint8_t a[9] = {(uint8_t)(op << 4), 7, 'N', 'F', 'A', 'B', NF_BRIDGE_VERSION, 0, 16};
    answer(a, sizeof a);
}

/* The two READS answers of one AD7606 readout: [BUSY, ADC0 x 16] and [ADC1 x 16]; channel k
 * reads code base + k. */
static void answer_conversion(int16_t base, int drop_at)
{
    uint8_t a[2 + 17 + 2 + 16];
    size_t n = 0;
    a[n++] = NF_BRIDGE_OP_READS << 4;
    a[n++] = 17;
    a[n++] = 0; /* BUSY low */
    for (int dev = 0; dev < 2; dev++) {
        if (dev == 1) {
            a[n++] = NF_BRIDGE_OP_READS << 4;
            a[n++] = 16;
        }
        for (int k = 0; k < 8; k++) {
            uint16_t code = (uint16_t)(base + dev * 8 + k);
            a[n++] = (uint8_t)(code >> 8);
            a[n++] = (uint8_t)code;
        }
    }
    if (drop_at >= 0) { /* a byte lost on the way */
        memmove(a + drop_at, a + drop_at + 1, n - (size_t)drop_at - 1);
        n--;
    }
    answer(a, n);
}

/* ----- the stream the client sent, as frames ------------------------------------------- */
struct frame {
    uint8_t op, dev, len;
    const uint8_t *payload;
};
static struct frame frames[256];
static int nframes;

static void parse_sent(size_t from)
{
    nframes = 0;
    size_t p = from;
    while (p + 3 <= sent_len && nframes < 256) {
        struct frame *f = &frames[nframes++];
        f->op = sent[p] >> 4;
        f->dev = sent[p] & 0x0F;
        f->len = sent[p + 1];
        p += 2;
        while (sent[p] & 0x80) { /* LEB128 time step */
            p++;
        }
        p++;
        f->payload = sent + p;
        p += f->len;
    }
    NF_CHECK(p == sent_len); /* whole frames only */
}

static int count_op(uint8_t op)
{
    int k = 0;
    for (int i = 0; i < nframes; i++) {
        k += frames[i].op == op;
    }
    return k;
}

static void connect(void)
{
    script_len = script_pos = 0;
    answer_hello(NF_BRIDGE_OP_HELLO);
    uint8_t channels = 0;
    NF_CHECK(nf_bridge_hello(&channels) == 0 && channels == 16);
    int32_t codes[NF_BOARD_CHANNELS];
    answer_conversion(0, -1); /* the first analog call sets the parts up; read once */
    NF_CHECK(hal_adc_convert(codes));
}

/* ----- tests --------------------------------------------------------------------------- */
static void test_pulse_frame_is_one_dac_batch_and_two_edges(void)
{
    size_t from = sent_len;
    port_writes = 0;
    uint8_t closed[(NF_BOARD_CHANNELS + 7) / 8];
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        hal_gate_set_mv(ch, 1000 + (int32_t)ch * 100);
    }
    parse_sent(from);
    NF_CHECK(nframes == 0); /* staged behind the open switches */
    memset(closed, 0xFF, sizeof closed);
    hal_switch_set(closed);
    clock_ns += 10000;
    memset(closed, 0, sizeof closed);
    hal_switch_set(closed);
    parse_sent(from);
    NF_CHECK(nframes == 3);
    NF_CHECK(port_writes == 2); /* one per HAL call: the codes and the closing edge go together */
    NF_CHECK(frames[0].op == NF_BRIDGE_OP_SPI_WRITES && frames[0].dev == NF_DEV_GATE_DAC);
    NF_CHECK(frames[0].len == 1 + 3 * NF_BOARD_CHANNELS && frames[0].payload[0] == 3);
    for (int ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        const uint8_t *w = frames[0].payload + 1 + 3 * ch;
        uint16_t code = nf_ltc2688_code(1000 + ch * 100, NF_DAC_SPAN_MIN_MV, NF_DAC_SPAN_MAX_MV);
        NF_CHECK(w[0] == 0x40 + ch && w[1] == code >> 8 && w[2] == (code & 0xFF));
    }
    NF_CHECK(frames[1].op == NF_BRIDGE_OP_SPI_WRITE && frames[1].dev == NF_DEV_SWITCH);
    NF_CHECK(frames[1].payload[0] == 0xFF && frames[1].payload[1] == 0xFF);
    NF_CHECK(frames[2].op == NF_BRIDGE_OP_SPI_WRITE && frames[2].payload[0] == 0);
}

static void test_conversion_is_one_request_and_its_answers(void)
{
    int32_t codes[NF_BOARD_CHANNELS];
    size_t from = sent_len;
    script_len = script_pos = 0;
    answer_conversion(100, -1);
    port_writes = 0;
    NF_CHECK(hal_adc_convert(codes));
    NF_CHECK(port_writes == 1);
    parse_sent(from);
    NF_CHECK(nframes == 3); /* CONVST low, high, one READS */
    NF_CHECK(frames[0].op == NF_BRIDGE_OP_GPIO_SET && frames[1].op == NF_BRIDGE_OP_GPIO_SET);
    NF_CHECK(frames[2].op == NF_BRIDGE_OP_READS && frames[2].len == 5);
    const uint8_t items[5] = {NF_BRIDGE_OP_GPIO_GET << 4 | NF_GPIO_BUSY,
                              NF_BRIDGE_OP_SPI_READ << 4 | NF_DEV_ADC0, 16,
                              NF_BRIDGE_OP_SPI_READ << 4 | NF_DEV_ADC1, 16};
    NF_CHECK(memcmp(frames[2].payload, items, 5) == 0);
    for (int ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        NF_CHECK(codes[ch] == 100 + ch);
    }
    NF_CHECK(script_pos == script_len && timeouts == 0);
}

static void test_lost_byte_is_found_at_once_and_the_read_repeated(void)
{
    int32_t codes[NF_BOARD_CHANNELS];
    uint32_t errors = nf_bridge_errors(), resyncs = nf_bridge_resyncs();
    size_t from = sent_len;
    script_len = script_pos = 0;
    answer_conversion(7, 9); /* a byte of ADC0's data lost */
    answer_hello(NF_BRIDGE_OP_SYNC);
    answer_conversion(200, -1);
    NF_CHECK(hal_adc_convert(codes));
    NF_CHECK(timeouts == 0); /* seen at the second answer's header, not by waiting */
    NF_CHECK(nf_bridge_errors() == errors + 1 && nf_bridge_resyncs() == resyncs + 1);
    for (int ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        NF_CHECK(codes[ch] == 200 + ch); /* the repeated read, never the cut one */
    }
    parse_sent(from);
    NF_CHECK(count_op(NF_BRIDGE_OP_SYNC) == 1 && count_op(NF_BRIDGE_OP_READS) == 2);
}

static void test_last_byte_lost_costs_one_timeout(void)
{
    int32_t codes[NF_BOARD_CHANNELS];
    script_len = script_pos = 0;
    answer_conversion(0, 2 + 17 + 2 + 15); /* the batch's very last byte */
    timeouts = 0;
    NF_CHECK(!hal_adc_convert(codes)); /* no SYNC answer either: the conversion fails ... */
    NF_CHECK(timeouts == 2);           /* ... after one wait for the byte, one for SYNC */
    script_len = script_pos = 0;
    answer_hello(NF_BRIDGE_OP_SYNC);
    nf_bridge_poll(); /* the main loop finds its place again when idle */
    answer_conversion(300, -1);
    NF_CHECK(hal_adc_convert(codes) && codes[0] == 300);
    timeouts = 0;
}

static void test_zero_codes_and_gates_that_are_on_go_at_once(void)
{
    uint8_t closed[(NF_BOARD_CHANNELS + 7) / 8] = {0};
    size_t from = sent_len;
    hal_gate_set_mv(3, 0); /* idle DAC zeroed, nothing staged: written now */
    parse_sent(from);
    NF_CHECK(nframes == 1 && frames[0].op == NF_BRIDGE_OP_SPI_WRITE && frames[0].payload[0] == 0x43);
    closed[0] = 1u << 2;
    hal_switch_set(closed);
    from = sent_len;
    hal_gate_set_mv(2, -2500); /* a sweep step on a gate that is on */
    parse_sent(from);
    NF_CHECK(nframes == 1 && frames[0].payload[0] == 0x42);
    closed[0] = 0;
    hal_switch_set(closed);
}

static void test_safe_zeroes_every_dac_in_one_frame(void)
{
    hal_gate_set_mv(5, 3000); /* staged, then superseded: never reaches the DAC */
    size_t from = sent_len;
    nf_board_safe();
    NF_CHECK(sent_len == from); /* collected until the bus is flushed (a HAL call ends) */
    nf_bus_flush();
    parse_sent(from);
    NF_CHECK(nframes == 3); /* switches open, every gate code, the drain bias */
    NF_CHECK(frames[0].dev == NF_DEV_SWITCH);
    NF_CHECK(frames[1].op == NF_BRIDGE_OP_SPI_WRITES && frames[1].len == 1 + 3 * NF_BOARD_CHANNELS);
    uint16_t zero = nf_ltc2688_code(0, NF_DAC_SPAN_MIN_MV, NF_DAC_SPAN_MAX_MV);
    NF_CHECK(frames[1].payload[1 + 3 * 5 + 1] == zero >> 8);
    NF_CHECK(frames[2].dev == NF_DEV_BIAS_DAC);
}

int main(void)
{
    connect();
    NF_RUN(test_pulse_frame_is_one_dac_batch_and_two_edges);
    NF_RUN(test_conversion_is_one_request_and_its_answers);
    NF_RUN(test_lost_byte_is_found_at_once_and_the_read_repeated);
    NF_RUN(test_last_byte_lost_costs_one_timeout);
    NF_RUN(test_zero_codes_and_gates_that_are_on_go_at_once);
    NF_RUN(test_safe_zeroes_every_dac_in_one_frame);
    NF_TEST_MAIN_END();
}
