/* native_common.h: the argument parsing shared by the two compiled modules, envs._native
 * (envs/_native.c: kinematics, leg torques, simulator state) and mpc._native (mpc/_native.c:
 * references, footholds, swing). Static functions, one copy per extension; included first,
 * it brings in Python's and numpy's headers. setup.py puts the repository root on the
 * include path of both extensions. */
#ifndef SOLOSTEP_NATIVE_COMMON_H
#define SOLOSTEP_NATIVE_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* --------------------------------------------------------------------- argument parsing */
/* A C-contiguous float64 (or bool) view of `obj` with exactly n values (new reference). */
static PyArrayObject *as_array(PyObject *obj, int typenum, npy_intp n, const char *name) {
    PyArrayObject *a = (PyArrayObject *)PyArray_FROM_OTF(obj, typenum, NPY_ARRAY_IN_ARRAY);
    if (a == NULL) return NULL;
    if (PyArray_SIZE(a) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd values, got %zd", name, (Py_ssize_t)n,
                     (Py_ssize_t)PyArray_SIZE(a));
        Py_DECREF(a);
        return NULL;
    }
    return a;
}

static int parse_arrays(PyObject *const *objs, PyArrayObject **arrs, const int *types, const npy_intp *sizes,
                        const char *const *names, int count) {
    for (int i = 0; i < count; i++) {
        arrs[i] = as_array(objs[i], types[i], sizes[i], names[i]);
        if (arrs[i] == NULL) {
            for (int k = 0; k < i; k++) Py_DECREF(arrs[k]);
            return -1;
        }
    }
    return 0;
}

static void release(PyArrayObject **arrs, int count) {
    for (int i = 0; i < count; i++) Py_DECREF(arrs[i]);
}

#define DATA(a) ((const double *)PyArray_DATA(a))

#endif /* SOLOSTEP_NATIVE_COMMON_H */
