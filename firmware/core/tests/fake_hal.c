#include "fake_hal.h"

#include <string.h>

#include "hal.h"
#include "nf_cobs.h"

struct fake_hal fake;
uint8_t fake_reply_payload[NF_MAX_FRAME];
static const uint8_t cell_channel[NF_CELLS] = NF_CHANNEL_OF_CELL;
static const float gains[NF_TIA_GAIN_COUNT] = NF_TIA_GAINS_V_PER_A;
static size_t out_read;

uint8_t fake_channel(uint16_t cell)
{
    return cell_channel[cell];
}

/* ----- hal.h ------------------------------------------------------------------------------ */
uint64_t hal_time_ns(void)
{
    return fake.now_ns;
}

void hal_delay_ns(uint64_t ns)
{
    fake.now_ns += ns;
}

void hal_idle_ns(uint64_t ns)
{
    fake.idle_ns += ns;
    fake.now_ns += ns;
}

uint8_t hal_capabilities(void)
{
    return NF_CAP_VIRTUAL_TIME;
}

void hal_timer_start_ns(uint64_t ns)
{
    fake.timer_armed = true;
    fake.timer_deadline_ns = fake.now_ns + ns;
}

void hal_timer_cancel(void)
{
    fake.timer_armed = false;
}

void hal_uart_write(const uint8_t *buf, size_t n)
{
    if (fake.out_len + n > FAKE_OUT_CAP) {
        n = FAKE_OUT_CAP - fake.out_len;
    }
    memcpy(fake.out + fake.out_len, buf, n);
    fake.out_len += n;
}

static int32_t abs32(int32_t v)
{
    return v < 0 ? -v : v;
}

static void note_gate(uint16_t ch)
{
    int32_t mv = abs32(fake.gate_mv[ch]);
    if (mv > fake.max_abs_gate_mv) {
        fake.max_abs_gate_mv = mv;
    }
    if (fake.closed[ch] && mv > fake.max_abs_gate_on_mv) {
        fake.max_abs_gate_on_mv = mv;
    }
    if (mv > NF_LIMIT_VGS_MAX_ABS_MV) {
        fake.limit_violations++;
    }
}

void hal_gate_set_mv(uint16_t channel, int32_t mv)
{
    if (channel >= NF_BOARD_CHANNELS) {
        fake.limit_violations++;
        return;
    }
    fake.gate_mv[channel] = mv;
    fake.gate_writes++;
    note_gate(channel);
}

void hal_switch_set(const uint8_t *closed)
{
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        bool on = ((unsigned)closed[ch / 8u] >> (ch % 8u)) & 1u;
        if (on && !fake.closed[ch]) {
            fake.closed_since_ns[ch] = fake.now_ns;
        } else if (!on && fake.closed[ch]) {
            fake.pulses[ch]++;
            fake.last_width_ns[ch] = fake.now_ns - fake.closed_since_ns[ch];
            fake.last_pulse_mv[ch] = fake.gate_mv[ch];
        }
        fake.closed[ch] = on;
        note_gate(ch);
    }
}

void hal_bias_set_mv(int32_t mv)
{
    if (mv < NF_LIMIT_VDS_MIN_MV || mv > NF_LIMIT_VDS_MAX_MV) {
        fake.limit_violations++;
    }
    fake.bias_mv = mv;
}

void hal_tia_set_gains(const uint8_t *gain_index)
{
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        if (gain_index[ch] != fake.gain[ch]) {
            fake.gain_changes++;
        }
        fake.gain[ch] = gain_index[ch];
    }
}

bool hal_adc_convert(int32_t *codes)
{
    if (fake.adc_fault) {
        return false;
    }
    fake.conversions++;
    const double fs = (double)(1L << (NF_ADC_BITS - 1));
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        double v = fake.current_a[ch] * (double)gains[fake.gain[ch]];
        double code = v / ((double)NF_ADC_RANGE_MV * 1e-3) * fs;
        code = code >= 0 ? code + 0.5 : code - 0.5;
        if (code > fs - 1) {
            code = fs - 1;
        }
        if (code < -fs) {
            code = -fs;
        }
        codes[ch] = (int32_t)code;
    }
    return true;
}

void hal_wdt_kick(void)
{
    fake.wdt_kicks++;
}

/* ----- test helpers ------------------------------------------------------------------------ */
void fake_boot(void)
{
    uint64_t t = fake.now_ns + 1000000u;
    memset(&fake, 0, sizeof fake);
    fake.now_ns = t;
    out_read = 0;
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        fake.current_a[ch] = 1e-9;
    }
    nf_core_init();
}

void fake_send_wire(const uint8_t *wire, size_t n)
{
    nf_core_rx(wire, n);
}

void fake_send(uint8_t type, uint16_t seq, const uint8_t *payload, uint16_t len)
{
    static uint8_t frame[NF_MAX_FRAME + 16];
    static uint8_t wire[NF_MAX_WIRE + 16];
    if (len) {
        memcpy(frame + NF_HEADER_SIZE, payload, len);
    }
    size_t n = nf_frame_finish(frame, type, seq, len, wire, sizeof wire);
    nf_core_rx(wire, n);
}

void fake_run(void)
{
    for (int guard = 0; guard < 100000 && fake.timer_armed; guard++) {
        if (fake.timer_deadline_ns > fake.now_ns) {
            fake.now_ns = fake.timer_deadline_ns;
        }
        fake.timer_armed = false;
        nf_core_timer_expired();
        nf_core_poll();
    }
}

void fake_advance(uint64_t ns)
{
    uint64_t end = fake.now_ns + ns;
    while (fake.now_ns < end) {
        uint64_t step = end - fake.now_ns < 1000000u ? end - fake.now_ns : 1000000u;
        fake.now_ns += step;
        if (fake.timer_armed && fake.timer_deadline_ns <= fake.now_ns) {
            fake.timer_armed = false;
            nf_core_timer_expired();
        }
        nf_core_poll();
    }
}

void fake_clear_output(void)
{
    fake.out_len = 0;
    out_read = 0;
}

int fake_pending_replies(void)
{
    int n = 0;
    for (size_t i = out_read; i < fake.out_len; i++) {
        n += fake.out[i] == 0;
    }
    return n;
}

bool fake_reply(struct nf_frame *f)
{
    static uint8_t decoded[NF_MAX_FRAME + 16];
    size_t end = out_read;
    while (end < fake.out_len && fake.out[end] != 0) {
        end++;
    }
    if (end >= fake.out_len) {
        return false;
    }
    size_t n = 0;
    bool ok = nf_cobs_decode(fake.out + out_read, end - out_read, decoded, sizeof decoded, &n);
    out_read = end + 1;
    int32_t value = 0;
    if (!ok || nf_frame_parse(decoded, n, f, &value) != NF_ERR_NONE) {
        return false;
    }
    memcpy(fake_reply_payload, f->payload, f->len);
    f->payload = fake_reply_payload;
    return true;
}

static int nibble(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1;
}

long fake_unhex(const char *hex, uint8_t *buf, size_t cap)
{
    size_t n = strlen(hex);
    if (n % 2 || n / 2 > cap) {
        return -1;
    }
    for (size_t i = 0; i < n / 2; i++) {
        int hi = nibble(hex[2 * i]);
        int lo = nibble(hex[2 * i + 1]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        buf[i] = (uint8_t)(hi << 4 | lo);
    }
    return (long)(n / 2);
}

int nf_test_failures;
int nf_test_checks;
