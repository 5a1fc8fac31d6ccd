/* The cue stage's host side in C: Eq. 1-3 of a frame pair, active cells to ROIs, the specks'
 * test and the moving camera's tolerated reference.
 *
 * A line-by-line twin of vision/encoder.py (`Encoder.encode`, change "mean-abs"),
 * vision/cues.py (`CueDetector.detect_with_cores` without region expansion), vision/specks.py
 * and vision/camera.py (`ToleratedReference`, against its numpy code): the same
 * integer sums, the same double arithmetic in the same order (built without FMA
 * contraction), the same loops, so the results equal the Python code's bit for bit.
 * tests/test_cue_kernel.py checks that on the synthetic scenes and on random inputs.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

typedef struct {
    int x0, y0, x1, y1; /* exclusive ends */
} box_t;

/* ------------------------------------------------------------------------------------------
 * Eq. 1-3
 */

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Sampled rows fetched ahead of the one being worked on. */
#ifndef AHEAD
#define AHEAD 8
#endif

/* d[0..n) = |a - b|; returns their sum, and adds to *over how many are greater than `lim`. */
static uint64_t absdiff_sum(const uint8_t *a, const uint8_t *b, uint8_t *d, int n,
                                 uint8_t lim, int32_t *over) {
    uint64_t acc = 0;
    int32_t above = 0;
    int x = 0;
#ifdef __SSE2__
    __m128i total = _mm_setzero_si128();
    const __m128i vlim = _mm_set1_epi8((char)lim), zero = _mm_setzero_si128();
    int64_t within = 0, blocks = 0;
    while (x + 16 <= n) {
        /* per byte lane, how many of up to 255 blocks of 16 pixels were within the limit */
        __m128i lanes = zero;
        int k = 0;
        for (; k < 255 && x + 16 <= n; k++, x += 16) {
            __m128i va = _mm_loadu_si128((const __m128i *)(a + x));
            __m128i vb = _mm_loadu_si128((const __m128i *)(b + x));
            __m128i vd = _mm_or_si128(_mm_subs_epu8(va, vb), _mm_subs_epu8(vb, va));
            _mm_storeu_si128((__m128i *)(d + x), vd);
            total = _mm_add_epi64(total, _mm_sad_epu8(va, vb));
            /* 0xFF (-1) where d <= lim: subtracting it counts one */
            lanes = _mm_sub_epi8(lanes, _mm_cmpeq_epi8(_mm_subs_epu8(vd, vlim), zero));
        }
        __m128i t = _mm_sad_epu8(lanes, zero);
        within += _mm_cvtsi128_si64(t) + _mm_cvtsi128_si64(_mm_unpackhi_epi64(t, t));
        blocks += k;
    }
    above += (int32_t)(16 * blocks - within);
    acc = (uint64_t)_mm_cvtsi128_si64(total) +
          (uint64_t)_mm_cvtsi128_si64(_mm_unpackhi_epi64(total, total));
#endif
    for (; x < n; x++) {
        uint8_t v = (uint8_t)(b[x] > a[x] ? b[x] - a[x] : a[x] - b[x]);
        d[x] = v;
        acc += v;
        above += v > lim;
    }
    *over += above;
    return acc;
}

/* The histogram of cur - prev over every HIST_COL_STEP-th pixel of a row: hist[d + 255]. */
#define HIST_COL_STEP 4
static void signed_hist(const uint8_t *prev, const uint8_t *cur, int n, int64_t *hist) {
    for (int x = 0; x < n; x += HIST_COL_STEP) hist[(int)cur[x] - (int)prev[x] + 255]++;
}

/* What the histogram of the signed change says: the twin of vision/camera.py
 * `ChangeStats.from_hist`, the same double arithmetic in the same order. */
#define CHANGED_LEVEL 16
#define NOISE_QUANTILE 0.25
#define Q_PER_S 0.3186
typedef struct {
    double changed_share, offset, noise_s;
} change_stats;

static double upto(const int64_t *cum, int i) { return i >= 0 ? (double)cum[i > 510 ? 510 : i] : 0.0; }

static change_stats nf_change_stats(const int64_t *hist) {
    int64_t cum[511];
    int64_t acc = 0;
    for (int i = 0; i < 511; i++) cum[i] = acc += hist[i];
    change_stats out = {0.0, 0.0, 0.0};
    double total = (double)cum[510];
    if (total <= 0) return out;
    double half = 0.5 * total;
    int m = 0;
    while (m < 511 && (double)cum[m] < half) m++;
    double width = upto(cum, m) - upto(cum, m - 1);
    out.offset = ((double)m - 0.5 + (half - upto(cum, m - 1)) / (width > 1.0 ? width : 1.0)) -
                 255.0;
    int c = (int)nearbyint(out.offset) + 255;
    int k = CHANGED_LEVEL;
    double changed = total - (upto(cum, c + k) - upto(cum, c - k - 1));
    double want = NOISE_QUANTILE * total;
    double inside = upto(cum, c) - upto(cum, c - 1);
    int r = 0;
    while (inside < want && r < 255) {
        r++;
        inside = upto(cum, c + r) - upto(cum, c - r - 1);
    }
    double before = r > 0 ? upto(cum, c + r - 1) - upto(cum, c - r) : 0.0;
    double lo = r == 0 ? 0.0 : (double)r - 0.5, step = r == 0 ? 0.5 : 1.0;
    double ring = inside - before;
    double q = lo + step * (want - before) / (ring > 1.0 ? ring : 1.0);
    out.changed_share = changed / total;
    out.noise_s = q / Q_PER_S;
    return out;
}

/* |cur - prev| of every `step`-th row (rows_s rows of w pixels) into `diff` (contiguous),
 * block sums over the R x C cells of m x n sampled pixels, and Eq. 1-3.
 * eq = {a, vth, plus1, bia1, plus2, bia2, vmax}; cm_rank < 0: no common mode.
 * Writes the change per cell and the pulses (R * C each), returns the common mode.
 * hist (511 counts, or NULL): adds the histogram of cur - prev over every hist_rows-th
 * sampled row and every HIST_COL_STEP-th pixel of it (the noise and brightness statistics of
 * vision/encoder.py); with `stats` (and hist) the floor under Eq. 1 is floor_per_s times the
 * noise scale read from it (the camera reference), and `stats` receives what it says.
 * speck_counts (R * C, or NULL): per cell, the pixels of the change image greater than
 * speck_lim (0..255; vision/specks.py). */
