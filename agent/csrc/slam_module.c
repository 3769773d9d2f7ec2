/*
 * The binding of the SLAM kernels (slam.h) for Python: each function takes the buffers the
 * Python side (agent/slam_map.py, agent/slam_match.py, agent/slam_gating.py) allocated and
 * checked, and calls the kernel. Sizes and ranges are checked here too, so that a wrong
 * call raises instead of reading or writing past a buffer.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "slam.h"

static int check_size(const Py_buffer *b, Py_ssize_t want, const char *name)
{
    if (b->len != want) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, want);
        return 0;
    }
    return 1;
}

static int check(int ok, const char *what)
{
    if (!ok && !PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, what);
    return ok;
}

static void release(Py_buffer *b, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&b[i]);
}

static PyObject *update_map(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[6]; /* grid, hit origins, hit ends, free origins, free ends, ymin */
    ns_frame frame;
    double pose[3];
    int n_hits, n_free;
    ns_map_update p;
    if (!PyArg_ParseTuple(args, "w*iid(ddd)y*y*iy*y*iidiiiiw*", &b[0], &frame.rows, &frame.cols,
                          &frame.cell_m, &pose[0], &pose[1], &pose[2], &b[1], &b[2], &n_hits,
                          &b[3], &b[4], &n_free, &p.alpha, &p.hole_width_m, &p.free_floor,
                          &p.has_contra, &p.contra_alpha, &p.contra_occupied, &b[5]))
        return NULL;
    const Py_ssize_t cells = (Py_ssize_t)frame.rows * frame.cols;
    int ok = check(frame.rows > 0 && frame.cols > 0 && frame.cell_m > 0.0 && n_hits >= 0 &&
                       n_free >= 0 && p.alpha >= 0 && p.alpha <= 255 &&
                       p.hole_width_m > 0.0 && p.contra_alpha >= 0 && p.contra_alpha <= 255,
                   "update_map: bad shape, count or parameter") &&
             check_size(&b[0], cells, "grid") && check_size(&b[1], 16 * (Py_ssize_t)n_hits, "hit origins") &&
             check_size(&b[2], 16 * (Py_ssize_t)n_hits, "hit ends") &&
             check_size(&b[3], 16 * (Py_ssize_t)n_free, "free origins") &&
             check_size(&b[4], 16 * (Py_ssize_t)n_free, "free ends") &&
             check_size(&b[5], 2 * cells, "ymin");
    if (ok) {
        const ns_rays hits = {b[1].buf, b[2].buf, n_hits}, free_rays = {b[3].buf, b[4].buf, n_free};
        ns_update_map(b[0].buf, &frame, pose, &hits, &free_rays, &p, b[5].buf);
    }
    release(b, 6);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

/* The scorer of the arguments `grid, rows, cols, cell_m, interp, points, n_points` (its
 * buffers in `b[0]`, `b[1]`); 0 with an exception set when they do not fit. */
static int scorer_of(Py_buffer *b, int rows, int cols, double cell_m, int interp, int n_points,
                     ns_scorer *s)
{
    int ok = check(rows > 0 && cols > 0 && cell_m > 0.0 && n_points >= 0 &&
                       (interp == NS_NEAREST || interp == NS_BILINEAR),
                   "bad shape, interp or count") &&
             check_size(&b[0], (Py_ssize_t)rows * cols, "grid") &&
             check_size(&b[1], (interp == NS_BILINEAR ? 8 : 16) * (Py_ssize_t)n_points, "points");
    if (!ok)
        return 0;
    s->cells = b[0].buf;
    s->frame.rows = rows;
    s->frame.cols = cols;
    s->frame.cell_m = cell_m;
    s->interp = (ns_interp)interp;
    s->n_points = n_points;
    s->points_f = interp == NS_BILINEAR ? b[1].buf : NULL;
    s->points_d = interp == NS_BILINEAR ? NULL : b[1].buf;
    return 1;
}

