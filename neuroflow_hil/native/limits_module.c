/* The driver's per-frame amplitude check as a Python extension module,
 * `neuroflow_hil.native.limits_module` (driver/chip.py, `Chip._check_pulses`).
 *
 * Right after the flow engine has had the caches, finding the peak |V_gs| of a small matrix
 * with numpy reductions or Python builtins costs ~50-100 us; one pass here costs a fraction.
 *
 *   peak_abs(amps) -> the largest |value| of a C-contiguous float64 array, NaN if any value
 *       is NaN or infinite (the caller refuses those); 0.0 for an empty one.
 * Another type or layout raises TypeError (the caller then checks in Python).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "module_init.h"
#include <math.h>

static PyObject *py_peak_abs(PyObject *self, PyObject *arg) {
    (void)self;
    Py_buffer view;
    if (PyObject_GetBuffer(arg, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "peak_abs: not a C-contiguous array");
        return NULL;
    }
    if (view.format == NULL || strcmp(view.format, "d") != 0) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_TypeError, "peak_abs: items must be float64");
        return NULL;
    }
    const double *v = (const double *)view.buf;
    const Py_ssize_t n = view.len / (Py_ssize_t)sizeof(double);
    double peak = 0.0;
    int finite = 1;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double m = fabs(v[i]);
        finite &= isfinite(m) != 0;
        if (m > peak) peak = m;
    }
    PyBuffer_Release(&view);
    return PyFloat_FromDouble(finite ? peak : NAN);
}

static PyMethodDef methods[] = {
    {"peak_abs", py_peak_abs, METH_O,
     "Largest |value| of a C-contiguous float64 array; NaN if any value is not finite."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "limits_module",
                                    "The driver's amplitude check.", -1, methods,
                                    NULL, NULL, NULL, NULL};

NF_MODULE_INIT(limits_module)
