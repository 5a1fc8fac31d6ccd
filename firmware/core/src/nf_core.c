/* Dispatcher, retry cache, pulse/sweep scheduler, interlocks and watchdog
 * (PROTOCOL.md sections 3-6). */
#include "nf_core.h"

#include <string.h>

#include "hal.h"
#include "nf_analog.h"
#include "nf_cobs.h"
#include "nf_duty.h"
#include "nf_frame.h"
#include "nf_wire.h"

#define SMALL_WIRE 128u
#define NS_PER_US 1000ull
#define NS_PER_MS 1000000ull
#define WATCHDOG_NS ((uint64_t)NF_LIMIT_WATCHDOG_TIMEOUT_MS * NS_PER_MS)
#define PULSE_READ_HEAD 4u
#define UNIFORM_HEAD 8u /* read bias, then the one width */
#define DAC_IDLE_NS (10ull * NS_PER_MS) /* a pause this long returns every gate DAC to 0 V */

_Static_assert(NF_CELLS <= 0xFFFFu, "cell index must fit the u16 error index");
_Static_assert(NF_TIA_GAIN_COUNT >= 1 && NF_TIA_GAIN_COUNT <= 8, "1..8 TIA ranges");
_Static_assert(SMALL_WIRE >= NF_COBS_MAX_ENCODED(NF_FRAME_OVERHEAD + 80u) + 1u,
               "small replies must fit their buffer");

enum op_kind { OP_NONE, OP_PULSE, OP_PULSE_READ, OP_SWEEP };

/* One retry-cache entry: the request's (seq, crc) and the exact reply sent for it. */
struct cache_entry {
    bool valid;
    uint16_t seq;
    uint32_t crc;
    size_t len;
    uint8_t wire[NF_MAX_WIRE];
};

/* The largest request a stream may carry (PULSE_READ); queued while an operation runs. */
#define QUEUE_FRAME (NF_FRAME_OVERHEAD + PULSE_READ_HEAD + 6u * NF_CELLS)
#define QUEUE_DEPTH (NF_PIPELINE_WINDOW - 1u)

struct queued {
    uint16_t len;
    uint8_t frame[QUEUE_FRAME];
};

struct op {
    enum op_kind kind;
    uint8_t req_type;
    uint16_t seq;
    uint32_t crc;
    uint64_t t0_ns;          /* pulse start */
    uint64_t end_ns;         /* planned end, for the watchdog deadline */
    uint32_t done_us;        /* pulses with width <= done_us have ended */
    uint32_t longest_us;
    int16_t amp_mv[NF_CELLS];
    uint32_t width_us[NF_CELLS];
    int16_t read_vds_mv;
    int16_t read_vgs_mv;
    /* sweep */
    uint16_t cell;
    uint16_t n_points;
    uint16_t point;
    uint32_t dwell_us;
    uint64_t point_due_ns;
    int16_t sweep_mv[NF_MAX_SWEEP_POINTS];
    float sweep_a[NF_MAX_SWEEP_POINTS];
    uint8_t sweep_range[NF_MAX_SWEEP_POINTS];
};

static struct {
    struct nf_rx rx;
    uint8_t rx_buf[NF_MAX_WIRE];
    uint8_t decoded[NF_MAX_FRAME];
    uint8_t tx_frame[NF_MAX_FRAME];
    struct cache_entry cache[NF_PIPELINE_WINDOW];
    unsigned cache_next; /* ring: the slot the next cached reply overwrites (the oldest) */
    uint8_t tx_wire[NF_MAX_WIRE];
    uint8_t small_wire[SMALL_WIRE];
    /* The last request accepted (passed every check and ran): a stream frame needs its seq
     * to be one less than its own. */
    bool accepted_valid;
    uint16_t accepted_seq;
    struct queued queue[QUEUE_DEPTH];
    unsigned queue_head;
    unsigned queue_count;
    struct op op;
    struct nf_core_status st;
    bool interlock;
    bool host_silent;
    uint64_t last_activity_ns;
    struct nf_duty duty;
    float read_a[NF_CELLS];
    uint8_t read_range[NF_CELLS];
} core;

static uint8_t *const payload_out = core.tx_frame + NF_HEADER_SIZE;

/* ----- sending ------------------------------------------------------------------------- */
static bool is_cached_type(uint8_t type)
{
    switch (type) {
    case NF_MSG_SET_VDS:
    case NF_MSG_PULSE:
    case NF_MSG_READ:
    case NF_MSG_PULSE_READ:
    case NF_MSG_PULSE_READ_UNIFORM:
    case NF_MSG_SWEEP:
    case NF_MSG_SAFE:
    case NF_MSG_WAIT:
    case NF_MSG_INFO:
        return true;
    default:
        return false;
    }
}

/* Finish the reply in tx_frame and send it; a cached request's reply takes the oldest slot
 * of the retry cache. */