double nf_encode_mean_abs(const uint8_t *prev, ptrdiff_t prev_stride, const uint8_t *cur,
                          ptrdiff_t cur_stride, int rows_s, int w, int step, uint8_t *diff,
                          int R, int C, int m, int n, int cm_rank, const double *eq,
                          double *cells, double *pulses, int hist_rows, int64_t *hist,
                          double floor_per_s, change_stats *stats, int speck_lim,
                          int32_t *speck_counts) {
    const int K = R * C;
    int64_t sums[K];
    memset(sums, 0, sizeof sums);
    if (speck_counts != NULL) memset(speck_counts, 0, sizeof(int32_t) * (size_t)K);
    const uint8_t lim = (uint8_t)(speck_lim < 0 ? 0 : speck_lim > 255 ? 255 : speck_lim);
    for (int s = 0; s < rows_s; s++) {
        const uint8_t *a = prev + (ptrdiff_t)s * step * prev_stride;
        const uint8_t *b = cur + (ptrdiff_t)s * step * cur_stride;
        uint8_t *d = diff + (ptrdiff_t)s * w;
        if (AHEAD && s + AHEAD < rows_s) {
            /* The sampled rows are far apart: ask for the rows a few ahead now, so their
             * fetch overlaps this row's work (the hardware prefetcher sees no stream). */
            const uint8_t *na = a + (ptrdiff_t)AHEAD * step * prev_stride;
            const uint8_t *nb = b + (ptrdiff_t)AHEAD * step * cur_stride;
            for (int x = 0; x < w; x += 64) {
                __builtin_prefetch(na + x);
                __builtin_prefetch(nb + x);
            }
        }
        if (hist != NULL && s % hist_rows == 0) signed_hist(a, b, w, hist);
        int r = s / m;
        int32_t unused = 0;
        if (r >= R) { /* remainder rows: in the change image, not in a cell */
            absdiff_sum(a, b, d, w, 255, &unused);
            continue;
        }
        int64_t *row = sums + r * C;
        for (int c = 0; c < C; c++)
            row[c] += absdiff_sum(a + c * n, b + c * n, d + c * n, n, lim,
                                  speck_counts != NULL ? speck_counts + r * C + c : &unused);
        if (C * n < w) absdiff_sum(a + C * n, b + C * n, d + C * n, w - C * n, 255, &unused);
    }
    const double inv = 1.0 / (double)(m * n);
    for (int k = 0; k < K; k++) cells[k] = (double)sums[k] * inv;
    double cm = 0.0;
    if (stats != NULL && hist != NULL) {
        *stats = nf_change_stats(hist);
        cm = floor_per_s * stats->noise_s;
    } else if (cm_rank >= 0) {
        double sorted[K];
        memcpy(sorted, cells, sizeof sorted);
        qsort(sorted, (size_t)K, sizeof(double), cmp_double);
        cm = sorted[cm_rank];
    }
    const double a = eq[0], vth = eq[1], g1 = eq[2], b1 = eq[3], g2 = eq[4], b2 = eq[5],
                 vmax = eq[6];
    /* Over the noise floor (the camera reference) a cell's change below it is no change;
     * the common mode's Eq. 2 takes the absolute value. */
    const int over_floor = stats != NULL && hist != NULL;
    for (int k = 0; k < K; k++) {
        double v = (cells[k] - cm) * a;
        double v_abs = over_floor ? (v > 0.0 ? v : 0.0) : fabs(v);
        double x = v_abs > vth ? g1 * (v_abs - b1) : g2 * (v_abs - b2);
        pulses[k] = x > vmax ? vmax : x < -vmax ? -vmax : x;
    }
    return cm;
}

/* ------------------------------------------------------------------------------------------
 * Active cells to ROIs
 */

/* Integer parameters, in this order (vision/cue_kernel.py packs them). */
enum {
    P_CONNECTIVITY, P_PAD, P_MIN_SIDE, P_MIN_LONG_SIDE, P_TASK_PAD, P_TIGHTEN, P_MIN_COUNT,
    P_GROW_MARGIN, P_SPLIT_GAP, P_MIN_BAND, P_INT_COUNT
};
/* Double parameters. */
enum { D_MIN_LEVEL, D_NOISE_FACTOR, D_MIN_SHARE, D_BAND_SHARE, D_COUNT };

typedef struct {
    const int *ip;
    const double *dp;
    int R, C, H, W, m, n;
    const int *y_edges, *x_edges; /* R + 1 and C + 1 pixel edges */
    const uint8_t *active;        /* R x C */
    const uint8_t *change;        /* sampled |I(t) - I(t-1)|, NULL: no tightening */
    int change_rows, step;
    int ithresh; /* cv2.threshold's integer threshold for uint8: floor(level) */
    uint8_t *bin;   /* scratch: thresholded crop */
    int *cols, *rows, *idx;
    int overflow;
} ctx_t;

typedef struct {
    box_t *b;
    int n, cap;
} boxes_t;

static int push(ctx_t *k, boxes_t *l, box_t b) {
    if (l->n >= l->cap) {
        k->overflow = 1;
        return 0;
    }
    l->b[l->n++] = b;
    return 1;
}

static inline int imin(int a, int b) { return a < b ? a : b; }
static inline int imax(int a, int b) { return a > b ? a : b; }
static inline int ceil_div(int a, int b) { return -((-a) / b - ((-a) % b != 0 ? 1 : 0)); }
/* Python's max over mixed int/float values, compared as doubles. */
static inline double dmax(double a, double b) { return b > a ? b : a; }

static box_t cell_rect(const ctx_t *k, int r0, int c0, int r1, int c1) {
    box_t b = {k->x_edges[c0], k->y_edges[r0], k->x_edges[c1 + 1], k->y_edges[r1 + 1]};
    return b;
}

static box_t box_union(box_t a, box_t b) {
    box_t u = {imin(a.x0, b.x0), imin(a.y0, b.y0), imax(a.x1, b.x1), imax(a.y1, b.y1)};
    return u;
}

static int overlaps(box_t a, box_t b, int gap) {
    (void)gap;
    return a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
}

static int close_to(box_t a, box_t b, int gap) {
    return imax(a.x0, b.x0) - imin(a.x1, b.x1) <= gap &&
           imax(a.y0, b.y0) - imin(a.y1, b.y1) <= gap;
}

