/* The cue kernel (cue_kernel.c) as a Python extension module, `neuroflow_hil.native.cue_module`.
 *
 * Called once per frame right after other work, a ctypes call spends ~0.1 ms on its own
 * machinery before the kernel starts (argument conversion, `ndarray.ctypes`); here numpy
 * arrays come in through the buffer protocol and the ROIs go out as tuples. The kernels hold
 * the GIL: they take tens of microseconds, and releasing the GIL for that long let the live
 * loop's capture and recording threads in, after which taking it back cost ~0.2 ms a frame.
 *
 * Arrays of another type or layout raise TypeError, of another shape ValueError (the callers
 * then run the Python code).
 *
 *   encode(ctx, prev, cur, diff, cells, pulses[, hist, hist_rows[, floor_per_s[, speck_lim,
 *          counts]]])
 *       -> common mode (float); with floor_per_s -> (changed share, offset, noise scale),
 *       the pulses taken over the floor floor_per_s * noise scale; counts: int32[R * C], per
 *       cell the pixels of the change image greater than speck_lim
 *       ctx: bytes, the packed `encode_ctx` (vision/cue_kernel.py builds it once)
 *       hist: int64[511], zeroed by the caller: the histogram of cur - prev + 255 over every
 *       hist_rows-th sampled row, every 4th pixel
 *   cues(ctx, currents, threshold, active, change | None, step, common_mode)
 *       -> (rois, cores) as lists of (x0, y0, x1, y1), or None if the kernel gave up
 *   specks(ctx, old, cur, change, step, level, offset, cells, strong, counts, px)
 *       -> [(cell, x0, y0, x1, y1)] (vision/specks.py SpeckDetector.find): the cells with
 *       counts >= px and change under `strong`, through nf_speck_cell. ctx: int32 R, C, the
 *       R + 1 pixel row edges, C + 1 column edges, R + 1 sampled row edges; old, cur: the
 *       older and the current frame, whole; change: the sampled change image
 *   tolerated(prev, cur, out, step, hinv, px, offset) -> None (nf_tolerated): the tolerated
 *       reference of cur's every step-th row into out (rows x W, rows = ceil(H / step));
 *       hinv: float64[9], the homography from the current frame back to the previous one
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "module_init.h"

#include "cue_kernel.c"

/* The kernels keep per-cell scratch on the stack: larger arrays keep the Python code. */
#define MAX_CELLS 4096

typedef struct {
    int32_t rows, width, step, R, C, m, n, cm_rank;
    double eq[7];
} encode_ctx;

typedef struct {
    int32_t grid[6];
    int32_t ip[P_INT_COUNT];
    int32_t pad_;
    double dp[D_COUNT];
    int32_t edges[]; /* R + 1 row edges, then C + 1 column edges */
} cue_ctx;

/* A buffer of `obj` with the item format `fmt` ("B" uint8, "d" float64, "?" bool). */
static int get(PyObject *obj, Py_buffer *view, int flags, const char *fmt, const char *what) {
    if (PyObject_GetBuffer(obj, view, flags | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: not a suitable array", what);
        return -1;
    }
    if (view->format == NULL || strcmp(view->format, fmt) != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_TypeError, "%s: items must be of format %s", what, fmt);
        return -1;
    }
    return 0;
}

static int check(int ok, const char *what) {
    if (!ok) PyErr_Format(PyExc_ValueError, "%s: wrong shape, type or layout", what);
    return ok;
}