static void send_reply(uint8_t type, uint16_t seq, uint16_t len, bool cache_it, uint32_t req_crc)
{
    if (cache_it) {
        struct cache_entry *e = &core.cache[core.cache_next];
        core.cache_next = (core.cache_next + 1u) % NF_PIPELINE_WINDOW;
        size_t n = nf_frame_finish(core.tx_frame, type, seq, len, e->wire, sizeof e->wire);
        e->len = n;
        e->valid = n > 0;
        e->seq = seq;
        e->crc = req_crc;
        if (n) {
            hal_uart_write(e->wire, n);
        }
        return;
    }
    uint8_t *wire = len <= 80u ? core.small_wire : core.tx_wire;
    size_t cap = len <= 80u ? sizeof core.small_wire : sizeof core.tx_wire;
    size_t n = nf_frame_finish(core.tx_frame, type, seq, len, wire, cap);
    if (n) {
        hal_uart_write(wire, n);
    }
}

static void send_error(uint8_t code, uint8_t req_type, uint16_t seq, uint8_t field,
                       uint16_t index, int32_t value, bool cache_it, uint32_t req_crc)
{
    uint8_t *p = payload_out;
    p[0] = code;
    p[1] = req_type;
    p[2] = field;
    p[3] = 0;
    nf_put_u16(p + 4, index);
    nf_put_i32(p + 6, value);
    core.st.last_error = code;
    send_reply(NF_MSG_ERROR, seq, NF_ERROR_PAYLOAD_SIZE, cache_it, req_crc);
}

static const struct cache_entry *cache_find(uint16_t seq, uint32_t crc)
{
    for (unsigned i = 0; i < NF_PIPELINE_WINDOW; i++) {
        const struct cache_entry *e = &core.cache[i];
        if (e->valid && e->seq == seq && e->crc == crc) {
            return e;
        }
    }
    return NULL;
}

static void cache_clear(void)
{
    for (unsigned i = 0; i < NF_PIPELINE_WINDOW; i++) {
        core.cache[i].valid = false;
    }
}

/* ----- pipelined streams (PROTOCOL.md section 3a) ---------------------------------------- */
static uint16_t seq_before(uint16_t seq)
{
    return seq == 0 ? (uint16_t)(NF_SEQ_UNKNOWN - 1u) : (uint16_t)(seq - 1u);
}

static void accept(uint16_t seq)
{
    core.accepted_valid = true;
    core.accepted_seq = seq;
}

/* SAFE, the watchdog and HELLO end every stream: queued frames are dropped unanswered and the
 * next stream frame, having no accepted predecessor, gets ORDER. */
static void end_streams(void)
{
    core.accepted_valid = false;
    core.queue_count = 0;
    core.queue_head = 0;
}

static bool enqueue(const struct nf_frame *f)
{
    uint16_t n = (uint16_t)(NF_FRAME_OVERHEAD + f->len);
    if (core.queue_count >= QUEUE_DEPTH || n > QUEUE_FRAME) {
        return false;
    }
    struct queued *q = &core.queue[(core.queue_head + core.queue_count) % QUEUE_DEPTH];
    memcpy(q->frame, f->payload - NF_HEADER_SIZE, n);
    q->len = n;
    core.queue_count++;
    return true;
}

/* ----- request validation -------------------------------------------------------------- */
struct refusal {
    uint8_t code;
    uint8_t field;
    uint16_t index;
    int32_t value;
};

static bool refuse(struct refusal *r, uint8_t code, uint8_t field, uint16_t index, int32_t value)
{
    r->code = code;
    r->field = field;
    r->index = index;
    r->value = value;
    return false;
}

static bool check_vds(int32_t mv, struct refusal *r)
{
    if (mv < NF_LIMIT_VDS_MIN_MV || mv > NF_LIMIT_VDS_MAX_MV) {
        return refuse(r, NF_ERR_LIMIT, NF_FIELD_VDS, NF_INDEX_NONE, mv);
    }
    return true;
}

static bool check_read_bias(const uint8_t *p, struct refusal *r)
{
    int32_t vds = nf_get_i16(p);
    int32_t vgs = nf_get_i16(p + 2);
    if (!check_vds(vds, r)) {
        return false;
    }
    if (vgs > NF_LIMIT_READ_VGS_MAX_ABS_MV || vgs < -NF_LIMIT_READ_VGS_MAX_ABS_MV) {
        return refuse(r, NF_ERR_LIMIT, NF_FIELD_READ_VGS, NF_INDEX_NONE, vgs);
    }
    return true;
}

static bool width_ok(uint32_t us)
{
    uint64_t ns = (uint64_t)us * NS_PER_US;
    return ns >= NF_LIMIT_PULSE_WIDTH_MIN_NS && ns <= NF_LIMIT_PULSE_WIDTH_MAX_NS;
}

static int32_t us_value(uint32_t us)
{
    return us > (uint32_t)INT32_MAX ? INT32_MAX : (int32_t)us;
}

/* Decode and check a pulse frame into core.op (amplitudes, widths, longest width): the
 * amplitudes at amps, cell i's width at widths + stride * i (stride 0: one width for all). */