/* cues.py `_union_while`: replace the first pair `together` holds for by its union. */
static void union_while(boxes_t *l, int (*together)(box_t, box_t, int), int gap) {
    int joined = 1;
    while (joined && l->n > 1) {
        joined = 0;
        for (int i = 0; i < l->n && !joined; i++) {
            for (int j = i + 1; j < l->n; j++) {
                if (together(l->b[i], l->b[j], gap)) {
                    box_t u = box_union(l->b[i], l->b[j]);
                    memmove(l->b + j, l->b + j + 1, (size_t)(l->n - j - 1) * sizeof(box_t));
                    l->n--;
                    l->b[i] = u;
                    joined = 1;
                    break;
                }
            }
        }
    }
}

/* cues.py `_runs`: runs (first, last) of the sorted indices idx[0..n), split where
 * consecutive ones are more than `gap` apart; returns the number of runs in `out`. */
static int runs(const int *idx, int n, int gap, int *out) {
    if (n == 0) return 0;
    int count = 0, start = idx[0];
    for (int i = 1; i < n; i++) {
        if (idx[i] - idx[i - 1] > gap) {
            out[2 * count] = start;
            out[2 * count + 1] = idx[i - 1];
            count++;
            start = idx[i];
        }
    }
    out[2 * count] = start;
    out[2 * count + 1] = idx[n - 1];
    return count + 1;
}

/* cues.py `CueDetector._tighten`. Returns the fullest column count (`top`). */
static double tighten(ctx_t *k, box_t r, double floor_, boxes_t *out) {
    const int step = k->step;
    int s0 = ceil_div(r.y0, step), s1 = ceil_div(r.y1, step);
    if (s1 > k->change_rows) s1 = k->change_rows;
    if (s1 <= s0) return 0.0;
    const int wd = r.x1 - r.x0, ht = s1 - s0;
    int *cols = k->cols, *rows = k->rows, *idx = k->idx;
    uint8_t *bin = k->bin;
    memset(cols, 0, (size_t)wd * sizeof(int));
    for (int s = 0; s < ht; s++) {
        const uint8_t *src = k->change + (ptrdiff_t)(s0 + s) * k->W + r.x0;
        uint8_t *dst = bin + (ptrdiff_t)s * wd;
        if (k->ithresh < 0) {
            memset(dst, 1, (size_t)wd);
        } else if (k->ithresh >= 255) {
            memset(dst, 0, (size_t)wd);
        } else {
            const int t = k->ithresh;
            for (int x = 0; x < wd; x++) dst[x] = src[x] > t;
        }
        for (int x = 0; x < wd; x++) cols[x] += dst[x];
    }
    const int *ip = k->ip;
    const double *dp = k->dp;
    int top_i = cols[0];
    for (int x = 1; x < wd; x++) top_i = imax(top_i, cols[x]);
    const double top = (double)top_i;
    const double col_min = (double)ip[P_MIN_COUNT];
    double level = dmax(col_min, floor_);
    int nx = 0;
    for (int x = 0; x < wd; x++)
        if ((double)cols[x] >= level) idx[nx++] = x;
    int *xruns = (int *)malloc(sizeof(int) * 2 * (size_t)(nx + 1));
    int *yruns = (int *)malloc(sizeof(int) * 2 * (size_t)(ht + 1));
    if (!xruns || !yruns) {
        free(xruns);
        free(yruns);
        k->overflow = 1;
        return top;
    }
    int nrx = runs(idx, nx, ip[P_SPLIT_GAP], xruns);
    const int ygap = ceil_div(ip[P_SPLIT_GAP], step);
    for (int q = 0; q < nrx; q++) {
        int xa = xruns[2 * q], xb = xruns[2 * q + 1];
        int band_top_i = cols[xa];
        for (int x = xa + 1; x <= xb; x++) band_top_i = imax(band_top_i, cols[x]);
        const double band_top = (double)band_top_i;
        if (xb - xa + 1 < ip[P_MIN_BAND] || band_top < dp[D_BAND_SHARE] * top) continue;
        double keep = dmax(dmax(col_min, dp[D_MIN_SHARE] * band_top), floor_);
        int first = -1, last = -1;
        for (int x = xa; x <= xb; x++) {
            if ((double)cols[x] >= keep) {
                if (first < 0) first = x;
                last = x;
            }
        }
        if (first < 0) continue; /* (Python would fail here: min_share > 1) */
        xa = first;
        xb = last;
        int rtop = 0;
        for (int s = 0; s < ht; s++) {
            const uint8_t *p = bin + (ptrdiff_t)s * wd;
            int acc = 0;
            for (int x = xa; x <= xb; x++) acc += p[x];
            rows[s] = acc;
            rtop = imax(rtop, acc);
        }
        double rlevel = dmax((double)ip[P_MIN_COUNT], dp[D_MIN_SHARE] * (double)rtop);
        int ny = 0;
        for (int s = 0; s < ht; s++)
            if ((double)rows[s] >= rlevel) idx[ny++] = s;
        int nry = runs(idx, ny, ygap, yruns);
        for (int u = 0; u < nry; u++) {
            int ya = yruns[2 * u], yb = yruns[2 * u + 1];
            box_t b = {r.x0 + xa, imax((s0 + ya) * step - step + 1, r.y0), r.x0 + xb + 1,
                       imin((s0 + yb + 1) * step, r.y1)};
            if (!push(k, out, b)) break;
        }
    }
    free(xruns);
    free(yruns);
    return top;
}

/* cues.py `CueDetector._on_active`. */
static int on_active(const ctx_t *k, box_t b) {
    int r0 = imin(b.y0 / k->m, k->R - 1), r1 = imin((b.y1 - 1) / k->m, k->R - 1);
    int c0 = imin(b.x0 / k->n, k->C - 1), c1 = imin((b.x1 - 1) / k->n, k->C - 1);
    for (int r = r0; r <= r1; r++)
        for (int c = c0; c <= c1; c++)
            if (k->active[r * k->C + c]) return 1;
    return 0;
}