static PyObject *py_encode(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6 && nargs != 8 && nargs != 9 && nargs != 11) {
        PyErr_SetString(PyExc_TypeError, "encode(ctx, prev, cur, diff, cells, pulses[, hist, "
                                         "hist_rows[, floor_per_s[, speck_lim, counts]]])");
        return NULL;
    }
    long hist_rows = 1;
    double floor_per_s = 0.0;
    long speck_lim = 0;
    if (nargs == 11) {
        speck_lim = PyLong_AsLong(args[9]);
        if (speck_lim == -1 && PyErr_Occurred()) return NULL;
    }
    if (nargs >= 9) {
        floor_per_s = PyFloat_AsDouble(args[8]);
        if (floor_per_s == -1.0 && PyErr_Occurred()) return NULL;
    }
    if (nargs >= 8) {
        hist_rows = PyLong_AsLong(args[7]);
        if (hist_rows == -1 && PyErr_Occurred()) return NULL;
        if (hist_rows < 1) {
            PyErr_SetString(PyExc_ValueError, "encode: hist_rows must be >= 1");
            return NULL;
        }
    }
    if (!PyBytes_Check(args[0]) || PyBytes_GET_SIZE(args[0]) != (Py_ssize_t)sizeof(encode_ctx)) {
        PyErr_SetString(PyExc_TypeError, "encode: bad context");
        return NULL;
    }
    const encode_ctx *c = (const encode_ctx *)PyBytes_AS_STRING(args[0]);
    if (c->R < 1 || c->C < 1 || c->R * c->C > MAX_CELLS || c->step < 1 || c->m < 1 || c->n < 1) {
        PyErr_SetString(PyExc_ValueError, "encode: bad context");
        return NULL;
    }
    Py_buffer prev, cur, diff, cells, pulses, hist = {0}, counts = {0};
    if (get(args[1], &prev, PyBUF_STRIDED_RO, "B", "prev")) return NULL;
    if (get(args[2], &cur, PyBUF_STRIDED_RO, "B", "cur")) goto fail_prev;
    if (get(args[3], &diff, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, "B", "diff")) goto fail_cur;
    if (get(args[4], &cells, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, "d", "cells")) goto fail_diff;
    if (get(args[5], &pulses, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, "d", "pulses")) goto fail_cells;
    if (nargs >= 8 && get(args[6], &hist, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, "q", "hist")) {
        PyBuffer_Release(&pulses);
        goto fail_cells;
    }
    if (nargs == 11 &&
        get(args[10], &counts, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, "i", "counts")) {
        PyBuffer_Release(&hist);
        PyBuffer_Release(&pulses);
        goto fail_cells;
    }
    const int K = c->R * c->C;
    /* frames: uint8, H x W with H covering the sampled rows, pixels adjacent in a row */
    int ok = check(prev.ndim == 2 && cur.ndim == 2 && prev.itemsize == 1 && cur.itemsize == 1 &&
                       prev.strides[1] == 1 && cur.strides[1] == 1 && prev.shape[1] == c->width &&
                       cur.shape[1] == c->width && prev.shape[0] == cur.shape[0] &&
                       (prev.shape[0] + c->step - 1) / c->step == c->rows &&
                       prev.strides[0] > 0 && cur.strides[0] > 0,
                   "frames") &&
             check(diff.len == (Py_ssize_t)c->rows * c->width, "diff") &&
             check(cells.len == (Py_ssize_t)sizeof(double) * K, "cells") &&
             check(pulses.len == (Py_ssize_t)sizeof(double) * K, "pulses") &&
             check(nargs == 6 || hist.len == (Py_ssize_t)sizeof(int64_t) * 511, "hist") &&
             check(nargs != 11 || counts.len == (Py_ssize_t)sizeof(int32_t) * K, "counts");
    double cm = 0.0;
    change_stats stats = {0.0, 0.0, 0.0};
    if (ok) {
        {
        cm = nf_encode_mean_abs(prev.buf, prev.strides[0], cur.buf, cur.strides[0], c->rows,
                                c->width, c->step, diff.buf, c->R, c->C, c->m, c->n,
                                c->cm_rank, c->eq, cells.buf, pulses.buf, (int)hist_rows,
                                nargs >= 8 ? (int64_t *)hist.buf : NULL, floor_per_s,
                                nargs >= 9 ? &stats : NULL, (int)speck_lim,
                                nargs == 11 ? (int32_t *)counts.buf : NULL);
        }
    }
    if (nargs == 11) PyBuffer_Release(&counts);
    if (nargs >= 8) PyBuffer_Release(&hist);
    PyBuffer_Release(&pulses);
    PyBuffer_Release(&cells);
    PyBuffer_Release(&diff);
    PyBuffer_Release(&cur);
    PyBuffer_Release(&prev);
    if (!ok) return NULL;
    if (nargs >= 9)
        return Py_BuildValue("(ddd)", stats.changed_share, stats.offset, stats.noise_s);
    return PyFloat_FromDouble(cm);
fail_cells:
    PyBuffer_Release(&cells);
fail_diff:
    PyBuffer_Release(&diff);
fail_cur:
    PyBuffer_Release(&cur);
fail_prev:
    PyBuffer_Release(&prev);
    return NULL;
}