static bool check_pulse(const uint8_t *amps, const uint8_t *widths, uint8_t stride,
                        struct refusal *r)
{
    for (uint16_t i = 0; i < NF_CELLS; i++) {
        int32_t mv = nf_get_i16(amps + 2u * i);
        if (mv > NF_LIMIT_VGS_MAX_ABS_MV || mv < -NF_LIMIT_VGS_MAX_ABS_MV) {
            return refuse(r, NF_ERR_LIMIT, NF_FIELD_AMPLITUDE, i, mv);
        }
        core.op.amp_mv[i] = (int16_t)mv;
    }
    uint32_t longest = 0;
    for (uint16_t i = 0; i < NF_CELLS; i++) {
        uint32_t us = nf_get_u32(widths + (uint32_t)stride * i);
        if (core.op.amp_mv[i] == 0) {
            us = 0; /* no pulse here: the width means nothing */
        } else if (!width_ok(us)) {
            return refuse(r, NF_ERR_LIMIT, NF_FIELD_WIDTH, i, us_value(us));
        }
        core.op.width_us[i] = us;
        if (us > longest) {
            longest = us;
        }
    }
    core.op.longest_us = longest;
    if (nf_duty_available(&core.duty, hal_time_ns()) < (uint64_t)longest * NS_PER_US) {
        return refuse(r, NF_ERR_DUTY, NF_FIELD_DUTY, NF_INDEX_NONE, us_value(longest));
    }
    return true;
}

static bool check_pulse_frame(const uint8_t *p, struct refusal *r)
{
    return check_pulse(p, p + 2u * NF_CELLS, 4u, r);
}

/* ----- operations ---------------------------------------------------------------------- */
static void feed_watchdog(void)
{
    core.last_activity_ns = hal_time_ns();
    core.host_silent = false;
}

static void finish_op(void)
{
    core.op.kind = OP_NONE;
    core.st.state = NF_STATE_IDLE;
    hal_timer_cancel();
    feed_watchdog(); /* the host was legitimately silent while it waited */
}

static void trip_compliance(void)
{
    nf_analog_safe();
    core.interlock = true;
}

/* Readout reply payload (4.4) from core.read_*; returns its length. */
static uint16_t put_readout(void)
{
    uint8_t *p = payload_out;
    nf_put_u32(p, core.st.frames_applied);
    for (uint16_t i = 0; i < NF_CELLS; i++) {
        nf_put_f32(p + 4u + 4u * i, core.read_a[i]);
    }
    memcpy(p + 4u + 4u * NF_CELLS, core.read_range, NF_CELLS);
    return (uint16_t)(4u + 5u * NF_CELLS);
}

/* Read the array at the given bias and send the reply (or the compliance error). */
static void read_and_reply(uint8_t req_type, uint16_t seq, uint32_t crc, int16_t vds,
                           int16_t vgs)
{
    if (!nf_analog_set_bias(vds)) {
        send_error(NF_ERR_LIMIT, req_type, seq, NF_FIELD_VDS, NF_INDEX_NONE, vds, true, crc);
        return;
    }
    if (vgs != 0) {
        for (uint16_t i = 0; i < NF_CELLS; i++) {
            nf_analog_set_gate(i, vgs);
            nf_analog_stage_switch(i, true);
        }
        nf_analog_latch();
    }
    uint16_t bad_cell = 0;
    int32_t bad_na = 0;
    uint8_t err = nf_analog_read(NF_ALL_CELLS, core.read_a, core.read_range, &bad_cell, &bad_na);
    if (vgs != 0) {
        nf_analog_gates_off();
    }
    if (err == NF_ERR_COMPLIANCE) {
        trip_compliance();
        send_error(err, req_type, seq, NF_FIELD_CURRENT, bad_cell, bad_na, true, crc);
        return;
    }
    if (err != NF_ERR_NONE) {
        nf_analog_gates_off();
        send_error(err, req_type, seq, NF_FIELD_NONE, NF_INDEX_NONE, 0, true, crc);
        return;
    }
    send_reply((uint8_t)(req_type | NF_REPLY_BIT), seq, put_readout(), true, crc);
}

