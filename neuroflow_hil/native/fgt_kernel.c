/* The floating-gate array's pulse and read step for small arrays (physics/fgt.py).
 *
 * Each function does, cell by cell in float32, what FloatingGateArray's numpy code does array
 * by array, in the same order of operations (no FMA: the loader passes -ffp-contract=off), so
 * the two agree to float32 rounding of exp/log/tanh/pow (numpy's vectorised versions differ
 * from libm in the last bit on some inputs). Noise comes from the same pre-scaled pools at the
 * same offsets. All state lives in numpy arrays owned by the Python object, written in place;
 * the few scalars that change per step live in the struct. Included by fgt_module.c, the
 * Python extension that is the only way in.
 */
#include <math.h>
#include <stdint.h>

#define FGT_NOISY 1     /* draw pulse / read noise */
#define FGT_CELLS 2     /* per-cell widths (pulse) or gate biases (current) from the struct */
#define FGT_OFFSETS 4096
#define FGT_WEAR_REFRESH_PULSES 32
#define FGT_LOGE2F 0.693147180559945309417232121458176568f

typedef struct {
    double t_uniform;      /* programming time shared by every cell, if t_uniform_valid */
    double inv_t0;         /* 1 / retention t0 */
    double width_key;      /* last uniform width (NaN: none yet) */
    double read_time;      /* how long a read holds its gate bias */
    int32_t n;             /* cells */
    int32_t noise_next;    /* cursor into offsets */
    int32_t pulses_since_wear;
    int32_t t_uniform_valid;
    float log_width;       /* log term of width_key */
    float scale, scale_pos, inv_ss, alpha, rs, floor_a_per_v, ret_loss;  /* V_s: holes, electrons */
    float wear_per_decade, q0;
    /* per-cell constants: coupling ratio, log of the rate at V_fg = 0 for holes and for
     * electrons */
    const float *coupling, *log_rate, *log_rate_pos, *vt0_minus, *k_ss_alpha;
    /* per-cell state; c = coupling * wear / V_s and log(c * R) follow the wear, for holes and
     * for electrons */
    float *x_prog, *moved_v, *wear, *c, *log_ck, *c_pos, *log_ck_pos;
    double *t_prog;
    /* noise: the four pre-scaled pools interleaved, [pool length][4] (rate, target, read
     * gain, read offset: one step touches one short run of memory), and the window offsets */
    const float *noise;
    const int64_t *offsets;
    /* per-call inputs and outputs (persistent buffers) */
    const double *amps, *widths, *vgs;
    float *shift;
} fgt_state;

/* np.maximum: the first operand when it is >= or NaN */
static inline float np_maxf(float a, float b) { return (a >= b || isnan(a)) ? a : b; }
/* np.minimum: the first operand when it is <= or NaN */
static inline float np_minf(float a, float b) { return (a <= b || isnan(a)) ? a : b; }

/* numpy's float32 logaddexp */
static inline float np_logaddexpf(float x, float y) {
    if (x == y) return x + FGT_LOGE2F;
    const float d = x - y;
    if (d > 0.0f) return x + log1pf(expf(-d));
    if (d <= 0.0f) return y + log1pf(expf(d));
    return d; /* NaN */
}

/* The injection constants of cell i with the coupling its wear leaves (FloatingGateArray
 * ._apply_wear). */
static inline void apply_wear(fgt_state *s, int i) {
    const float alpha = s->coupling[i] * np_maxf(s->wear[i], 1e-3f);
    const float log_alpha = logf(alpha);
    s->c[i] = alpha / s->scale;
    s->log_ck[i] = (log_alpha + s->log_rate[i]) - logf(s->scale);
    s->c_pos[i] = alpha / s->scale_pos;
    s->log_ck_pos[i] = (log_alpha + s->log_rate_pos[i]) - logf(s->scale_pos);
}

static int64_t next_offset(fgt_state *s) {
    int64_t off = s->offsets[s->noise_next];
    s->noise_next = (s->noise_next + 1) & (FGT_OFFSETS - 1);
    return off;
}

