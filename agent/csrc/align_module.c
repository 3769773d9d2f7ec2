/*
 * The binding of the alignment's and the swarm's kernels (align.h) for Python.
 *
 * The array functions take the buffers the calling Python modules allocated and checked,
 * and check their sizes again, so that a wrong call raises instead of writing
 * past a buffer. Two functions walk Python containers for the per-tick loops of one agent's
 * radio: `take_poses` (every packet of a tick, `agent.neighbours.Listener.receive`) and
 * `place_others` (every neighbour, `agent.placement.Placement.others`); the arithmetic of
 * both is the kernels'.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <string.h>

#include "align.h"

static int check_size(const Py_buffer *b, Py_ssize_t want, const char *name)
{
    if (b->len != want) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, want);
        return 0;
    }
    return 1;
}

static int check_at_least(const Py_buffer *b, Py_ssize_t want, const char *name)
{
    if (b->len < want) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected at least %zd", name, b->len,
                     want);
        return 0;
    }
    return 1;
}

static int check_rows(const Py_buffer *b, Py_ssize_t row_bytes, const char *name,
                      int32_t *rows)
{
    if (b->len % row_bytes || b->len / row_bytes > INT32_MAX) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, not rows of %zd", name, b->len,
                     row_bytes);
        return 0;
    }
    *rows = (int32_t)(b->len / row_bytes);
    return 1;
}

static void release(Py_buffer *b, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&b[i]);
}

/* -- arrays ------------------------------------------------------------------------------ */

static PyObject *greedy_cover(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[4]; /* grid, half, covered, kept */
    int rows, cols, occupied_below, limit;
    if (!PyArg_ParseTuple(args, "y*iiiy*iw*w*", &b[0], &rows, &cols, &occupied_below, &b[1],
                          &limit, &b[2], &b[3]))
        return NULL;
    const Py_ssize_t n = (Py_ssize_t)rows * cols;
    int32_t n_half = 0;
    int ok = rows >= 0 && cols >= 0 && limit >= 0 && check_size(&b[0], n, "grid") &&
             check_rows(&b[1], 4, "half", &n_half) && check_size(&b[2], n, "covered") &&
             check_at_least(&b[3], (Py_ssize_t)limit * 4, "kept");
    int32_t count = 0;
    if (ok) {
        const ns_map8 map = {b[0].buf, rows, cols};
        count = ns_greedy_cover(map, occupied_below, b[1].buf, n_half, limit, b[2].buf,
                                b[3].buf);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "greedy_cover: bad shape");
    }
    release(b, 4);
    return ok ? PyLong_FromLong(count) : NULL;
}