/* cues.py `CueDetector._tighten_grow`: the boxes of one component into `out`. */
static void tighten_grow(ctx_t *k, int r0, int c0, int r1, int c1, boxes_t *out) {
    const int R = k->R, C = k->C;
    box_t region = cell_rect(k, r0, c0, r1, c1);
    const int start = out->n;
    double top = tighten(k, region, 0.0, out);
    if (out->n == start) {
        push(k, out, region); /* nothing passes the pixel test: the chip's word wins */
        return;
    }
    const double floor_ = k->dp[D_MIN_SHARE] * top;
    const int g = k->ip[P_GROW_MARGIN];
    for (int it = 0; it < 2; it++) {
        box_t tight = out->b[start];
        for (int i = start + 1; i < out->n; i++) tight = box_union(tight, out->b[i]);
        box_t strips[4]; /* the cells each side grows by, as pixel rectangles */
        int ns = 0;
        if (tight.y0 - region.y0 < g && r0 > 0) {
            r0 -= 1;
            strips[ns++] = cell_rect(k, r0, c0, r0, c1);
        }
        if (region.y1 - tight.y1 < g && r1 < R - 1) {
            r1 += 1;
            strips[ns++] = cell_rect(k, r1, c0, r1, c1);
        }
        if (tight.x0 - region.x0 < g && c0 > 0) {
            c0 -= 1;
            strips[ns++] = cell_rect(k, r0, c0, r1, c0);
        }
        if (region.x1 - tight.x1 < g && c1 < C - 1) {
            c1 += 1;
            strips[ns++] = cell_rect(k, r0, c1, r1, c1);
        }
        if (ns == 0) break;
        region = cell_rect(k, r0, c0, r1, c1);
        for (int i = 0; i < ns; i++) tighten(k, strips[i], floor_, out);
    }
    if (out->n - start == 1) return;
    boxes_t mine = {out->b + start, out->n - start, out->cap - start};
    union_while(&mine, close_to, k->ip[P_SPLIT_GAP]);
    int kept = 0;
    for (int i = 0; i < mine.n; i++)
        if (on_active(k, mine.b[i])) kept++;
    if (kept > 0) { /* a box only in cells the chip left alone is not a cue (unless all are) */
        int w = 0;
        for (int i = 0; i < mine.n; i++)
            if (on_active(k, mine.b[i])) mine.b[w++] = mine.b[i];
        mine.n = w;
    }
    out->n = start + mine.n;
}

static box_t padded(box_t b, int pad, int W, int H) {
    box_t p = {imax(b.x0 - pad, 0), imax(b.y0 - pad, 0), imin(b.x1 + pad, W),
               imin(b.y1 + pad, H)};
    return p;
}

/* cues.py `_grow_span`. */
static void grow_span(int *a, int *b, int side, int limit) {
    int want = imin(side, limit);
    int missing = want - (*b - *a);
    if (missing <= 0) return;
    /* Python's floor division of a non-negative number */
    *a = imax(*a - missing / 2, 0);
    *b = *a + want;
    if (*b > limit) {
        *a = limit - want;
        *b = limit;
    }
}

static box_t at_least(box_t r, int side, int W, int H) {
    grow_span(&r.x0, &r.x1, side, W);
    grow_span(&r.y0, &r.y1, side, H);
    return r;
}

static box_t long_side_at_least(box_t r, int side, int W, int H) {
    int wd = r.x1 - r.x0, ht = r.y1 - r.y0;
    if (imax(wd, ht) >= side) return r;
    int along_x;
    if (W >= side && H >= side)
        along_x = wd >= ht;
    else if (W >= side || H >= side)
        along_x = W >= side;
    else
        along_x = W >= H;
    if (along_x)
        grow_span(&r.x0, &r.x1, side, W);
    else
        grow_span(&r.y0, &r.y1, side, H);
    return r;
}

static int box_cmp(const void *pa, const void *pb) {
    const box_t *a = (const box_t *)pa, *b = (const box_t *)pb;
    if (a->x0 != b->x0) return a->x0 < b->x0 ? -1 : 1;
    if (a->y0 != b->y0) return a->y0 < b->y0 ? -1 : 1;
    if (a->x1 != b->x1) return a->x1 < b->x1 ? -1 : 1;
    if (a->y1 != b->y1) return a->y1 < b->y1 ? -1 : 1;
    return 0;
}

/* The cue stage after the chip: threshold the read currents, then `detect_with_cores`.
 *
 * currents, threshold: R x C (A); active_out: R x C (0/1). grid = {R, C, H, W, m, n};
 * y_edges/x_edges: the cells' pixel edges. change: the sampled change image (change_rows x
 * W, contiguous) or NULL; common_mode in grey levels. rois/cores: room for `cap` boxes of
 * 4 ints each. Returns 0 (counts in n_out[0], n_out[1]), -1 if more than `cap` boxes were
 * needed or memory ran out, -2 for settings this kernel does not cover (region expansion). */
