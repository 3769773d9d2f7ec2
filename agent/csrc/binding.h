/*
 * What every kernel binding (NAME_module.c) shares: the size check that turns a wrong
 * buffer into a ValueError instead of a write past it, and the release of a call's buffers.
 */
#ifndef NANOSWARM_BINDING_H
#define NANOSWARM_BINDING_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

static inline int check_size(const Py_buffer *b, Py_ssize_t want, const char *name)
{
    if (b->len != want) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, want);
        return 0;
    }
    return 1;
}

static inline void release(Py_buffer *b, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&b[i]);
}

#endif