/* Open the switches of pulses that have ended; arm the timer for the next end. */
static void pulse_advance(void)
{
    uint32_t next = 0;
    bool changed = false;
    for (uint16_t i = 0; i < NF_CELLS; i++) {
        uint32_t w = core.op.width_us[i];
        if (core.op.amp_mv[i] == 0 || w == 0) {
            continue;
        }
        if (w <= core.op.done_us) {
            nf_analog_stage_switch(i, false);
            changed = true;
        } else if (next == 0 || w < next) {
            next = w;
        }
    }
    if (changed) {
        /* The switch makes the falling edge. The DAC keeps the amplitude behind the open
         * switch, where it reaches no gate, so a stream of frames rewrites only the channels
         * that change; nf_core_poll() zeroes every DAC once the host pauses (DAC_IDLE_NS). */
        nf_analog_latch();
        for (uint16_t i = 0; i < NF_CELLS; i++) {
            if (core.op.amp_mv[i] != 0 && core.op.width_us[i] != 0 &&
                core.op.width_us[i] <= core.op.done_us) {
                core.op.width_us[i] = 0;
            }
        }
    }
    if (next == 0) {
        uint8_t type = core.op.req_type;
        uint16_t seq = core.op.seq;
        uint32_t crc = core.op.crc;
        bool read = core.op.kind == OP_PULSE_READ;
        int16_t vds = core.op.read_vds_mv;
        int16_t vgs = core.op.read_vgs_mv;
        uint32_t longest = core.op.longest_us;
        finish_op();
        if (read) {
            read_and_reply(type, seq, crc, vds, vgs);
        } else {
            nf_put_u32(payload_out, core.st.frames_applied);
            nf_put_u32(payload_out + 4, longest);
            send_reply((uint8_t)(type | NF_REPLY_BIT), seq, 8, true, crc);
        }
        return;
    }
    core.op.done_us = next;
    uint64_t target = core.op.t0_ns + (uint64_t)next * NS_PER_US;
    uint64_t now = hal_time_ns();
    hal_timer_start_ns(target > now ? target - now : 0);
}

static void start_pulse(enum op_kind kind, uint8_t type, uint16_t seq, uint32_t crc)
{
    accept(seq);
    core.op.kind = kind;
    core.op.req_type = type;
    core.op.seq = seq;
    core.op.crc = crc;
    core.op.done_us = 0;
    core.st.state = NF_STATE_PULSING;
    /* checked in check_pulse_frame, with no time passing in between */
    nf_duty_charge(&core.duty, (uint64_t)core.op.longest_us * NS_PER_US, hal_time_ns());
    core.st.frames_applied++;
    for (uint16_t i = 0; i < NF_CELLS; i++) {
        if (core.op.amp_mv[i] != 0) {
            nf_analog_set_gate(i, core.op.amp_mv[i]);
            nf_analog_stage_switch(i, true);
        }
    }
    nf_analog_latch(); /* every pulse edge at once */
    /* The widths count from the edge, so the start time is taken once the switches have
     * latched: a frame whose DAC codes are all unchanged writes nothing before the edge, and
     * a start taken before it lost the latch's time from every pulse. */
    core.op.t0_ns = hal_time_ns();
    core.op.end_ns = core.op.t0_ns + (uint64_t)core.op.longest_us * NS_PER_US;
    pulse_advance();
}

static void sweep_point_start(void)
{
    uint16_t k = core.op.point;
    nf_analog_set_gate(core.op.cell, core.op.sweep_mv[k]);
    nf_analog_stage_switch(core.op.cell, true);
    nf_analog_latch();
    core.op.point_due_ns = hal_time_ns() + (uint64_t)core.op.dwell_us * NS_PER_US;
    hal_timer_start_ns((uint64_t)core.op.dwell_us * NS_PER_US);
}

static void sweep_advance(void)
{
    uint16_t k = core.op.point;
    uint16_t bad_cell = 0;
    int32_t bad_na = 0;
    uint8_t err = nf_analog_read(core.op.cell, core.read_a, core.read_range, &bad_cell, &bad_na);
    core.op.sweep_a[k] = core.read_a[core.op.cell];
    core.op.sweep_range[k] = core.read_range[core.op.cell];
    if (err != NF_ERR_NONE || k + 1u >= core.op.n_points) {
        uint8_t type = core.op.req_type;
        uint16_t seq = core.op.seq;
        uint32_t crc = core.op.crc;
        uint16_t n = core.op.n_points;
        nf_analog_gates_off();
        finish_op();
        if (err == NF_ERR_COMPLIANCE) {
            trip_compliance();
            send_error(err, type, seq, NF_FIELD_CURRENT, k, bad_na, true, crc);
        } else if (err != NF_ERR_NONE) {
            send_error(err, type, seq, NF_FIELD_NONE, k, 0, true, crc);
        } else {
            for (uint16_t i = 0; i < n; i++) {
                nf_put_f32(payload_out + 4u * i, core.op.sweep_a[i]);
            }
            memcpy(payload_out + 4u * n, core.op.sweep_range, n);
            send_reply((uint8_t)(type | NF_REPLY_BIT), seq, (uint16_t)(5u * n), true, crc);
        }
        return;
    }
    core.op.point++;
    sweep_point_start();
}

/* Stop whatever runs, every gate and the drain to 0 V, answer the stopped request. */
static void abort_op(void)
{
    if (core.op.kind == OP_PULSE || core.op.kind == OP_PULSE_READ) {
        /* the budget pays for on-time the gates really had, not for the planned width */
        uint64_t now = hal_time_ns();
        if (core.op.end_ns > now) {
            nf_duty_refund(&core.duty, core.op.end_ns - now);
        }
    }
    if (core.op.kind != OP_NONE) {
        uint8_t type = core.op.req_type;
        uint16_t seq = core.op.seq;
        uint32_t crc = core.op.crc;
        nf_analog_gates_off();
        finish_op();
        send_error(NF_ERR_ABORTED, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, 0, true, crc);
    }
    end_streams();
    nf_analog_safe();
}