int nf_cues(const double *currents, const double *threshold, uint8_t *active_out,
            const int *grid, const int *y_edges, const int *x_edges, const uint8_t *change,
            int change_rows, int step, double common_mode, const int *ip, const double *dp,
            int *rois, int *cores, int cap, int *n_out) {
    ctx_t k = {0};
    k.ip = ip;
    k.dp = dp;
    k.R = grid[0];
    k.C = grid[1];
    k.H = grid[2];
    k.W = grid[3];
    k.m = grid[4];
    k.n = grid[5];
    k.y_edges = y_edges;
    k.x_edges = x_edges;
    k.active = active_out;
    k.change = ip[P_TIGHTEN] ? change : NULL;
    k.change_rows = change_rows;
    k.step = step;
    n_out[0] = n_out[1] = 0;
    const int R = k.R, C = k.C, K = R * C;
    int any = 0;
    for (int i = 0; i < K; i++) {
        active_out[i] = currents[i] > threshold[i];
        any |= active_out[i];
    }
    if (!any) return 0;
    double level = dmax(dp[D_MIN_LEVEL], dp[D_NOISE_FACTOR] * common_mode);
    k.ithresh = (int)floor(level);
    if (level >= 2147483647.0) k.ithresh = 255;
    if (level < -2147483647.0) k.ithresh = -1;

    box_t *store = (box_t *)malloc(sizeof(box_t) * (size_t)(3 * cap));
    int *scratch = NULL;
    uint8_t *bin = NULL;
    if (k.change) {
        /* cols (W), rows (change_rows), idx (column or row indices: the larger) */
        scratch = (int *)malloc(sizeof(int) * (size_t)(k.W + 2 * change_rows + k.W + 6));
        bin = (uint8_t *)malloc((size_t)k.W * (size_t)(change_rows + 1));
    }
    if (!store || (k.change && (!scratch || !bin))) {
        free(store);
        free(scratch);
        free(bin);
        return -1;
    }
    k.bin = bin;
    k.cols = scratch;
    k.rows = scratch ? scratch + k.W + 1 : NULL;
    k.idx = scratch ? scratch + k.W + change_rows + 2 : NULL; /* room: W + change_rows + 4 */
    boxes_t boxes = {store, 0, cap};
    boxes_t rl = {store + cap, 0, cap}, cl = {store + 2 * cap, 0, cap};

    /* components, in raster order of their first cell (cues.py `_grid_components`) */
    uint8_t seen[K];
    memset(seen, 0, sizeof seen);
    int stack[K];
    const int eight = ip[P_CONNECTIVITY] == 8;
    static const int dr[8] = {-1, 1, 0, 0, -1, -1, 1, 1}, dc[8] = {0, 0, -1, 1, -1, 1, -1, 1};
    for (int r = 0; r < R && !k.overflow; r++) {
        for (int c = 0; c < C && !k.overflow; c++) {
            if (!active_out[r * C + c] || seen[r * C + c]) continue;
            seen[r * C + c] = 1;
            int top = 0, r0 = r, c0 = c, r1 = r, c1 = c;
            stack[top++] = r * C + c;
            while (top) {
                int cell = stack[--top], i = cell / C, j = cell % C;
                r0 = imin(r0, i);
                r1 = imax(r1, i);
                c0 = imin(c0, j);
                c1 = imax(c1, j);
                for (int d = 0; d < (eight ? 8 : 4); d++) {
                    int y = i + dr[d], x = j + dc[d];
                    if (y >= 0 && y < R && x >= 0 && x < C && active_out[y * C + x] &&
                        !seen[y * C + x]) {
                        seen[y * C + x] = 1;
                        stack[top++] = y * C + x;
                    }
                }
            }
            boxes.n = 0;
            if (k.change)
                tighten_grow(&k, r0, c0, r1, c1, &boxes);
            else
                push(&k, &boxes, cell_rect(&k, r0, c0, r1, c1));
            for (int i = 0; i < boxes.n; i++) {
                box_t b = boxes.b[i];
                push(&k, &cl, padded(b, ip[P_TASK_PAD], k.W, k.H));
                box_t roi = padded(b, ip[P_PAD], k.W, k.H);
                if (ip[P_MIN_SIDE]) roi = at_least(roi, ip[P_MIN_SIDE], k.W, k.H);
                if (ip[P_MIN_LONG_SIDE]) roi = long_side_at_least(roi, ip[P_MIN_LONG_SIDE], k.W, k.H);
                push(&k, &rl, roi);
            }
        }
    }
    int status = k.overflow ? -1 : 0;
    if (!status) {
        union_while(&rl, overlaps, 0);
        union_while(&cl, overlaps, 0);
        qsort(rl.b, (size_t)rl.n, sizeof(box_t), box_cmp);
        qsort(cl.b, (size_t)cl.n, sizeof(box_t), box_cmp);
        memcpy(rois, rl.b, sizeof(box_t) * (size_t)rl.n);
        memcpy(cores, cl.b, sizeof(box_t) * (size_t)cl.n);
        n_out[0] = rl.n;
        n_out[1] = cl.n;
    }
    free(store);
    free(scratch);
    free(bin);
    return status;
}

/* Specks against an older frame (vision/specks.py, SpeckDetector._beyond_range): in sampled
 * rows s0..s1 and columns x0..x1 (exclusive ends), among the pixels near one whose change
 * against the previous frame (`change`, the sampled change image) is over the limit, those
 * of `old` (a whole frame like `cur`, row pitch old_stride, read on its sampled rows) further
 * than `level` (>= 0) grey levels from the range of `cur` (the whole H x W frame, row pitch
 * cur_stride) within a pixel of them: rows s * step - 1 .. s * step + 1 and columns
 * x - 1 .. x + 1, clamped to the frame. The range is moved by `offset` = old - cur
 * (saturating at 0 and 255). "Further than" is cv2.threshold's test on uint8: d > floor(level).
 * "Near": within SPECK_NEAR_PX along the row and SPECK_NEAR_ROWS sampled rows, the window
 * clipped to the rect. */