static PyObject *boxes_to_list(const int *b, int n) {
    PyObject *list = PyList_New(n);
    if (!list) return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *t = Py_BuildValue("(iiii)", b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]);
        if (!t) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, i, t);
    }
    return list;
}

#define MAX_BOXES 1024

static PyObject *py_cues(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError,
                        "cues(ctx, currents, threshold, active, change, step, common_mode)");
        return NULL;
    }
    if (!PyBytes_Check(args[0]) || PyBytes_GET_SIZE(args[0]) < (Py_ssize_t)sizeof(cue_ctx)) {
        PyErr_SetString(PyExc_TypeError, "cues: bad context");
        return NULL;
    }
    const cue_ctx *c = (const cue_ctx *)PyBytes_AS_STRING(args[0]);
    const int R = c->grid[0], C = c->grid[1], K = R * C, W = c->grid[3];
    if (R < 1 || C < 1 || K > MAX_CELLS || c->grid[4] < 1 || c->grid[5] < 1) {
        PyErr_SetString(PyExc_ValueError, "cues: bad context");
        return NULL;
    }
    if (PyBytes_GET_SIZE(args[0]) != (Py_ssize_t)(sizeof(cue_ctx) + sizeof(int32_t) * (R + C + 2))) {
        PyErr_SetString(PyExc_TypeError, "cues: bad context");
        return NULL;
    }
    int step = (int)PyLong_AsLong(args[5]);
    double cm = PyFloat_AsDouble(args[6]);
    if (PyErr_Occurred()) return NULL;
    Py_buffer cur, thr, act, chg = {0};
    const int has_change = args[4] != Py_None;
    if (get(args[1], &cur, PyBUF_C_CONTIGUOUS, "d", "currents")) return NULL;
    if (get(args[2], &thr, PyBUF_C_CONTIGUOUS, "d", "threshold")) goto fail_cur;
    if (get(args[3], &act, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, "?", "active")) goto fail_thr;
    if (has_change && get(args[4], &chg, PyBUF_C_CONTIGUOUS, "B", "change")) goto fail_act;
    int ok = check(cur.len == (Py_ssize_t)sizeof(double) * K && cur.itemsize == 8, "currents") &&
             check(thr.len == (Py_ssize_t)sizeof(double) * K && thr.itemsize == 8, "threshold") &&
             check(act.len == K && act.itemsize == 1, "active") &&
             check(!has_change || (chg.itemsize == 1 && chg.ndim == 2 && chg.shape[1] == W),
                   "change") &&
             check(step >= 1, "step");
    PyObject *result = NULL;
    if (ok) {
        int *rois = PyMem_Malloc(sizeof(int) * 8 * MAX_BOXES), counts[2] = {0, 0}, status = -1;
        if (!rois) {
            PyErr_NoMemory();
        } else {
            {
            status = nf_cues(cur.buf, thr.buf, act.buf, c->grid, c->edges, c->edges + R + 1,
                             has_change ? chg.buf : NULL,
                             has_change ? (int)chg.shape[0] : 0, step, cm, c->ip, c->dp, rois,
                             rois + 4 * MAX_BOXES, MAX_BOXES, counts);
            }
            if (status != 0) {
                result = Py_NewRef(Py_None);
            } else {
                PyObject *a = boxes_to_list(rois, counts[0]);
                PyObject *b = a ? boxes_to_list(rois + 4 * MAX_BOXES, counts[1]) : NULL;
                result = b ? PyTuple_Pack(2, a, b) : NULL;
                Py_XDECREF(a);
                Py_XDECREF(b);
            }
            PyMem_Free(rois);
        }
    }
    if (has_change) PyBuffer_Release(&chg);
    PyBuffer_Release(&act);
    PyBuffer_Release(&thr);
    PyBuffer_Release(&cur);
    return result;
fail_act:
    PyBuffer_Release(&act);
fail_thr:
    PyBuffer_Release(&thr);
fail_cur:
    PyBuffer_Release(&cur);
    return NULL;
}

/* A float64 array or a Python sequence of numbers as `n` doubles; -1 with an exception set
 * where it is neither. */