/* ----- handlers ------------------------------------------------------------------------ */
static void put_string(uint8_t **p, const char *s)
{
    size_t n = strlen(s);
    if (n > 32u) {
        n = 32u;
    }
    **p = (uint8_t)n;
    memcpy(*p + 1, s, n);
    *p += 1 + n;
}

static uint16_t put_hello(void)
{
    uint8_t *p = payload_out;
    p[0] = NF_PROTOCOL_VERSION;
    p[1] = NF_BOARD_ROWS;
    p[2] = NF_BOARD_COLS;
    p[3] = (uint8_t)(hal_capabilities() | NF_CAP_PIPELINE);
    nf_put_u16(p + 4, (uint16_t)NF_MAX_PAYLOAD);
    p[6] = NF_PIPELINE_WINDOW;
    p[7] = 0;
    nf_put_u32(p + 8, (uint32_t)NF_BOARD_SERIAL);
    uint8_t *q = p + 12;
    put_string(&q, NF_FW_VERSION);
    put_string(&q, NF_BOARD_NAME);
    return (uint16_t)(q - p);
}

static uint16_t put_info(void)
{
    static const float gains[NF_TIA_GAIN_COUNT] = NF_TIA_GAINS_V_PER_A;
    uint8_t *p = payload_out;
    nf_put_u16(p + 0, (uint16_t)NF_LIMIT_VGS_MAX_ABS_MV);
    nf_put_u16(p + 2, (uint16_t)NF_LIMIT_READ_VGS_MAX_ABS_MV);
    nf_put_i16(p + 4, (int16_t)NF_LIMIT_VDS_MIN_MV);
    nf_put_i16(p + 6, (int16_t)NF_LIMIT_VDS_MAX_MV);
    nf_put_u32(p + 8, (uint32_t)((NF_LIMIT_PULSE_WIDTH_MIN_NS + NS_PER_US - 1u) / NS_PER_US));
    nf_put_u32(p + 12, (uint32_t)(NF_LIMIT_PULSE_WIDTH_MAX_NS / NS_PER_US));
    nf_put_f32(p + 16, (float)NF_LIMIT_COMPLIANCE_A);
    nf_put_u32(p + 20, NF_LIMIT_DUTY_CYCLE_MAX_PPM);
    nf_put_u32(p + 24, NF_LIMIT_WATCHDOG_TIMEOUT_MS);
    p[28] = NF_TIA_GAIN_COUNT;
    p[29] = NF_ADC_BITS;
    nf_put_u16(p + 30, 0);
    for (unsigned i = 0; i < NF_TIA_GAIN_COUNT; i++) {
        nf_put_f32(p + 32u + 4u * i, gains[i]);
    }
    return (uint16_t)(32u + 4u * NF_TIA_GAIN_COUNT);
}

static uint8_t status_flags(void)
{
    return (uint8_t)((core.interlock ? NF_FLAG_INTERLOCK : 0u) | core.st.flags |
                     (core.host_silent ? NF_FLAG_HOST_SILENT : 0u));
}

static uint16_t put_status(void)
{
    uint8_t *p = payload_out;
    uint64_t budget_us = nf_duty_available(&core.duty, hal_time_ns()) / NS_PER_US;
    p[0] = core.st.state;
    p[1] = status_flags();
    p[2] = core.st.last_error;
    p[3] = 0;
    nf_put_u32(p + 4, (uint32_t)(hal_time_ns() / NS_PER_MS));
    nf_put_u32(p + 8, core.st.frames_applied);
    nf_put_u32(p + 12, core.st.watchdog_trips);
    nf_put_u32(p + 16, core.st.rx_framing_errors);
    nf_put_u32(p + 20, core.st.rx_crc_errors);
    nf_put_u32(p + 24, core.st.retries_served);
    nf_put_i16(p + 28, (int16_t)nf_analog_bias_mv());
    nf_put_u16(p + 30, 0);
    nf_put_u32(p + 32, budget_us > 0xFFFFFFFFull ? 0xFFFFFFFFu : (uint32_t)budget_us);
    core.st.flags &= (uint8_t)~NF_FLAG_WATCHDOG_TRIPPED; /* cleared by this read */
    return NF_STATUS_PAYLOAD_SIZE;
}

static uint16_t put_heartbeat(void)
{
    uint8_t *p = payload_out;
    nf_put_u32(p, (uint32_t)(hal_time_ns() / NS_PER_MS));
    p[4] = core.st.state;
    p[5] = status_flags();
    nf_put_u16(p + 6, 0);
    return 8;
}