#define SPECK_NEAR_PX 4
#define SPECK_NEAR_ROWS 1
int nf_specks_beyond(const uint8_t *old, ptrdiff_t old_stride, const uint8_t *cur,
                     ptrdiff_t cur_stride, const uint8_t *change, ptrdiff_t change_stride, int H,
                     int W, int step, int s0, int s1, int x0, int x1, double level, int offset) {
    if (x1 <= x0 || s1 <= s0) return 0;
    const uint8_t lim = level >= 255.0 ? 255 : level <= 0.0 ? 0 : (uint8_t)floor(level);
    const uint8_t up = offset > 0 ? (uint8_t)(offset > 255 ? 255 : offset) : 0;
    const uint8_t down = offset < 0 ? (uint8_t)(offset < -255 ? 255 : -offset) : 0;
    /* The three rows' minimum and maximum over columns xa..xb, at p[1..n], the edge columns
     * repeated at p[0] and p[n + 1] (a neighbour beyond the frame is none: the pixel's own
     * value stands in); then the 3-wide range of column x is p[x - xa .. x - xa + 2]. */
    const int xa = x0 > 0 ? x0 - 1 : 0, xb = x1 < W ? x1 + 1 : W, n = xb - xa;
    const int w = x1 - x0;
    uint8_t *buf = malloc(2 * ((size_t)n + 2) + (size_t)w + 2 * SPECK_NEAR_PX + 16);
    if (!buf) return -1;
    uint8_t *pmin = buf, *pmax = buf + n + 2;
    /* the change rows s - NEAR_ROWS .. s + NEAR_ROWS in the rect, their maximum per column,
     * with SPECK_NEAR_PX zeros (never over the limit) either side */
    uint8_t *gpad = pmax + n + 2;
    memset(gpad, 0, (size_t)w + 2 * SPECK_NEAR_PX + 16);
    const int skip = x0 - xa; /* 1 where the column left of x0 is in the frame */
#ifdef __SSE2__
    const __m128i vlim = _mm_set1_epi8((char)lim), vup = _mm_set1_epi8((char)up),
                  vdown = _mm_set1_epi8((char)down), zero = _mm_setzero_si128();
#endif
    int count = 0;
    int64_t within = 0, blocks = 0; /* blocks of 16 pixels, and their pixels within */
    for (int s = s0; s < s1; s++) {
        int y = s * step;
        const uint8_t *ra = cur + (ptrdiff_t)(y > 0 ? y - 1 : 0) * cur_stride + xa;
        const uint8_t *rb = cur + (ptrdiff_t)y * cur_stride + xa;
        const uint8_t *rc = cur + (ptrdiff_t)(y + 1 < H ? y + 1 : H - 1) * cur_stride + xa;
        if (AHEAD && s + AHEAD < s1 && (s + AHEAD) * step + 1 < H) {
            /* rows far apart, the older frame long out of the caches: fetch ahead */
            const ptrdiff_t ahead = (ptrdiff_t)AHEAD * step;
            for (int x = 0; x < n; x += 64) {
                __builtin_prefetch(ra + ahead * cur_stride + x);
                __builtin_prefetch(rb + ahead * cur_stride + x);
                __builtin_prefetch(rc + ahead * cur_stride + x);
                __builtin_prefetch(old + (ptrdiff_t)(y + ahead) * old_stride + xa + x);
            }
        }
        int i = 0;
#ifdef __SSE2__
        for (; i + 16 <= n; i += 16) {
            __m128i a = _mm_loadu_si128((const __m128i *)(ra + i));
            __m128i b = _mm_loadu_si128((const __m128i *)(rb + i));
            __m128i c = _mm_loadu_si128((const __m128i *)(rc + i));
            _mm_storeu_si128((__m128i *)(pmin + 1 + i), _mm_min_epu8(_mm_min_epu8(a, b), c));
            _mm_storeu_si128((__m128i *)(pmax + 1 + i), _mm_max_epu8(_mm_max_epu8(a, b), c));
        }
#endif
        for (; i < n; i++) {
            uint8_t a = ra[i], b = rb[i], c = rc[i];
            uint8_t mn = a < b ? a : b, mx = a > b ? a : b;
            pmin[1 + i] = mn < c ? mn : c;
            pmax[1 + i] = mx > c ? mx : c;
        }
        pmin[0] = pmin[1];
        pmax[0] = pmax[1];
        pmin[n + 1] = pmin[n];
        pmax[n + 1] = pmax[n];
        const uint8_t *o = old + (ptrdiff_t)y * old_stride + x0;
        {
            const int ga = s - SPECK_NEAR_ROWS > s0 ? s - SPECK_NEAR_ROWS : s0;
            const int gb = s + SPECK_NEAR_ROWS < s1 - 1 ? s + SPECK_NEAR_ROWS : s1 - 1;
            uint8_t *gm = gpad + SPECK_NEAR_PX;
            memcpy(gm, change + (ptrdiff_t)ga * change_stride + x0, (size_t)w);
            for (int t = ga + 1; t <= gb; t++) {
                const uint8_t *gr = change + (ptrdiff_t)t * change_stride + x0;
                for (int i2 = 0; i2 < w; i2++) gm[i2] = gm[i2] > gr[i2] ? gm[i2] : gr[i2];
            }
        }
        const uint8_t *qn = pmin + skip, *qx = pmax + skip; /* column x0 - 1 (or x0) */
        int j = 0;
#ifdef __SSE2__
        __m128i lanes = zero; /* per byte lane, the blocks within the limit */
        int blocks_in_lanes = 0;
        for (; j + 16 <= w; j += 16) {
            __m128i lo = _mm_min_epu8(_mm_min_epu8(_mm_loadu_si128((const __m128i *)(qn + j)),
                                                   _mm_loadu_si128((const __m128i *)(qn + j + 1))),
                                      _mm_loadu_si128((const __m128i *)(qn + j + 2)));
            __m128i hi = _mm_max_epu8(_mm_max_epu8(_mm_loadu_si128((const __m128i *)(qx + j)),
                                                   _mm_loadu_si128((const __m128i *)(qx + j + 1))),
                                      _mm_loadu_si128((const __m128i *)(qx + j + 2)));
            lo = _mm_subs_epu8(_mm_adds_epu8(lo, vup), vdown);
            hi = _mm_subs_epu8(_mm_adds_epu8(hi, vup), vdown);
            __m128i v = _mm_loadu_si128((const __m128i *)(o + j));
            __m128i d = _mm_max_epu8(_mm_subs_epu8(v, hi), _mm_subs_epu8(lo, v));
            /* only near a pixel changed over the limit against the previous frame */
            __m128i gmax = _mm_loadu_si128((const __m128i *)(gpad + j));
            for (int k = 1; k <= 2 * SPECK_NEAR_PX; k++)
                gmax = _mm_max_epu8(gmax, _mm_loadu_si128((const __m128i *)(gpad + j + k)));
            __m128i moved = _mm_subs_epu8(gmax, vlim);
            d = _mm_andnot_si128(_mm_cmpeq_epi8(moved, zero), d);
            lanes = _mm_sub_epi8(lanes, _mm_cmpeq_epi8(_mm_subs_epu8(d, vlim), zero));
            if (++blocks_in_lanes == 255) {
                __m128i t = _mm_sad_epu8(lanes, zero);
                within += _mm_cvtsi128_si64(t) + _mm_cvtsi128_si64(_mm_unpackhi_epi64(t, t));
                blocks += blocks_in_lanes;
                blocks_in_lanes = 0;
                lanes = zero;
            }
        }
        {
            __m128i t = _mm_sad_epu8(lanes, zero);
            within += _mm_cvtsi128_si64(t) + _mm_cvtsi128_si64(_mm_unpackhi_epi64(t, t));
            blocks += blocks_in_lanes;
        }
#endif
        for (; j < w; j++) {
            int lo = qn[j] < qn[j + 1] ? qn[j] : qn[j + 1];
            int hi = qx[j] > qx[j + 1] ? qx[j] : qx[j + 1];
            lo = lo < qn[j + 2] ? lo : qn[j + 2];
            hi = hi > qx[j + 2] ? hi : qx[j + 2];
            lo = lo + up > 255 ? 255 : lo + up;
            lo = lo < down ? 0 : lo - down;
            hi = hi + up > 255 ? 255 : hi + up;
            hi = hi < down ? 0 : hi - down;
            int v = o[j];
            int d = v > hi ? v - hi : v < lo ? lo - v : 0;
            int gmax = 0;
            for (int k = 0; k <= 2 * SPECK_NEAR_PX; k++)
                gmax = gpad[j + k] > gmax ? gpad[j + k] : gmax;
            count += d > lim && gmax > lim;
        }
    }
    free(buf);
    return count + (int)(16 * blocks - within);
}

/* The bounding box (x, y, w, h, as cv2.boundingRect) of the pixels greater than `level`
 * (>= 0) in rows s0..s1 and columns x0..x1 of the change image `change` (row pitch
 * `stride`), relative to (x0, s0); all zero where there is none. */