/* Retention: the factor every cell shares while they were programmed at one time. */
static float uniform_keep(const fgt_state *s, double clock) {
    double age = (clock - s->t_uniform) * s->inv_t0;
    double keep = 1.0 - (double)s->ret_loss * log1p(age);
    if (keep < 0.0) keep = 0.0;
    return (float)keep;
}

static inline float shift_at(const fgt_state *s, int i, double clock, int uniform, float keep_u) {
    if (s->ret_loss == 0.0f) return s->x_prog[i];
    if (uniform) return s->x_prog[i] * keep_u;
    float age = (float)((clock - s->t_prog[i]) * s->inv_t0);
    float keep = log1pf(age);
    keep *= -s->ret_loss;
    keep += 1.0f;
    keep = np_maxf(keep, 0.0f);
    return keep * s->x_prog[i];
}

static void fgt_refresh_wear(fgt_state *s) {
    for (int i = 0; i < s->n; i++) {
        float m = s->moved_v[i] / s->q0;
        m = 1.0f + m;
        m = log10f(m);
        m = s->wear_per_decade * m;
        m = 1.0f - m;
        m = np_maxf(m, 0.0f);
        s->wear[i] = m;
        apply_wear(s, i);
    }
    s->pulses_since_wear = 0;
}

static void fgt_shift(fgt_state *s, double clock) {
    int uniform = s->t_uniform_valid;
    float keep_u = (uniform && s->ret_loss != 0.0f) ? uniform_keep(s, clock) : 1.0f;
    for (int i = 0; i < s->n; i++) s->shift[i] = shift_at(s, i, clock, uniform, keep_u);
}

/* One pulse per cell from amps[i * stride] (0 V = none; stride 0: one amplitude for all) of
 * `width` (or s->widths with FGT_CELLS), all amplitudes first rounded to float32; returns the
 * clock after the pulse. */
static double pulse(fgt_state *s, double clock, const double *amps, int stride, double width,
                    int flags) {
    const int n = s->n;
    const int cells = flags & FGT_CELLS;
    int any = 0, all = 1;
    for (int i = 0; i < n; i++) {
        if ((float)amps[i * stride] != 0.0f) any = 1;
        else all = 0;
    }
    float wmax;
    if (cells) {
        wmax = (float)s->widths[0];
        for (int i = 1; i < n; i++) {  /* np.max: NaN wins */
            float w = (float)s->widths[i];
            if (w > wmax || isnan(w)) wmax = w;
            if (isnan(wmax)) break;
        }
    } else {
        wmax = (float)width;
        if (!(width == s->width_key)) {
            s->width_key = width;
            s->log_width = logf(np_maxf(wmax, 1e-12f));
        }
    }
    if (!any) return clock + (double)wmax;
    if (s->pulses_since_wear >= FGT_WEAR_REFRESH_PULSES) fgt_refresh_wear(s);
    s->pulses_since_wear++;

    const int uniform = s->t_uniform_valid;
    const float keep_u = (uniform && s->ret_loss != 0.0f) ? uniform_keep(s, clock) : 1.0f;
    const int noisy = flags & FGT_NOISY;
    const int64_t off = noisy ? next_offset(s) : 0;
    const float *nrate = s->noise + 4 * off, *ntarget = s->noise + 4 * (off + n) + 1;
    for (int i = 0; i < n; i++) {
        const float a = (float)amps[i * stride];
        if (a == 0.0f) {  /* no pulse: state and retention clock stay */
            if (uniform) s->t_prog[i] = s->t_uniform;
            continue;
        }
        const float x = shift_at(s, i, clock, uniform, keep_u);
        const float u = a - x;
        const float drive = copysignf(1.0f, u);
        const float mag = np_maxf(fabsf(u), 1e-6f);
        /* electrons (u > 0) and holes each through their own barrier */
        const float c = u > 0.0f ? s->c_pos[i] : s->c[i];
        float log_t = u > 0.0f ? s->log_ck_pos[i] : s->log_ck[i];
        log_t += cells ? logf(np_maxf((float)s->widths[i], 1e-12f)) : s->log_width;
        if (noisy) log_t += nrate[4 * i];
        float inv = -(c * mag);
        inv = np_logaddexpf(inv, log_t);
        float moved = -(inv / c);
        moved = mag - moved;
        if (noisy) {
            float share = moved / mag;
            share *= ntarget[4 * i];
            moved += share;
        }
        moved = np_maxf(moved, 0.0f);
        moved = np_minf(moved, mag);
        float x_new = moved * drive;
        x_new += x;
        if (all) {
            s->moved_v[i] += moved;
        } else {  /* pulsed cells restart their retention clock */
            s->moved_v[i] += fabsf(x_new - x);
            s->t_prog[i] = clock;
        }
        s->x_prog[i] = x_new;
    }
    s->t_uniform_valid = all;
    if (all) s->t_uniform = clock;
    return clock + (double)wmax;
}

