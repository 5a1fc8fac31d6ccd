/* The init function every kernel module ends with: the module plus its SOURCE_DIGEST.
 *
 * The package build (hatch_build.py) defines NF_SOURCE_DIGEST, the digest of the C sources it
 * compiled (neuroflow_hil.native.sources_digest); neuroflow_hil.native refuses a module whose
 * digest is not that of the sources beside it, so an edited checkout never runs a stale kernel.
 */
#ifndef NF_MODULE_INIT_H
#define NF_MODULE_INIT_H

#ifndef NF_SOURCE_DIGEST
#error "NF_SOURCE_DIGEST is not defined: build the package (pip install .), which defines it"
#endif

#define NF_MODULE_INIT(name)                                                                   \
    PyMODINIT_FUNC PyInit_##name(void) {                                                       \
        PyObject *m = PyModule_Create(&module);                                                \
        if (m != NULL &&                                                                       \
            PyModule_AddStringConstant(m, "SOURCE_DIGEST", NF_SOURCE_DIGEST) < 0) {            \
            Py_DECREF(m);                                                                      \
            return NULL;                                                                       \
        }                                                                                      \
        return m;                                                                              \
    }

#endif