static PyObject *score(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[4]; /* grid, points, poses, scores */
    int rows, cols, interp, n_points, n_poses;
    double cell_m;
    if (!PyArg_ParseTuple(args, "y*iidiy*iy*iw*", &b[0], &rows, &cols, &cell_m, &interp, &b[1],
                          &n_points, &b[2], &n_poses, &b[3]))
        return NULL;
    ns_scorer s;
    int ok = scorer_of(b, rows, cols, cell_m, interp, n_points, &s) &&
             check(n_poses >= 0, "score: negative count") &&
             check_size(&b[2], 24 * (Py_ssize_t)n_poses, "poses") &&
             check_size(&b[3], 8 * (Py_ssize_t)n_poses, "scores");
    if (ok)
        ns_score_poses(&s, b[2].buf, n_poses, b[3].buf);
    release(b, 4);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *random_walk(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* grid, points, normals */
    int rows, cols, interp, n_points;
    double cell_m, pose[3];
    ns_walk w;
    if (!PyArg_ParseTuple(args, "y*iidiy*i(ddd)y*iiddi", &b[0], &rows, &cols, &cell_m, &interp,
                          &b[1], &n_points, &pose[0], &pose[1], &pose[2], &b[2], &w.rounds,
                          &w.batch, &w.sigma_xy_m, &w.sigma_theta_rad, &w.patience))
        return NULL;
    ns_scorer s;
    int ok = scorer_of(b, rows, cols, cell_m, interp, n_points, &s) &&
             check(w.rounds >= 0 && w.batch >= 1, "random_walk: bad rounds or batch") &&
             check_size(&b[2], 24 * (Py_ssize_t)w.rounds * w.batch, "normals");
    double best = 0.0;
    if (ok)
        best = ns_random_walk(&s, &w, b[2].buf, pose);
    release(b, 3);
    if (!ok)
        return NULL;
    return Py_BuildValue("(ddd)d", pose[0], pose[1], pose[2], best);
}

static PyObject *structure(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* grid, points, work */
    int size, n;
    double cell_m, J[4];
    if (!PyArg_ParseTuple(args, "y*idy*iw*", &b[0], &size, &cell_m, &b[1], &n, &b[2]))
        return NULL;
    int ok = check(size >= 5 && cell_m > 0.0 && n >= 0, "structure: bad size or count") &&
             check_size(&b[0], (Py_ssize_t)size * size, "grid") &&
             check_size(&b[1], 16 * (Py_ssize_t)n, "points") &&
             check_size(&b[2], 24 * (Py_ssize_t)n, "work");
    int32_t m = 0;
    if (ok)
        m = ns_structure(b[0].buf, size, cell_m, b[1].buf, n, b[2].buf, J);
    release(b, 3);
    if (!ok)
        return NULL;
    return Py_BuildValue("i(ddd)", (int)m, J[0], J[1], J[3]);
}

static PyObject *scan(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[5]; /* ranges, poses, beam angles, origins, hits */
    ns_window w;
    long long count;
    if (!PyArg_ParseTuple(args, "y*y*y*iiLw*w*", &b[0], &b[1], &b[2], &w.k, &w.n_beams, &count,
                          &b[3], &b[4]))
        return NULL;
    w.count = count;
    const Py_ssize_t cells = (Py_ssize_t)w.k * w.n_beams;
    int ok = check(w.k > 0 && w.n_beams >= 0 && count >= 0, "scan: bad window") &&
             check_size(&b[0], 4 * cells, "ranges") &&
             check_size(&b[1], 12 * (Py_ssize_t)w.k, "poses") &&
             check_size(&b[2], 8 * (Py_ssize_t)w.n_beams, "beam angles") &&
             check_size(&b[3], 16 * cells, "origins") && check_size(&b[4], 16 * cells, "hits");
    int32_t n = 0;
    if (ok) {
        w.ranges = b[0].buf;
        w.poses = b[1].buf;
        w.beam_angles = b[2].buf;
        n = ns_scan(&w, b[3].buf, b[4].buf);
    }
    release(b, 5);
    if (!ok)
        return NULL;
    return PyLong_FromLong(n);
}

static PyObject *eigh2(PyObject *self, PyObject *args)
{
    (void)self;
    double a, b, c, w[2], v[4];
    if (!PyArg_ParseTuple(args, "ddd", &a, &b, &c))
        return NULL;
    if (!ns_eigh2(a, b, c, w, v))
        Py_RETURN_NONE;
    return Py_BuildValue("(dd)(dddd)", w[0], w[1], v[0], v[1], v[2], v[3]);
}

static PyMethodDef methods[] = {
    {"update_map", update_map, METH_VARARGS, "ns_update_map over caller-owned buffers"},
    {"score", score, METH_VARARGS, "ns_score_poses over caller-owned buffers"},
    {"random_walk", random_walk, METH_VARARGS, "ns_random_walk over caller-owned buffers"},
    {"structure", structure, METH_VARARGS, "ns_structure over caller-owned buffers"},
    {"scan", scan, METH_VARARGS, "ns_scan over caller-owned buffers"},
    {"eigh2", eigh2, METH_VARARGS, "ns_eigh2 of a symmetric 2 x 2 matrix"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "agent._slam", "tinySLAM's per-tick kernels (slam.h)", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__slam(void) { return PyModule_Create(&module); }