static PyObject *distance_within(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* features, g, d */
    int rows, cols, radius;
    if (!PyArg_ParseTuple(args, "y*iiiw*w*", &b[0], &rows, &cols, &radius, &b[1], &b[2]))
        return NULL;
    const Py_ssize_t n = (Py_ssize_t)rows * cols;
    int ok = rows >= 0 && cols >= 0 && radius >= 0 && check_size(&b[0], n, "features") &&
             check_size(&b[1], n * 8, "g") && check_size(&b[2], n * 8, "d");
    if (ok) {
        const ns_map8 features = {b[0].buf, rows, cols};
        ns_distance_within(features, radius, b[1].buf, b[2].buf);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "distance_within: bad shape or radius");
    }
    release(b, 3);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *likelihood(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer d;
    double res, sigma;
    if (!PyArg_ParseTuple(args, "w*dd", &d, &res, &sigma))
        return NULL;
    int ok = d.len % 8 == 0;
    if (ok)
        ns_likelihood(d.buf, (size_t)d.len / 8, res, sigma);
    else
        PyErr_SetString(PyExc_ValueError, "likelihood: not float64 values");
    PyBuffer_Release(&d);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *score_volume(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[5]; /* S, ci, ri, work, vol */
    int rows, cols, n_rot, k, shift, n_steps;
    if (!PyArg_ParseTuple(args, "y*iiy*y*iiiiw*w*", &b[0], &rows, &cols, &b[1], &b[2], &n_rot,
                          &k, &shift, &n_steps, &b[3], &b[4]))
        return NULL;
    const Py_ssize_t bins = (Py_ssize_t)n_rot * k * 8;
    int ok = rows > 0 && cols > 0 && n_rot >= 0 && k >= 0 && n_steps > 0 && n_steps % 2 &&
             check_size(&b[0], (Py_ssize_t)rows * cols * 8, "S") && check_size(&b[1], bins, "ci") &&
             check_size(&b[2], bins, "ri") && check_size(&b[3], (Py_ssize_t)k * 8, "work") &&
             check_size(&b[4], (Py_ssize_t)n_rot * n_steps * n_steps * 8, "vol");
    if (ok) {
        const ns_binned binned = {b[1].buf, b[2].buf, n_rot, k};
        ns_score_volume(b[0].buf, rows, cols, binned, shift, n_steps, b[3].buf, b[4].buf);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "score_volume: bad shape");
    }
    release(b, 5);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *refine_subcell(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* P, grid, out */
    int size;
    double cell_m;
    if (!PyArg_ParseTuple(args, "y*y*idw*", &b[0], &b[1], &size, &cell_m, &b[2]))
        return NULL;
    int32_t n = 0;
    int ok = size > 0 && check_rows(&b[0], 16, "P", &n) &&
             check_size(&b[1], (Py_ssize_t)size * size, "grid") &&
             check_size(&b[2], b[0].len, "out");
    if (ok) {
        const ns_points P = {b[0].buf, n};
        const ns_map8 map = {b[1].buf, size, size};
        ns_refine_subcell(P, map, cell_m, b[2].buf);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "refine_subcell: bad size");
    }
    release(b, 3);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

/* the walls' buffers: segments (M x 4) and normals (M x 2) */
static int walls_of(Py_buffer *segments, Py_buffer *normals, ns_walls *walls)
{
    int32_t m = 0, m2 = 0;
    if (!check_rows(segments, 32, "segments", &m) || !check_rows(normals, 16, "normals", &m2))
        return 0;
    if (m != m2 || m < 1) {
        PyErr_SetString(PyExc_ValueError, "segments and normals: not the same rows, or none");
        return 0;
    }
    walls->segments = segments->buf;
    walls->normals = normals->buf;
    walls->n = m;
    return 1;
}

static PyObject *refine_sums(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[7]; /* P, T, segments, normals, H, g, count */
    double gate_m, cauchy2;
    if (!PyArg_ParseTuple(args, "y*y*y*y*ddw*w*w*", &b[0], &b[1], &b[2], &b[3], &gate_m,
                          &cauchy2, &b[4], &b[5], &b[6]))
        return NULL;
    int32_t n = 0, h = 0;
    ns_walls walls;
    int ok = check_rows(&b[0], 16, "P", &n) && check_rows(&b[1], 24, "T", &h) &&
             walls_of(&b[2], &b[3], &walls) && check_size(&b[4], (Py_ssize_t)h * 72, "H") &&
             check_size(&b[5], (Py_ssize_t)h * 24, "g") &&
             check_size(&b[6], (Py_ssize_t)h * 4, "count");
    if (ok) {
        const ns_points P = {b[0].buf, n};
        ns_refine_sums(P, b[1].buf, h, walls, gate_m, cauchy2, b[4].buf, b[5].buf, b[6].buf);
    }
    release(b, 7);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *compose(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* a, b, out */
    if (!PyArg_ParseTuple(args, "y*y*w*", &b[0], &b[1], &b[2]))
        return NULL;
    int ok = check_size(&b[0], 24, "a") && check_size(&b[1], 24, "b") &&
             check_size(&b[2], 24, "out");
    double big = 0.0;
    if (ok)
        big = ns_compose(b[0].buf, b[1].buf, b[2].buf);
    release(b, 3);
    return ok ? PyFloat_FromDouble(big) : NULL;
}

static PyObject *fit_score(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[6]; /* P, T, segments, normals, dist, w_sum */
    double inlier_m;
    if (!PyArg_ParseTuple(args, "y*y*y*y*dw*w*", &b[0], &b[1], &b[2], &b[3], &inlier_m, &b[4],
                          &b[5]))
        return NULL;
    int32_t n = 0;
    ns_walls walls;
    int ok = check_rows(&b[0], 16, "P", &n) && check_size(&b[1], 24, "T") &&
             walls_of(&b[2], &b[3], &walls) && check_size(&b[4], (Py_ssize_t)n * 8, "dist") &&
             check_size(&b[5], 32, "w_sum");
    int32_t count = 0;
    if (ok) {
        const ns_points P = {b[0].buf, n};
        count = ns_fit_score(P, b[1].buf, walls, inlier_m, b[4].buf, b[5].buf);
    }
    release(b, 6);
    return ok ? PyLong_FromLong(count) : NULL;
}

static PyObject *count_near(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[4]; /* P, T, Q, reach */
    if (!PyArg_ParseTuple(args, "y*y*y*y*", &b[0], &b[1], &b[2], &b[3]))
        return NULL;
    int32_t n = 0, m = 0;
    int ok = check_rows(&b[0], 16, "P", &n) && check_size(&b[1], 24, "T") &&
             check_rows(&b[2], 16, "Q", &m) && check_size(&b[3], (Py_ssize_t)n * 8, "reach");
    if (ok && m < 1) {
        PyErr_SetString(PyExc_ValueError, "count_near: Q is empty");
        ok = 0;
    }
    int32_t count = 0;
    if (ok) {
        const ns_points P = {b[0].buf, n}, Q = {b[2].buf, m};
        count = ns_count_near(P, b[1].buf, Q, b[3].buf);
    }
    release(b, 4);
    return ok ? PyLong_FromLong(count) : NULL;
}

static PyObject *wall_model(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[6]; /* Q, near, dist, keys, segments, normals */
    double max_link;
    if (!PyArg_ParseTuple(args, "y*dw*w*w*w*w*", &b[0], &max_link, &b[1], &b[2], &b[3], &b[4],
                          &b[5]))
        return NULL;
    int32_t n = 0;
    int ok = check_rows(&b[0], 16, "Q", &n) && check_size(&b[1], (Py_ssize_t)n * 12, "near") &&
             check_size(&b[2], (Py_ssize_t)n * 24, "dist") &&
             check_size(&b[3], (Py_ssize_t)n * 16, "keys") &&
             check_size(&b[4], (Py_ssize_t)n * 96, "segments") &&
             check_size(&b[5], (Py_ssize_t)n * 48, "normals");
    if (ok && n < 2) {
        PyErr_SetString(PyExc_ValueError, "wall_model: fewer than 2 points");
        ok = 0;
    }
    int32_t m = 0;
    if (ok) {
        const ns_points Q = {b[0].buf, n};
        m = ns_wall_model(Q, max_link, b[1].buf, b[2].buf, b[3].buf, b[4].buf, b[5].buf);
    }
    release(b, 6);
    return ok ? PyLong_FromLong(m) : NULL;
}

/* -- the radio's per-tick loops ---------------------------------------------------------- */

static PyObject *str_pose, *str_pose_tick, *math_hypot;

/* A pose (x, y, theta) `t` as doubles: 1, or 0 for None (no pose), -1 on an error. */
static int pose_of(PyObject *t, double out[3])
{
    if (t == Py_None)
        return 0;
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 3) {
        PyErr_SetString(PyExc_TypeError, "a pose must be a tuple (x, y, theta)");
        return -1;
    }
    for (int i = 0; i < 3; i++) {
        out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(t, i));
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 1;
}

static PyObject *float_tuple(const double v[3])
{
    PyObject *t = PyTuple_New(3);
    if (t == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < 3; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

/* Whether the pose (x, y) at `tick` follows neighbour record `nb`'s last one (1), not (0), or
 * -1 on an error. */
static int follows(PyObject *nb, long long tick, double x, double y, ns_follow_limits limits)
{
    PyObject *last = PyObject_GetAttr(nb, str_pose);
    if (last == NULL)
        return -1;
    double p[3];
    const int has = pose_of(last, p);
    Py_DECREF(last);
    if (has <= 0)
        return has; /* no pose yet (None), or not a pose */
    PyObject *pt = PyObject_GetAttr(nb, str_pose_tick);
    if (pt == NULL)
        return -1;
    const long long last_tick = PyLong_AsLongLong(pt);
    Py_DECREF(pt);
    if (last_tick == -1 && PyErr_Occurred())
        return -1;
    const ns_pose_record rec = {p[0], p[1], p[2], last_tick};
    const int f = ns_pose_follows(&rec, tick, x, y, limits);
    if (f >= 0)
        return f;
    /* at the bound within rounding: Python's own hypot decides, as the reference does */
    PyObject *h = PyObject_CallFunction(math_hypot, "dd", x - p[0], y - p[1]);
    if (h == NULL)
        return -1;
    const double step = PyFloat_AsDouble(h);
    Py_DECREF(h);
    return step <= limits.jump_m + limits.max_step_m * (double)(tick - last_tick);
}

static PyObject *take_poses(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *packets, *neighbours, *take_packet, *take_pose;
    int me;
    long long tick, fresh;
    double jump_m, max_step_m;
    if (!PyArg_ParseTuple(args, "O!O!iLLddOO", &PyTuple_Type, &packets, &PyDict_Type,
                          &neighbours, &me, &tick, &fresh, &jump_m, &max_step_m, &take_packet,
                          &take_pose))
        return NULL;
    const ns_follow_limits limits = {fresh, jump_m, max_step_m};
    PyObject *tick_obj = PyLong_FromLongLong(tick);
    if (tick_obj == NULL)
        return NULL;
    const Py_ssize_t n = PyTuple_GET_SIZE(packets);
    int failed = 0;
    for (Py_ssize_t i = 0; i < n && !failed; i++) {
        PyObject *data = PyTuple_GET_ITEM(packets, i);
        int32_t j = 0;
        double p[3];
        if (!PyBytes_CheckExact(data) ||
            !ns_decode_pose((const uint8_t *)PyBytes_AS_STRING(data),
                            (size_t)PyBytes_GET_SIZE(data), &j, &p[0], &p[1], &p[2])) {
            /* not a valid pose: the other kinds, and what is malformed */
            PyObject *r = PyObject_CallFunctionObjArgs(take_packet, data, tick_obj, NULL);
            failed = r == NULL;
            Py_XDECREF(r);
            continue;
        }
        if (j == me)
            continue;
        PyObject *key = PyLong_FromLong(j);
        if (key == NULL) {
            failed = 1;
            break;
        }
        PyObject *nb = PyDict_GetItemWithError(neighbours, key);
        Py_XINCREF(nb); /* held while its attributes are read and set */
        int f = 0;
        if (nb != NULL)
            f = follows(nb, tick, p[0], p[1], limits);
        else if (PyErr_Occurred())
            f = -1;
        PyObject *pose = f >= 0 ? float_tuple(p) : NULL;
        if (pose == NULL) {
            failed = 1;
        } else if (f == 1) {
            /* the usual case: a fresh pose that moved no farther than a UAV can fly */
            failed = PyObject_SetAttr(nb, str_pose, pose) < 0 ||
                     PyObject_SetAttr(nb, str_pose_tick, tick_obj) < 0;
        } else {
            PyObject *r = PyObject_CallFunctionObjArgs(take_pose, key, pose, tick_obj, NULL);
            failed = r == NULL;
            Py_XDECREF(r);
        }
        Py_XDECREF(pose);
        Py_XDECREF(nb);
        Py_DECREF(key);
    }
    Py_DECREF(tick_obj);
    if (failed)
        return NULL;
    Py_RETURN_NONE;
}

/* A transform given as the 24 bytes of 3 float64 values (numpy's `tobytes`), as
 * `ns_place_pose` takes it (x, y, theta, cos theta, sin theta); 0 with an error set when it
 * is not one. */
static int transform_of(PyObject *T, double out[5])
{
    if (!PyBytes_Check(T) || PyBytes_GET_SIZE(T) != 24) {
        PyErr_SetString(PyExc_TypeError, "a transform must be the 24 bytes of 3 float64");
        return 0;
    }
    memcpy(out, PyBytes_AS_STRING(T), 24);
    out[3] = cos(out[2]);
    out[4] = sin(out[2]);
    return 1;
}

static PyObject *place_others(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *neighbours, *transforms;
    long long tick, fresh;
    if (!PyArg_ParseTuple(args, "O!O!LL", &PyDict_Type, &neighbours, &PyDict_Type, &transforms,
                          &tick, &fresh))
        return NULL;
    PyObject *out = PyDict_New();
    if (out == NULL)
        return NULL;
    Py_ssize_t pos = 0;
    PyObject *j, *nb;
    while (PyDict_Next(neighbours, &pos, &j, &nb)) {
        PyObject *pose_obj = PyObject_GetAttr(nb, str_pose);
        if (pose_obj == NULL)
            goto fail;
        double pose[3];
        const int has_pose = pose_of(pose_obj, pose);
        Py_DECREF(pose_obj);
        if (has_pose < 0)
            goto fail;
        if (!has_pose)
            continue;
        PyObject *pt = PyObject_GetAttr(nb, str_pose_tick);
        if (pt == NULL)
            goto fail;
        const long long pose_tick = PyLong_AsLongLong(pt);
        Py_DECREF(pt);
        if (pose_tick == -1 && PyErr_Occurred())
            goto fail;
        if (tick - pose_tick > fresh)
            continue;
        PyObject *T = PyDict_GetItemWithError(transforms, j);
        if (T == NULL) {
            if (PyErr_Occurred())
                goto fail;
            continue;
        }
        double t[5], placed[3];
        if (!transform_of(T, t))
            goto fail;
        ns_place_pose(t, pose, placed);
        PyObject *v = float_tuple(placed);
        if (v == NULL || PyDict_SetItem(out, j, v) < 0) {
            Py_XDECREF(v);
            goto fail;
        }
        Py_DECREF(v);
    }
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}

static PyMethodDef methods[] = {
    {"greedy_cover", greedy_cover, METH_VARARGS, "ns_greedy_cover over caller-owned buffers"},
    {"refine_subcell", refine_subcell, METH_VARARGS,
     "ns_refine_subcell over caller-owned buffers"},
    {"distance_within", distance_within, METH_VARARGS,
     "ns_distance_within over caller-owned buffers"},
    {"likelihood", likelihood, METH_VARARGS, "ns_likelihood over a caller-owned buffer"},
    {"score_volume", score_volume, METH_VARARGS, "ns_score_volume over caller-owned buffers"},
    {"refine_sums", refine_sums, METH_VARARGS, "ns_refine_sums over caller-owned buffers"},
    {"compose", compose, METH_VARARGS, "ns_compose over caller-owned buffers"},
    {"fit_score", fit_score, METH_VARARGS, "ns_fit_score over caller-owned buffers"},
    {"count_near", count_near, METH_VARARGS, "ns_count_near over caller-owned buffers"},
    {"wall_model", wall_model, METH_VARARGS, "ns_wall_model over caller-owned buffers"},
    {"take_poses", take_poses, METH_VARARGS, "one tick's packets into the neighbour records"},
    {"place_others", place_others, METH_VARARGS, "the neighbours' fresh poses, placed"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "agent._align", "the alignment's and the swarm's kernels (align.h)",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__align(void)
{
    str_pose = PyUnicode_InternFromString("pose");
    str_pose_tick = PyUnicode_InternFromString("pose_tick");
    PyObject *math = PyImport_ImportModule("math");
    if (str_pose == NULL || str_pose_tick == NULL || math == NULL)
        return NULL;
    math_hypot = PyObject_GetAttrString(math, "hypot");
    Py_DECREF(math);
    if (math_hypot == NULL)
        return NULL;
    return PyModule_Create(&module);
}