void nf_over_box(const uint8_t *change, ptrdiff_t stride, int s0, int s1, int x0, int x1,
                 double level, int box[4]) {
    const uint8_t lim = level >= 255.0 ? 255 : level <= 0.0 ? 0 : (uint8_t)floor(level);
    int left = x1, right = -1, top = -1, bottom = -1;
    for (int s = s0; s < s1; s++) {
        const uint8_t *row = change + (ptrdiff_t)s * stride;
        int first = -1, last = -1;
        for (int x = x0; x < x1; x++) {
            if (row[x] > lim) {
                if (first < 0) first = x;
                last = x;
            }
        }
        if (first < 0) continue;
        if (top < 0) top = s;
        bottom = s;
        left = first < left ? first : left;
        right = last > right ? last : right;
    }
    if (top < 0) {
        box[0] = box[1] = box[2] = box[3] = 0;
        return;
    }
    box[0] = left - x0;
    box[1] = top - s0;
    box[2] = right - left + 1;
    box[3] = bottom - top + 1;
}

/* One cell of vision/specks.py (SpeckDetector._cell): q = {s0, s1, x0, x1, y0, y1, sides}, its
 * sampled rows, columns and pixel rows (exclusive ends) and the sides (1 top, 2 bottom, 4 left,
 * 8 right) it shares with a strong cell. box receives the frame box (x0, y0, x1, y1) of the
 * change over `level`; returns -1 where there is none or it reaches within SPECK_EDGE_PX of a
 * strong side, else the count of nf_specks_beyond (< -1: out of memory). */
#define SPECK_EDGE_PX 2
int nf_speck_cell(const uint8_t *old, ptrdiff_t old_stride, const uint8_t *cur,
                  ptrdiff_t cur_stride, const uint8_t *change, ptrdiff_t change_stride, int H,
                  int W, int step, const int32_t *q, double level, int offset, int box[4]) {
    int rel[4];
    nf_over_box(change, change_stride, q[0], q[1], q[2], q[3], level, rel);
    box[0] = box[1] = box[2] = box[3] = 0;
    if (rel[2] == 0) return -1;
    /* a sampled row stands for the rows up to the next sampled one either side */
    int y0 = (q[0] + rel[1]) * step - step + 1, y1 = (q[0] + rel[1] + rel[3]) * step;
    box[0] = q[2] + rel[0];
    box[1] = y0 > q[4] ? y0 : q[4];
    box[2] = q[2] + rel[0] + rel[2];
    box[3] = y1 < q[5] ? y1 : q[5];
    const int e = SPECK_EDGE_PX, sides = q[6];
    if (box[3] <= box[1] || ((sides & 1) && box[1] - q[4] < e) ||
        ((sides & 2) && q[5] - box[3] < e) || ((sides & 4) && box[0] - q[2] < e) ||
        ((sides & 8) && q[3] - box[2] < e))
        return -1;
    int count = nf_specks_beyond(old, old_stride, cur, cur_stride, change, change_stride, H, W,
                                 step, q[0], q[1], q[2], q[3], level, offset);
    return count < 0 ? -2 : count;
}

/* ------------------------------------------------------------------------------------------
 * The tolerated reference (vision/camera.py ToleratedReference, the twin of its numpy code)
 */

/* Pixels per block: a block of a sampled row takes the offset of the camera model at its
 * centre, to the nearest pixel. */
#define TOL_BLOCK 16

static inline uint8_t sat_add(int v, int offset) {
    v += offset;
    return (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v);
}

/* floor(d + 0.5), clamped to +-2^20 (far outside any frame), in the numpy twin's steps: the
 * truncation of a positive double rather than floor(), which SSE2 has no instruction for. */
static inline int nearest(double d) {
    double t = (d + 0.5) + 1048576.0;
    t = t >= 0.0 ? (t > 2097152.0 ? 2097152.0 : t) : 0.0; /* NaN (a degenerate model) too */
    return (int)t - 1048576;
}

/* The offsets of the blocks of row y: round(H^-1 (xc, y) - (xc, y)) at each block's centre
 * xc, hinv row-major, into ox[0..blocks), oy[0..blocks). */
static void block_offsets(const double *hinv, int W, double y, int blocks, int *ox, int *oy) {
    for (int b = 0; b < blocks; b++) {
        const int x0 = b * TOL_BLOCK, n = W - x0 < TOL_BLOCK ? W - x0 : TOL_BLOCK;
        const double xc = (double)x0 + 0.5 * (double)(n - 1);
        const double w = hinv[6] * xc + hinv[7] * y + hinv[8];
        ox[b] = nearest((hinv[0] * xc + hinv[1] * y + hinv[2]) / w - xc);
        oy[b] = nearest((hinv[3] * xc + hinv[4] * y + hinv[5]) / w - y);
    }
}

static inline uint8_t min3(uint8_t a, uint8_t b, uint8_t c) {
    const uint8_t m = a < b ? a : b;
    return m < c ? m : c;
}

static inline uint8_t max3(uint8_t a, uint8_t b, uint8_t c) {
    const uint8_t m = a > b ? a : b;
    return m > c ? m : c;
}

/* Pixels xa..xb-1 of a row with the 3 x 3 range (px = 1) around (x + ox, sy), which lies
 * inside the frame, in one pass: a row or column of it beyond the frame's border is read as
 * the border's own, which leaves the range as it is. */
