/* The floating-gate frame step (fgt_kernel.c) as a Python extension module,
 * `neuroflow_hil.native.fgt_module`.
 *
 * The vision loop steps the chip once per frame right after the flow engine has had the
 * caches; there a ctypes call spends tens of microseconds in its own machinery, and copying the
 * amplitudes into the kernel's buffer first costs as much again. Here the amplitudes and the
 * result array come in through the buffer protocol. The state is the same `fgt_state` the
 * ctypes library works on (physics/fgt.py builds it once).
 *
 *   step(state, clock, amps, width, vds, vgs, ceiling, noisy, out) -> clock after the step
 *       state: the struct's address (int); amps: C-contiguous float64, one per cell;
 *       out: writable C-contiguous float64, one per cell.
 * Arrays of another type, layout or size raise TypeError before anything changes (the
 * caller then takes its general path).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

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

static PyObject *py_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError,
                        "step(state, clock, amps, width, vds, vgs, ceiling, noisy, out)");
        return NULL;
    }
    fgt_state *s = (fgt_state *)PyLong_AsVoidPtr(args[0]);
    if (s == NULL) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "step: no state");
        return NULL;
    }
    double v[5];  /* clock, width, vds, vgs, ceiling */
    const int at[5] = {1, 3, 4, 5, 6};
    for (int k = 0; k < 5; k++) {
        v[k] = PyFloat_AsDouble(args[at[k]]);
        if (v[k] == -1.0 && PyErr_Occurred()) return NULL;
    }
    const int noisy = PyObject_IsTrue(args[7]);
    if (noisy < 0) return NULL;
    Py_buffer amps, out;
    if (get_f64(args[2], &amps, PyBUF_SIMPLE, s->n, "amps")) return NULL;
    if (get_f64(args[8], &out, PyBUF_WRITABLE, s->n, "out")) {
        PyBuffer_Release(&amps);
        return NULL;
    }
    const double clock = step(s, (const double *)amps.buf, v[0], v[1], v[2], v[3], v[4],
                              noisy ? FGT_NOISY : 0, (double *)out.buf);
    PyBuffer_Release(&out);
    PyBuffer_Release(&amps);
    return PyFloat_FromDouble(clock);
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))py_step, METH_FASTCALL,
     "One frame step (uniform width): pulses, then a read into out; returns the clock."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "fgt_module",
                                    "The floating-gate frame step.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_fgt_module(void) { return PyModule_Create(&module); }
