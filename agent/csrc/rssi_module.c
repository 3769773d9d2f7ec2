/*
 * The binding of the RSSI tracker (rssi.h) for Python: the tracker's state and its queue
 * are numpy buffers that agent.neighbours.RssiTracker allocates (STATE_BYTES, and
 * PACKET_BYTES a packet); `take` hands the kernel each packet of a tick, `near` returns the
 * senders near as a dict.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "rssi.h"

/* The tracker in `state` and its queue in `queue`, or NULL (an error set) when their sizes
 * are not a tracker's. */
static ns_rssi *tracker(Py_buffer *state, Py_buffer *queue)
{
    if (state->len != (Py_ssize_t)sizeof(ns_rssi)) {
        PyErr_Format(PyExc_ValueError, "state: %zd bytes, expected %zd", state->len,
                     (Py_ssize_t)sizeof(ns_rssi));
        return NULL;
    }
    ns_rssi *t = state->buf;
    if (t->cap < 1 || queue->len != (Py_ssize_t)t->cap * (Py_ssize_t)sizeof(ns_rssi_packet)) {
        PyErr_Format(PyExc_ValueError, "queue: %zd bytes, not %d packets", queue->len, t->cap);
        return NULL;
    }
    return t;
}

static PyObject *init(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer state;
    int cap;
    if (!PyArg_ParseTuple(args, "w*i", &state, &cap))
        return NULL;
    int ok = state.len == (Py_ssize_t)sizeof(ns_rssi) && cap >= 1;
    if (ok)
        ns_rssi_init(state.buf, cap);
    else
        PyErr_SetString(PyExc_ValueError, "init: not a tracker's state, or no room");
    PyBuffer_Release(&state);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

/* Packet `data`'s sender byte and length; -1 with an error set when it is not bytes-like. */
static int sender_of(PyObject *data, Py_ssize_t *len)
{
    if (PyBytes_Check(data)) {
        *len = PyBytes_GET_SIZE(data);
        return *len >= 2 ? (uint8_t)PyBytes_AS_STRING(data)[1] : 0;
    }
    Py_buffer b;
    if (PyObject_GetBuffer(data, &b, PyBUF_SIMPLE) < 0)
        return -1;
    *len = b.len;
    const int j = b.len >= 2 ? ((const uint8_t *)b.buf)[1] : 0;
    PyBuffer_Release(&b);
    return j;
}

static PyObject *take(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer state, queue;
    PyObject *packets, *rssi;
    int me;
    long long tick, window;
    if (!PyArg_ParseTuple(args, "w*w*O!O!iLL", &state, &queue, &PyTuple_Type, &packets,
                          &PyTuple_Type, &rssi, &me, &tick, &window))
        return NULL;
    ns_rssi *t = tracker(&state, &queue);
    int ok = t != NULL;
    if (ok && PyTuple_GET_SIZE(rssi) != PyTuple_GET_SIZE(packets)) {
        PyErr_SetString(PyExc_ValueError, "take: one RSSI byte a packet");
        ok = 0;
    }
    if (ok) {
        ns_rssi_packet *q = queue.buf;
        ns_rssi_expire(t, q, tick - window);
        const Py_ssize_t n = PyTuple_GET_SIZE(packets);
        for (Py_ssize_t i = 0; i < n && ok; i++) {
            Py_ssize_t len = 0;
            const int j = sender_of(PyTuple_GET_ITEM(packets, i), &len);
            const long magnitude = PyLong_AsLong(PyTuple_GET_ITEM(rssi, i));
            ok = j >= 0 && !(magnitude == -1 && PyErr_Occurred());
            if (ok && (magnitude > INT32_MAX || magnitude < -INT32_MAX)) {
                PyErr_SetString(PyExc_OverflowError, "take: an RSSI byte out of range");
                ok = 0;
            }
            if (ok && len >= 3 && j != me)
                ns_rssi_add(t, q, j, -(int32_t)magnitude, tick);
        }
    }
    PyBuffer_Release(&state);
    PyBuffer_Release(&queue);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *near(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer state, queue;
    long long tick, window;
    int min_packets;
    double near_dbm;
    if (!PyArg_ParseTuple(args, "w*w*LLid", &state, &queue, &tick, &window, &min_packets,
                          &near_dbm))
        return NULL;
    ns_rssi *t = tracker(&state, &queue);
    int32_t senders[NS_RSSI_SENDERS];
    double means[NS_RSSI_SENDERS];
    int32_t n = 0;
    if (t != NULL) {
        ns_rssi_expire(t, queue.buf, tick - window);
        n = ns_rssi_near(t, min_packets, near_dbm, senders, means);
    }
    PyBuffer_Release(&state);
    PyBuffer_Release(&queue);
    if (t == NULL)
        return NULL;
    PyObject *out = PyDict_New();
    for (int32_t k = 0; out != NULL && k < n; k++) {
        PyObject *key = PyLong_FromLong(senders[k]), *value = PyFloat_FromDouble(means[k]);
        if (key == NULL || value == NULL || PyDict_SetItem(out, key, value) < 0)
            Py_CLEAR(out);
        Py_XDECREF(key);
        Py_XDECREF(value);
    }
    return out;
}

static PyMethodDef methods[] = {
    {"init", init, METH_VARARGS, "ns_rssi_init into a caller-owned state"},
    {"take", take, METH_VARARGS, "ns_rssi_expire, then ns_rssi_add for each packet of a tick"},
    {"near", near, METH_VARARGS, "ns_rssi_expire, then ns_rssi_near as a dict"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "agent._rssi", "the RSSI tracker's kernels (rssi.h)", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__rssi(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddIntConstant(m, "STATE_BYTES", (long)sizeof(ns_rssi)) < 0 ||
        PyModule_AddIntConstant(m, "PACKET_BYTES", (long)sizeof(ns_rssi_packet)) < 0 ||
        PyModule_AddIntConstant(m, "SENDERS", NS_RSSI_SENDERS) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