/* Drain currents into out at gate bias vgs (or s->vgs with FGT_CELLS), at most ceiling. */
static void fgt_current(fgt_state *s, double clock, double vds, double vgs, double ceiling,
                        int flags, double *out) {
    const int n = s->n;
    const int uniform = s->t_uniform_valid;
    const float keep_u = (uniform && s->ret_loss != 0.0f) ? uniform_keep(s, clock) : 1.0f;
    const float vgs32 = (float)vgs, vds32 = (float)vds;
    const int per_cell = flags & FGT_CELLS, add_vgs = vgs != 0.0;
    const int series = vds > 0.0 && s->rs > 0.0f;
    const float rs_per_vds = series ? s->rs / vds32 : 0.0f;
    const float leak = s->floor_a_per_v * vds32;
    const int noisy = flags & FGT_NOISY;
    const int64_t off = noisy ? next_offset(s) : 0;
    const float *gain = s->noise + 4 * off + 2, *offset = s->noise + 4 * (off + n) + 3;
    for (int i = 0; i < n; i++) {
        float over = s->vt0_minus[i] - shift_at(s, i, clock, uniform, keep_u);
        if (per_cell) over += (float)s->vgs[i];
        else if (add_vgs) over += vgs32;
        over *= s->inv_ss;
        /* numpy's logaddexp(0, over) */
        float sp;
        if (over == 0.0f) sp = FGT_LOGE2F;
        else if (-over > 0.0f) sp = log1pf(expf(over));
        else if (-over <= 0.0f) sp = over + log1pf(expf(-over));
        else sp = -over;  /* NaN */
        sp = powf(sp, s->alpha);
        sp *= s->k_ss_alpha[i];
        float c = sp * vds32;
        if (series) c /= c * rs_per_vds + 1.0f;
        c += leak;
        if (noisy) {
            c *= gain[4 * i];
            c += offset[4 * i];
        }
        const double d = (double)c;
        out[i] = (d <= ceiling || isnan(d)) ? d : ceiling;  /* np.minimum */
    }
}

/* A read: hold vgs for the read time (a disturbing pulse, without noise, if vgs != 0), then
 * the currents into out; returns the clock after the read. */
static double fgt_read(fgt_state *s, double clock, double vds, double vgs, double ceiling,
                       int flags, double *out) {
    if (vgs != 0.0) {
        clock = pulse(s, clock, &vgs, 0, s->read_time, 0);
    } else {
        clock += s->read_time;
    }
    fgt_current(s, clock, vds, vgs, ceiling, flags & FGT_NOISY, out);
    return clock;
}

/* One frame step: the pulses amps[0..n) (as pulse), then a read (as fgt_read) into out. */
static double step(fgt_state *s, const double *amps, double clock, double width, double vds,
                   double vgs, double ceiling, int flags, double *out) {
    clock = pulse(s, clock, amps, 1, width, flags);
    return fgt_read(s, clock, vds, vgs, ceiling, flags & FGT_NOISY, out);
}