static int doubles_of(PyObject *seq, double *out, int n, const char *what) {
    if (PyObject_CheckBuffer(seq)) {
        Py_buffer view;
        if (get(seq, &view, PyBUF_C_CONTIGUOUS, "d", what)) return -1;
        int ok = check(view.len == (Py_ssize_t)sizeof(double) * n, what);
        if (ok) memcpy(out, view.buf, sizeof(double) * (size_t)n);
        PyBuffer_Release(&view);
        return ok ? 0 : -1;
    }
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "%s: wrong length", what);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (int i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *py_specks(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 11) {
        PyErr_SetString(PyExc_TypeError, "specks(ctx, old, cur, change, step, level, offset, "
                                         "cells, strong, counts, px)");
        return NULL;
    }
    if (!PyBytes_Check(args[0]) || PyBytes_GET_SIZE(args[0]) < 2 * (Py_ssize_t)sizeof(int32_t)) {
        PyErr_SetString(PyExc_TypeError, "specks: bad context");
        return NULL;
    }
    const int32_t *ctx = (const int32_t *)PyBytes_AS_STRING(args[0]);
    const int R = ctx[0], C = ctx[1], K = R * C;
    if (R < 1 || C < 1 || K > MAX_CELLS ||
        PyBytes_GET_SIZE(args[0]) != (Py_ssize_t)sizeof(int32_t) * (2 + 2 * (R + 1) + C + 1)) {
        PyErr_SetString(PyExc_TypeError, "specks: bad context");
        return NULL;
    }
    /* pixel row edges, column edges, sampled row edges */
    const int32_t *ye = ctx + 2, *xe = ye + R + 1, *se = xe + C + 1;
    int step = (int)PyLong_AsLong(args[4]);
    double level = PyFloat_AsDouble(args[5]);
    int offset = (int)PyLong_AsLong(args[6]);
    double strong = PyFloat_AsDouble(args[8]);
    long px = PyLong_AsLong(args[10]);
    if (PyErr_Occurred()) return NULL;
    double cells[K], counts[K];
    if (doubles_of(args[7], cells, K, "cells") || doubles_of(args[9], counts, K, "counts"))
        return NULL;
    Py_buffer old, cur, chg;
    if (get(args[1], &old, PyBUF_STRIDED_RO, "B", "old")) return NULL;
    if (get(args[2], &cur, PyBUF_STRIDED_RO, "B", "cur")) goto fail_old;
    if (get(args[3], &chg, PyBUF_STRIDED_RO, "B", "change")) goto fail_cur;
    const int H = cur.ndim == 2 ? (int)cur.shape[0] : 0, W = cur.ndim == 2 ? (int)cur.shape[1] : 0;
    const int rows = step >= 1 ? (H + step - 1) / step : 0;
    int ok = check(cur.ndim == 2 && cur.itemsize == 1 && cur.strides[1] == 1 && cur.strides[0] > 0,
                   "cur") &&
             check(step >= 1 && old.ndim == 2 && old.itemsize == 1 && old.strides[1] == 1 &&
                       old.strides[0] > 0 && old.shape[0] == H && old.shape[1] == W,
                   "old") &&
             check(chg.ndim == 2 && chg.itemsize == 1 && chg.strides[1] == 1 &&
                       chg.strides[0] > 0 && chg.shape[0] >= rows && chg.shape[1] == W,
                   "change") &&
             check(ye[R] <= H && xe[C] <= W && se[R] <= rows, "context");
    PyObject *result = ok ? PyList_New(0) : NULL;
    for (int k = 0; result && k < K; k++) {
        if (counts[k] < (double)px || !(cells[k] < strong)) continue;
        const int r = k / C, c = k % C;
        const int sides = (r > 0 && cells[k - C] >= strong) |
                          (r < R - 1 && cells[k + C] >= strong) << 1 |
                          (c > 0 && cells[k - 1] >= strong) << 2 |
                          (c < C - 1 && cells[k + 1] >= strong) << 3;
        const int32_t q[7] = {se[r], se[r + 1], xe[c], xe[c + 1], ye[r], ye[r + 1], sides};
        int box[4];
        int count = nf_speck_cell(old.buf, old.strides[0], cur.buf, cur.strides[0], chg.buf,
                                  chg.strides[0], H, W, step, q, level, offset, box);
        if (count < -1) {
            Py_CLEAR(result);
            PyErr_NoMemory();
            break;
        }
        if (count < px) continue;
        PyObject *v = Py_BuildValue("(iiiii)", k, box[0], box[1], box[2], box[3]);
        if (!v || PyList_Append(result, v) != 0) {
            Py_XDECREF(v);
            Py_CLEAR(result);
            break;
        }
        Py_DECREF(v);
    }
    PyBuffer_Release(&chg);
    PyBuffer_Release(&cur);
    PyBuffer_Release(&old);
    return result;
fail_cur:
    PyBuffer_Release(&cur);
fail_old:
    PyBuffer_Release(&old);
    return NULL;
}

