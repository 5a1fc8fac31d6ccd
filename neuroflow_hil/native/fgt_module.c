/* The floating-gate kernel (fgt_kernel.c) as a Python extension module,
 * `neuroflow_hil.native.fgt_module`: the one way physics/fgt.py reaches it.
 *
 * The vision loop steps the chip once per frame right after the flow engine has had the
 * caches; there a ctypes call spent tens of microseconds in its own machinery (a cold pulse
 * 24 us through ctypes, a whole frame step 11 us here). Arrays come in through the buffer
 * protocol. `state` is the address (int) of the `fgt_state` that physics/fgt.py lays out once
 * over its numpy arrays; `flags` are FGT_NOISY | FGT_CELLS.
 *
 *   pulse(state, clock, amps, width, flags) -> clock after the pulses
 *   read(state, clock, vds, vgs, ceiling, flags, out) -> clock after the read
 *   step(state, clock, amps, width, vds, vgs, ceiling, flags, out) -> clock (pulse, then read)
 *   current(state, clock, vds, vgs, ceiling, flags, out) -> None
 *   shift(state, clock) -> None          (into the state's shift buffer)
 *   refresh_wear(state) -> None
 * amps: C-contiguous float64, one per cell, or None for the state's own amps buffer; out:
 * writable C-contiguous float64, one per cell. Arrays of another type, layout or size raise
 * TypeError before anything changes (the caller then copies them into the state's buffers).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "module_init.h"

#include "fgt_kernel.c"

static int get_f64(PyObject *obj, Py_buffer *view, int flags, Py_ssize_t n, const char *what) {
    if (PyObject_GetBuffer(obj, view, flags | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: not a C-contiguous array", what);
        return -1;
    }
    if (view->format == NULL || strcmp(view->format, "d") != 0 ||
        view->len != n * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_TypeError, "%s: needs %zd float64 values", what, n);
        return -1;
    }
    return 0;
}

static int arity(Py_ssize_t nargs, Py_ssize_t want, const char *usage) {
    if (nargs == want) return 0;
    PyErr_SetString(PyExc_TypeError, usage);
    return -1;
}

static fgt_state *state_arg(PyObject *obj) {
    fgt_state *s = (fgt_state *)PyLong_AsVoidPtr(obj);
    if (s == NULL && !PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "no state");
    return s;
}

/* Doubles from args[at[k]] into v[k]; -1 with an exception set on a non-number. */
static int doubles(PyObject *const *args, const int *at, int count, double *v) {
    for (int k = 0; k < count; k++) {
        v[k] = PyFloat_AsDouble(args[at[k]]);
        if (v[k] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

static int flags_arg(PyObject *obj, int *flags) {
    const long f = PyLong_AsLong(obj);
    if (f == -1 && PyErr_Occurred()) return -1;
    *flags = (int)f;
    return 0;
}

/* The amplitudes: a buffer (released by the caller when amps->obj is set) or, for None, the
 * state's own buffer. */
static const double *amps_arg(fgt_state *s, PyObject *obj, Py_buffer *amps) {
    amps->obj = NULL;
    if (obj == Py_None) return s->amps;
    if (get_f64(obj, amps, PyBUF_SIMPLE, s->n, "amps")) return NULL;
    return (const double *)amps->buf;
}

static PyObject *py_pulse(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (arity(nargs, 5, "pulse(state, clock, amps, width, flags)")) return NULL;
    fgt_state *s = state_arg(args[0]);
    double v[2];  /* clock, width */
    const int at[2] = {1, 3};
    int flags;
    if (s == NULL || doubles(args, at, 2, v) || flags_arg(args[4], &flags)) return NULL;
    Py_buffer amps;
    const double *a = amps_arg(s, args[2], &amps);
    if (a == NULL) return NULL;
    const double clock = pulse(s, v[0], a, 1, v[1], flags);
    if (amps.obj != NULL) PyBuffer_Release(&amps);
    return PyFloat_FromDouble(clock);
}

/* read and current: (state, clock, vds, vgs, ceiling, flags, out) */
static PyObject *read_or_current(PyObject *const *args, Py_ssize_t nargs, int is_read) {
    if (arity(nargs, 7, is_read ? "read(state, clock, vds, vgs, ceiling, flags, out)"
                                : "current(state, clock, vds, vgs, ceiling, flags, out)"))
        return NULL;
    fgt_state *s = state_arg(args[0]);
    double v[4];  /* clock, vds, vgs, ceiling */
    const int at[4] = {1, 2, 3, 4};
    int flags;
    if (s == NULL || doubles(args, at, 4, v) || flags_arg(args[5], &flags)) return NULL;
    Py_buffer out;
    if (get_f64(args[6], &out, PyBUF_WRITABLE, s->n, "out")) return NULL;
    double clock = v[0];
    if (is_read) clock = fgt_read(s, v[0], v[1], v[2], v[3], flags, (double *)out.buf);
    else fgt_current(s, v[0], v[1], v[2], v[3], flags, (double *)out.buf);
    PyBuffer_Release(&out);
    if (!is_read) Py_RETURN_NONE;
    return PyFloat_FromDouble(clock);
}

static PyObject *py_read(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    return read_or_current(args, nargs, 1);
}

static PyObject *py_current(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    return read_or_current(args, nargs, 0);
}

static PyObject *py_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (arity(nargs, 9, "step(state, clock, amps, width, vds, vgs, ceiling, flags, out)"))
        return NULL;
    fgt_state *s = state_arg(args[0]);
    double v[5];  /* clock, width, vds, vgs, ceiling */
    const int at[5] = {1, 3, 4, 5, 6};
    int flags;
    if (s == NULL || doubles(args, at, 5, v) || flags_arg(args[7], &flags)) return NULL;
    Py_buffer amps, out;
    const double *a = amps_arg(s, args[2], &amps);
    if (a == NULL) return NULL;
    if (get_f64(args[8], &out, PyBUF_WRITABLE, s->n, "out")) {
        if (amps.obj != NULL) PyBuffer_Release(&amps);
        return NULL;
    }
    const double clock = step(s, a, v[0], v[1], v[2], v[3], v[4], flags, (double *)out.buf);
    PyBuffer_Release(&out);
    if (amps.obj != NULL) PyBuffer_Release(&amps);
    return PyFloat_FromDouble(clock);
}

static PyObject *py_shift(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (arity(nargs, 2, "shift(state, clock)")) return NULL;
    fgt_state *s = state_arg(args[0]);
    const double clock = PyFloat_AsDouble(args[1]);
    if (s == NULL || (clock == -1.0 && PyErr_Occurred())) return NULL;
    fgt_shift(s, clock);
    Py_RETURN_NONE;
}

static PyObject *py_refresh_wear(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (arity(nargs, 1, "refresh_wear(state)")) return NULL;
    fgt_state *s = state_arg(args[0]);
    if (s == NULL) return NULL;
    fgt_refresh_wear(s);
    Py_RETURN_NONE;
}

#define FASTCALL(f) (PyCFunction)(void (*)(void))(f), METH_FASTCALL
static PyMethodDef methods[] = {
    {"pulse", FASTCALL(py_pulse), "Pulses on every cell; returns the clock after them."},
    {"read", FASTCALL(py_read), "A read into out; returns the clock after it."},
    {"step", FASTCALL(py_step), "One frame step: pulses, then a read into out; returns the clock."},
    {"current", FASTCALL(py_current), "Drain currents into out, the clock unchanged."},
    {"shift", FASTCALL(py_shift), "The threshold shifts now, into the state's shift buffer."},
    {"refresh_wear", FASTCALL(py_refresh_wear), "Recompute wear from the moved charge."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "fgt_module",
                                    "The floating-gate kernel.", -1, methods,
                                    NULL, NULL, NULL, NULL};

NF_MODULE_INIT(fgt_module)