/* Payload length a request type needs; -1 = unknown type, -2 = variable (SWEEP). */
static int32_t expected_len(uint8_t type)
{
    switch (type) {
    case NF_MSG_HELLO:
    case NF_MSG_INFO:
    case NF_MSG_STATUS:
    case NF_MSG_SAFE:
    case NF_MSG_HEARTBEAT:
        return 0;
    case NF_MSG_SET_VDS:
        return 2;
    case NF_MSG_PULSE:
        return (int32_t)(6u * NF_CELLS);
    case NF_MSG_READ:
        return 4;
    case NF_MSG_PULSE_READ:
        return (int32_t)(PULSE_READ_HEAD + 6u * NF_CELLS);
    case NF_MSG_PULSE_READ_UNIFORM:
        return (int32_t)(UNIFORM_HEAD + 2u * NF_CELLS);
    case NF_MSG_SWEEP:
        return -2;
    case NF_MSG_WAIT:
        return 8;
    default:
        return -1;
    }
}

static bool drives_analog(uint8_t type)
{
    return type == NF_MSG_SET_VDS || type == NF_MSG_PULSE || type == NF_MSG_READ ||
           type == NF_MSG_PULSE_READ || type == NF_MSG_PULSE_READ_UNIFORM ||
           type == NF_MSG_SWEEP;
}

static bool check_sweep(const uint8_t *p, struct refusal *r)
{
    uint8_t row = p[0];
    uint8_t col = p[1];
    int32_t vds = nf_get_i16(p + 2);
    uint32_t dwell = nf_get_u32(p + 4);
    uint16_t n = nf_get_u16(p + 8);
    if (row >= NF_BOARD_ROWS || col >= NF_BOARD_COLS) {
        return refuse(r, NF_ERR_BAD_ARG, NF_FIELD_CELL, NF_INDEX_NONE, row * 256 + col);
    }
    if (n == 0 || n > NF_MAX_SWEEP_POINTS) {
        return refuse(r, NF_ERR_BAD_ARG, NF_FIELD_POINTS, NF_INDEX_NONE, n);
    }
    if (!check_vds(vds, r)) {
        return false;
    }
    if (!width_ok(dwell)) {
        return refuse(r, NF_ERR_LIMIT, NF_FIELD_DWELL, NF_INDEX_NONE, us_value(dwell));
    }
    for (uint16_t k = 0; k < n; k++) {
        int32_t mv = nf_get_i16(p + 10u + 2u * k);
        if (mv > NF_LIMIT_VGS_MAX_ABS_MV || mv < -NF_LIMIT_VGS_MAX_ABS_MV) {
            return refuse(r, NF_ERR_LIMIT, NF_FIELD_SWEEP_VGS, k, mv);
        }
        core.op.sweep_mv[k] = (int16_t)mv;
    }
    core.op.cell = (uint16_t)(row * NF_BOARD_COLS + col);
    core.op.n_points = n;
    core.op.point = 0;
    core.op.dwell_us = dwell;
    core.op.read_vds_mv = (int16_t)vds;
    return true;
}

static bool streamable(uint8_t base)
{
    return base == NF_MSG_PULSE || base == NF_MSG_PULSE_READ || base == NF_MSG_PULSE_READ_UNIFORM;
}