static void tolerated_one(const uint8_t *prev, ptrdiff_t stride, int H, int W, int sy, int ox,
                          int xa, int xb, const uint8_t *c, int offset, uint8_t *o) {
    const uint8_t *p0 = prev + (ptrdiff_t)(sy > 0 ? sy - 1 : 0) * stride + ox;
    const uint8_t *p1 = prev + (ptrdiff_t)sy * stride + ox;
    const uint8_t *p2 = prev + (ptrdiff_t)(sy < H - 1 ? sy + 1 : sy) * stride + ox;
    /* the pixels whose columns x + ox - 1 and x + ox + 1 both lie inside */
    const int ia = xa > 1 - ox ? xa : 1 - ox, ib = xb < W - 1 - ox ? xb : W - 1 - ox;
    for (int x = xa; x < xb; x++) {
        if (x == ia && ia < ib) x = ib; /* the inner run below */
        if (x >= xb) break;
        const int l = x + ox > 0 ? x - 1 : x, r = x + ox < W - 1 ? x + 1 : x;
        int lo = min3(min3(p0[l], p0[x], p0[r]), min3(p1[l], p1[x], p1[r]),
                      min3(p2[l], p2[x], p2[r]));
        int hi = max3(max3(p0[l], p0[x], p0[r]), max3(p1[l], p1[x], p1[r]),
                      max3(p2[l], p2[x], p2[r]));
        lo = sat_add(lo, offset);
        hi = sat_add(hi, offset);
        const int v = c[x] > lo ? c[x] : lo;
        o[x] = (uint8_t)(v < hi ? v : hi);
    }
    if (offset == 0) {
        for (int x = ia; x < ib; x++) {
            const uint8_t lo = min3(min3(p0[x - 1], p0[x], p0[x + 1]),
                                    min3(p1[x - 1], p1[x], p1[x + 1]),
                                    min3(p2[x - 1], p2[x], p2[x + 1]));
            const uint8_t hi = max3(max3(p0[x - 1], p0[x], p0[x + 1]),
                                    max3(p1[x - 1], p1[x], p1[x + 1]),
                                    max3(p2[x - 1], p2[x], p2[x + 1]));
            const uint8_t v = c[x] > lo ? c[x] : lo;
            o[x] = v < hi ? v : hi;
        }
        return;
    }
    for (int x = ia; x < ib; x++) {
        int lo = min3(min3(p0[x - 1], p0[x], p0[x + 1]), min3(p1[x - 1], p1[x], p1[x + 1]),
                      min3(p2[x - 1], p2[x], p2[x + 1])) + offset;
        int hi = max3(max3(p0[x - 1], p0[x], p0[x + 1]), max3(p1[x - 1], p1[x], p1[x + 1]),
                      max3(p2[x - 1], p2[x], p2[x + 1])) + offset;
        lo = lo < 0 ? 0 : lo;
        lo = lo > 255 ? 255 : lo;
        hi = hi < 0 ? 0 : hi;
        hi = hi > 255 ? 255 : hi;
        const int v = c[x] > lo ? c[x] : lo;
        o[x] = (uint8_t)(v < hi ? v : hi);
    }
}

/* For every step-th row s of cur (rows of them), into row s of out: the current pixel
 * clamped into the range of prev within px pixels (rows and columns, inside the frame) of
 * its source, the pixel moved by its block's offset, that range shifted by `offset` grey
 * levels (saturating); the current pixel itself where the source lies outside prev. Frames
 * H x W. Returns 0, or -1 when out of memory. */
int nf_tolerated(const uint8_t *prev, ptrdiff_t prev_stride, const uint8_t *cur,
                 ptrdiff_t cur_stride, int H, int W, int step, int rows, const double *hinv,
                 int px, int offset, uint8_t *out, ptrdiff_t out_stride) {
    const int span = W + 2 * px, blocks = (W + TOL_BLOCK - 1) / TOL_BLOCK;
    uint8_t *buf = malloc((size_t)4 * (size_t)span + 2 * sizeof(int) * (size_t)blocks);
    if (!buf) return -1;
    uint8_t *vlo = buf, *vhi = buf + span, *lo = buf + 2 * span, *hi = buf + 3 * span;
    int *bx = (int *)(void *)(buf + 4 * (size_t)span), *by = bx + blocks;
    for (int s = 0; s < rows; s++) {
        const int y = s * step;
        const uint8_t *c = cur + (ptrdiff_t)y * cur_stride;
        uint8_t *o = out + (ptrdiff_t)s * out_stride;
        memcpy(o, c, (size_t)W);
        block_offsets(hinv, W, (double)y, blocks, bx, by);
        int b = 0;
        while (b < blocks) {
            const int ox = bx[b], oy = by[b];
            int e = b + 1;
            while (e < blocks && bx[e] == ox && by[e] == oy) e++;
            /* pixels xa..xb-1 of blocks b..e-1 whose source lies inside prev */
            int xa = b * TOL_BLOCK, xb = e * TOL_BLOCK < W ? e * TOL_BLOCK : W;
            b = e;
            const int sy = y + oy;
            if (sy < 0 || sy >= H) continue;
            if (xa < -ox) xa = -ox;
            if (xb > W - ox) xb = W - ox;
            if (xa >= xb) continue;
            if (px == 1) {
                tolerated_one(prev, prev_stride, H, W, sy, ox, xa, xb, c, offset, o);
                continue;
            }
            const int r0 = sy - px < 0 ? 0 : sy - px, r1 = sy + px >= H ? H - 1 : sy + px;
            /* columns ca..cb-1 of prev around them, at vlo[j + px]; beyond the frame the
             * sentinels that leave min and max alone */
            const int ca = xa + ox - px, cb = xb + ox + px;
            const int ia = ca < 0 ? 0 : ca, ib = cb > W ? W : cb;
            for (int j = ca; j < ia; j++) vlo[j + px] = 255, vhi[j + px] = 0;
            for (int j = ib; j < cb; j++) vlo[j + px] = 255, vhi[j + px] = 0;
            const uint8_t *p0 = prev + (ptrdiff_t)r0 * prev_stride;
            memcpy(vlo + ia + px, p0 + ia, (size_t)(ib - ia));
            memcpy(vhi + ia + px, p0 + ia, (size_t)(ib - ia));
            for (int r = r0 + 1; r <= r1; r++) {
                const uint8_t *p = prev + (ptrdiff_t)r * prev_stride;
                uint8_t *l = vlo + px, *h = vhi + px;
                for (int j = ia; j < ib; j++) {
                    const uint8_t v = p[j];
                    l[j] = v < l[j] ? v : l[j];
                    h[j] = v > h[j] ? v : h[j];
                }
            }
            /* pixel x: columns x + ox - px .. x + ox + px, at vlo[x + ox .. x + ox + 2 px] */
            const uint8_t *l0 = vlo + ox, *h0 = vhi + ox;
            memcpy(lo + xa, l0 + xa, (size_t)(xb - xa));
            memcpy(hi + xa, h0 + xa, (size_t)(xb - xa));
            for (int k = 1; k <= 2 * px; k++) {
                const uint8_t *l = l0 + k, *h = h0 + k;
                for (int x = xa; x < xb; x++) {
                    lo[x] = l[x] < lo[x] ? l[x] : lo[x];
                    hi[x] = h[x] > hi[x] ? h[x] : hi[x];
                }
            }
            if (offset) {
                for (int x = xa; x < xb; x++) {
                    lo[x] = sat_add(lo[x], offset);
                    hi[x] = sat_add(hi[x], offset);
                }
            }
            for (int x = xa; x < xb; x++) {
                const uint8_t v = c[x] > lo[x] ? c[x] : lo[x];
                o[x] = v < hi[x] ? v : hi[x];
            }
        }
    }
    free(buf);
    return 0;
}