static PyObject *py_tolerated(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "tolerated(prev, cur, out, step, hinv, px, offset)");
        return NULL;
    }
    long step = PyLong_AsLong(args[3]);
    long px = PyLong_AsLong(args[5]);
    long offset = PyLong_AsLong(args[6]);
    if (PyErr_Occurred()) return NULL;
    Py_buffer prev, cur, out, hinv;
    if (get(args[0], &prev, PyBUF_STRIDED_RO, "B", "prev")) return NULL;
    if (get(args[1], &cur, PyBUF_STRIDED_RO, "B", "cur")) goto fail_prev;
    if (get(args[2], &out, PyBUF_STRIDED, "B", "out")) goto fail_cur;
    if (get(args[4], &hinv, PyBUF_C_CONTIGUOUS, "d", "hinv")) goto fail_out;
    const int H = cur.ndim == 2 ? (int)cur.shape[0] : 0, W = cur.ndim == 2 ? (int)cur.shape[1] : 0;
    const int rows = step >= 1 ? (int)((H + step - 1) / step) : 0;
    int ok = check(H > 0 && W > 0 && cur.itemsize == 1 && cur.strides[1] == 1 &&
                       cur.strides[0] > 0, "cur") &&
             check(step >= 1 && prev.ndim == 2 && prev.strides[1] == 1 && prev.strides[0] > 0 &&
                       prev.shape[0] == H && prev.shape[1] == W, "prev") &&
             check(out.ndim == 2 && out.strides[1] == 1 && out.strides[0] > 0 &&
                       out.shape[0] == rows && out.shape[1] == W, "out") &&
             check(hinv.len == 9 * (Py_ssize_t)sizeof(double), "hinv") &&
             check(px >= 1 && px <= 64 && offset >= -255 && offset <= 255, "px or offset");
    if (ok && nf_tolerated(prev.buf, prev.strides[0], cur.buf, cur.strides[0], H, W, (int)step,
                           rows, hinv.buf, (int)px, (int)offset, out.buf, out.strides[0]) != 0) {
        PyErr_NoMemory();
        ok = 0;
    }
    PyBuffer_Release(&hinv);
    PyBuffer_Release(&out);
    PyBuffer_Release(&cur);
    PyBuffer_Release(&prev);
    if (!ok) return NULL;
    Py_RETURN_NONE;
fail_out:
    PyBuffer_Release(&out);
fail_cur:
    PyBuffer_Release(&cur);
fail_prev:
    PyBuffer_Release(&prev);
    return NULL;
}

static PyObject *py_layout(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
    /* sizes and offsets, so the Python side can check its packing, and the largest array */
    return Py_BuildValue("{s:n,s:n,s:n,s:i}", "encode_ctx", (Py_ssize_t)sizeof(encode_ctx),
                         "cue_ctx", (Py_ssize_t)sizeof(cue_ctx), "cue_dp",
                         (Py_ssize_t)offsetof(cue_ctx, dp), "max_cells", MAX_CELLS);
}

static PyMethodDef methods[] = {
    {"encode", (PyCFunction)(void (*)(void))py_encode, METH_FASTCALL,
     "Eq. 1-3 of a frame pair into diff and out"},
    {"cues", (PyCFunction)(void (*)(void))py_cues, METH_FASTCALL,
     "threshold the currents and find the ROIs"},
    {"specks", (PyCFunction)(void (*)(void))py_specks, METH_FASTCALL,
     "per rectangle, the box of the specks and those of an older frame beyond the range"},
    {"tolerated", (PyCFunction)(void (*)(void))py_tolerated, METH_FASTCALL,
     "the tolerated reference of a frame's sampled rows"},
    {"layout", py_layout, METH_NOARGS, "struct sizes and offsets"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "cue_module",
                                    "The compiled cue stage (see cue_kernel.c).", -1, methods,
                                    NULL, NULL, NULL, NULL};

NF_MODULE_INIT(cue_module)