static void handle(const struct nf_frame *f)
{
    /* `type` is what the frame says (replies echo it, stream bit included); `base` is the
     * message it carries. */
    const uint8_t type = f->type;
    const bool stream = (type & NF_STREAM_BIT) != 0 && streamable((uint8_t)(type & ~NF_STREAM_BIT));
    const uint8_t base = stream ? (uint8_t)(type & ~NF_STREAM_BIT) : type;
    const uint16_t seq = f->seq;
    const uint32_t crc = f->crc;
    const uint8_t *p = f->payload;
    int32_t need = expected_len(base);

    if (need == -1) {
        send_error(NF_ERR_UNKNOWN_TYPE, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, type, false, 0);
        return;
    }
    bool len_ok = need >= 0 ? f->len == (uint16_t)need
                            : (f->len >= 10u && f->len == 10u + 2u * (uint32_t)nf_get_u16(p + 8));
    if (!len_ok) {
        send_error(NF_ERR_BAD_LENGTH, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, f->len, false, 0);
        return;
    }
    bool cached = is_cached_type(base);
    if (core.op.kind != OP_NONE) {
        if (seq == core.op.seq && crc == core.op.crc) {
            /* A retry of the running request: say BUSY (not cached) so the host knows the
             * board is alive and keeps waiting; the one OK reply comes when it ends. */
            send_error(NF_ERR_BUSY, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, 0, false, 0);
            return;
        }
        if (type == NF_MSG_SAFE) {
            abort_op();
            core.interlock = false;
            send_reply(NF_MSG_SAFE | NF_REPLY_BIT, seq, 0, true, crc);
            return;
        }
        if (type == NF_MSG_STATUS) {
            send_reply(NF_MSG_STATUS | NF_REPLY_BIT, seq, put_status(), false, 0);
            return;
        }
        if (type == NF_MSG_HEARTBEAT) {
            send_reply(NF_MSG_HEARTBEAT | NF_REPLY_BIT, seq, put_heartbeat(), false, 0);
            return;
        }
        if (stream && enqueue(f)) {
            return; /* handled, in arrival order, once the running operation has ended */
        }
        send_error(NF_ERR_BUSY, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, 0, false, 0);
        return;
    }
    const struct cache_entry *hit = cached ? cache_find(seq, crc) : NULL;
    if (hit) {
        core.st.retries_served++;
        hal_uart_write(hit->wire, hit->len);
        return;
    }
    if (stream && !(core.accepted_valid && core.accepted_seq == seq_before(seq))) {
        /* Its predecessor never ran (lost on the way, or refused): running this one now
         * would apply the stream out of order. Not cached, nothing applied. */
        int32_t last = core.accepted_valid ? core.accepted_seq : -1;
        send_error(NF_ERR_ORDER, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, last, false, 0);
        return;
    }
    if (core.interlock && drives_analog(base)) {
        send_error(NF_ERR_INTERLOCK, type, seq, NF_FIELD_NONE, NF_INDEX_NONE, 0, true, crc);
        return;
    }
    struct refusal r = {0, 0, NF_INDEX_NONE, 0};
    switch (base) {
    case NF_MSG_HELLO:
        cache_clear(); /* a new session is never a retry of an old one */
        end_streams();
        send_reply(NF_MSG_HELLO | NF_REPLY_BIT, seq, put_hello(), false, 0);
        return;
    case NF_MSG_INFO:
        accept(seq);
        send_reply(NF_MSG_INFO | NF_REPLY_BIT, seq, put_info(), true, crc);
        return;
    case NF_MSG_STATUS:
        send_reply(NF_MSG_STATUS | NF_REPLY_BIT, seq, put_status(), false, 0);
        return;
    case NF_MSG_HEARTBEAT:
        send_reply(NF_MSG_HEARTBEAT | NF_REPLY_BIT, seq, put_heartbeat(), false, 0);
        return;
    case NF_MSG_SAFE:
        abort_op();
        core.interlock = false;
        send_reply(NF_MSG_SAFE | NF_REPLY_BIT, seq, 0, true, crc);
        return;
    case NF_MSG_WAIT: {
        uint64_t us = nf_get_u64(p);
        uint64_t ns = us > UINT64_MAX / NS_PER_US ? UINT64_MAX : us * NS_PER_US;
        accept(seq);
        nf_analog_gates_off();
        hal_idle_ns(ns);
        feed_watchdog(); /* virtual time may have jumped past the deadline */
        send_reply(NF_MSG_WAIT | NF_REPLY_BIT, seq, 0, true, crc);
        return;
    }
    case NF_MSG_SET_VDS: {
        int32_t mv = nf_get_i16(p);
        if (check_vds(mv, &r) && nf_analog_set_bias(mv)) {
            accept(seq);
            send_reply(NF_MSG_SET_VDS | NF_REPLY_BIT, seq, 0, true, crc);
            return;
        }
        break;
    }
    case NF_MSG_READ:
        if (check_read_bias(p, &r)) {
            accept(seq);
            read_and_reply(type, seq, crc, nf_get_i16(p), nf_get_i16(p + 2));
            return;
        }
        break;
    case NF_MSG_PULSE:
        if (check_pulse_frame(p, &r)) {
            start_pulse(OP_PULSE, type, seq, crc);
            return;
        }
        break;
    case NF_MSG_PULSE_READ:
        if (check_read_bias(p, &r) && check_pulse_frame(p + PULSE_READ_HEAD, &r)) {
            core.op.read_vds_mv = nf_get_i16(p);
            core.op.read_vgs_mv = nf_get_i16(p + 2);
            start_pulse(OP_PULSE_READ, type, seq, crc);
            return;
        }
        break;
    case NF_MSG_PULSE_READ_UNIFORM:
        if (check_read_bias(p, &r) && check_pulse(p + UNIFORM_HEAD, p + 4, 0, &r)) {
            core.op.read_vds_mv = nf_get_i16(p);
            core.op.read_vgs_mv = nf_get_i16(p + 2);
            start_pulse(OP_PULSE_READ, type, seq, crc);
            return;
        }
        break;
    case NF_MSG_SWEEP:
        if (check_sweep(p, &r)) {
            if (!nf_analog_set_bias(core.op.read_vds_mv)) {
                refuse(&r, NF_ERR_LIMIT, NF_FIELD_VDS, NF_INDEX_NONE, core.op.read_vds_mv);
                break;
            }
            accept(seq);
            core.op.kind = OP_SWEEP;
            core.op.req_type = type;
            core.op.seq = seq;
            core.op.crc = crc;
            core.op.t0_ns = hal_time_ns();
            core.op.end_ns = core.op.t0_ns + (uint64_t)core.op.dwell_us * NS_PER_US * core.op.n_points;
            core.st.state = NF_STATE_SWEEPING;
            sweep_point_start();
            return;
        }
        break;
    default:
        break;
    }
    send_error(r.code, type, seq, r.field, r.index, r.value, cached, crc);
}

/* Stream frames that arrived during an operation, in arrival order, once it has ended (each
 * may start the next operation, which stops the loop until that one ends). */
static void run_queue(void)
{
    while (core.op.kind == OP_NONE && core.queue_count > 0) {
        struct queued *q = &core.queue[core.queue_head];
        core.queue_head = (core.queue_head + 1u) % QUEUE_DEPTH;
        core.queue_count--;
        struct nf_frame f;
        int32_t value = 0;
        if (nf_frame_parse(q->frame, q->len, &f, &value) == NF_ERR_NONE) {
            handle(&f); /* checked on arrival; parsed again only to point into the copy */
        }
    }
}

/* ----- frame intake -------------------------------------------------------------------- */
static void frame_received(void)
{
    size_t n = 0;
    if (!nf_cobs_decode(core.rx.buf, core.rx.len, core.decoded, sizeof core.decoded, &n)) {
        core.st.rx_framing_errors++;
        send_error(NF_ERR_FRAMING, 0, NF_SEQ_UNKNOWN, NF_FIELD_NONE, NF_INDEX_NONE, 0, false, 0);
        return;
    }
    struct nf_frame f;
    int32_t value = 0;
    uint8_t err = nf_frame_parse(core.decoded, n, &f, &value);
    if (err == NF_ERR_BAD_CRC) {
        core.st.rx_crc_errors++;
    } else if (err == NF_ERR_BAD_LENGTH && f.seq == NF_SEQ_UNKNOWN) {
        core.st.rx_framing_errors++;
    }
    if (f.seq != NF_SEQ_UNKNOWN || err == NF_ERR_NONE) {
        feed_watchdog(); /* the CRC held: the host is there */
    }
    if (err == NF_ERR_NONE && (f.type & NF_REPLY_BIT) != 0) {
        /* A reply or error frame is never answered: on a line that echoes (a tty left in
         * cooked mode, a loop-back) answering it would start an endless ping-pong. */
        core.st.rx_framing_errors++;
        return;
    }
    if (err != NF_ERR_NONE) {
        int32_t v = err == NF_ERR_BAD_LENGTH && f.seq == NF_SEQ_UNKNOWN ? 0 : value;
        send_error(err, f.type, f.seq, NF_FIELD_NONE, NF_INDEX_NONE, v, false, 0);
        return;
    }
    handle(&f);
}

void nf_core_rx(const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        enum nf_rx_event ev = nf_rx_push(&core.rx, data[i]);
        if (ev == NF_RX_FRAME) {
            frame_received();
            nf_rx_reset(&core.rx);
        } else if (ev == NF_RX_OVERFLOW) {
            core.st.rx_framing_errors++;
            send_error(NF_ERR_FRAMING, 0, NF_SEQ_UNKNOWN, NF_FIELD_NONE, NF_INDEX_NONE, 0, false,
                       0);
        }
    }
}

void nf_core_timer_expired(void)
{
    if (core.op.kind == OP_NONE) {
        return; /* a late expiry of a cancelled timer */
    }
    /* An early or stale expiry must never shorten a pulse: re-arm for what is left. */
    uint64_t now = hal_time_ns();
    uint64_t due = core.op.kind == OP_SWEEP
                       ? core.op.point_due_ns
                       : core.op.t0_ns + (uint64_t)core.op.done_us * NS_PER_US;
    if (now < due) {
        hal_timer_start_ns(due - now);
        return;
    }
    if (core.op.kind == OP_SWEEP) {
        sweep_advance();
    } else {
        pulse_advance();
    }
    run_queue();
}

void nf_core_poll(void)
{
    hal_wdt_kick();
    uint64_t now = hal_time_ns();
    uint64_t since = core.op.kind != OP_NONE && core.op.end_ns > core.last_activity_ns
                         ? core.op.end_ns
                         : core.last_activity_ns;
    if (core.op.kind == OP_NONE && nf_analog_dacs_nonzero() && now > core.last_activity_ns &&
        now - core.last_activity_ns > DAC_IDLE_NS) {
        nf_analog_gates_off();
    }
    if (!core.host_silent && now > since && now - since > WATCHDOG_NS) {
        abort_op();
        core.host_silent = true;
        core.st.watchdog_trips++;
        core.st.flags |= NF_FLAG_WATCHDOG_TRIPPED;
    }
}

void nf_core_init(void)
{
    memset(&core, 0, sizeof core);
    core.rx.buf = core.rx_buf;
    core.rx.cap = sizeof core.rx_buf;
    hal_timer_cancel();
    nf_analog_init();
    core.last_activity_ns = hal_time_ns();
    nf_duty_init(&core.duty, NF_LIMIT_DUTY_CYCLE_MAX_PPM, core.last_activity_ns);
}

void nf_core_get_status(struct nf_core_status *out)
{
    *out = core.st;
    out->flags = status_flags();
    out->vds_mv = (int16_t)nf_analog_bias_mv();
    out->duty_budget_ns = core.duty.tokens_ns;
}

void nf_core_safe(void)
{
    end_streams();
    if (core.op.kind != OP_NONE) {
        core.op.kind = OP_NONE;
        core.st.state = NF_STATE_IDLE;
        hal_timer_cancel();
    }
    nf_analog_safe();
}

bool nf_core_busy(void)
{
    return core.op.kind != OP_NONE;
}
