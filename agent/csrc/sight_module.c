/*
 * The binding of the sight kernels (sight.h) for Python: each function takes the buffers the
 * Python side (agent/coverage.py, agent/path.py, agent/traversable.py, agent/avoidance.py)
 * allocated, checks their sizes, so that a wrong call raises instead of writing past a
 * buffer, and calls the kernel.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "sight.h"

static int check_size(const Py_buffer *b, Py_ssize_t want, const char *name)
{
    if (b->len != want) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, want);
        return 0;
    }
    return 1;
}

static int check_frame(int size, double cell_m)
{
    if (size <= 0 || !(cell_m > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "the map needs a positive size and cell side");
        return 0;
    }
    return 1;
}

/* The four buffers of an ns_cells, each of one capacity (keep bytes, the others int32). */
static int cells_of(Py_buffer b[4], ns_cells *cells)
{
    const Py_ssize_t cap = b[3].len;
    if (cap > INT32_MAX || !check_size(&b[0], cap * 4, "rows") ||
        !check_size(&b[1], cap * 4, "cols") || !check_size(&b[2], cap * 4, "owner"))
        return 0;
    cells->rows = b[0].buf;
    cells->cols = b[1].buf;
    cells->owner = b[2].buf;
    cells->keep = b[3].buf;
    cells->cap = (int32_t)cap;
    return 1;
}

static void release(Py_buffer *b, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&b[i]);
}

static PyObject *footprint_cells(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[5]; /* centres, rows, cols, owner, keep */
    int k, size;
    double cell_m, half_w, half_l, half_diag;
    if (!PyArg_ParseTuple(args, "y*iiddddw*w*w*w*", &b[0], &k, &size, &cell_m, &half_w,
                          &half_l, &half_diag, &b[1], &b[2], &b[3], &b[4]))
        return NULL;
    ns_cells cells;
    int32_t n = -1;
    if (k >= 0 && check_frame(size, cell_m) && check_size(&b[0], (Py_ssize_t)k * 32, "centres") &&
        cells_of(&b[1], &cells)) {
        const ns_frame f = {size, cell_m};
        const ns_camera cam = {half_w, half_l, half_diag};
        const ns_poses poses = {b[0].buf, NULL, k};
        n = ns_footprint_cells(&f, &cam, &poses, &cells);
        if (n < 0)
            PyErr_SetString(PyExc_ValueError, "footprint_cells: the cell buffers are too small");
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "footprint_cells: bad count");
    }
    release(b, 5);
    return n < 0 ? NULL : PyLong_FromLong(n);
}

static PyObject *visible_each(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[7]; /* grid, origins, rows, cols, owner, keep, far */
    int size, threshold, k, n;
    double cell_m;
    if (!PyArg_ParseTuple(args, "y*idiy*iw*w*w*w*iw*", &b[0], &size, &cell_m, &threshold, &b[1],
                          &k, &b[2], &b[3], &b[4], &b[5], &n, &b[6]))
        return NULL;
    ns_cells cells;
    int ok = k >= 0 && check_frame(size, cell_m) &&
             check_size(&b[0], (Py_ssize_t)size * size, "grid") &&
             check_size(&b[1], (Py_ssize_t)k * 16, "origins") && cells_of(&b[2], &cells) &&
             check_size(&b[6], (Py_ssize_t)k * 8, "far");
    if (ok && (n < 0 || n > cells.cap)) {
        PyErr_SetString(PyExc_ValueError, "visible_each: more cells than the buffers hold");
        ok = 0;
    }
    if (ok) {
        const int32_t *owner = cells.owner;
        for (int32_t i = 0; i < n && ok; i++)
            ok = owner[i] >= 0 && owner[i] < k && cells.rows[i] >= 0 && cells.rows[i] < size &&
                 cells.cols[i] >= 0 && cells.cols[i] < size;
        if (!ok)
            PyErr_SetString(PyExc_ValueError, "visible_each: a cell off the map or its origins");
    }
    if (ok) {
        const ns_frame f = {size, cell_m};
        const ns_occlusion occ = {b[0].buf, threshold};
        const ns_poses poses = {NULL, b[1].buf, k};
        if (ns_visible_each(&occ, &f, &poses, &cells, n, b[6].buf) < 0) {
            PyErr_SetString(PyExc_ValueError,
                            "visible_each: an origin is not finite or too far to sample");
            ok = 0;
        }
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "visible_each: bad count");
    }
    release(b, 7);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *stamp(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[8]; /* m, centres, origins, rows, cols, owner, keep, far */
    Py_buffer grid = {0};
    PyObject *grid_obj;
    int value, size, k, threshold;
    double cell_m, half_w, half_l, half_diag;
    if (!PyArg_ParseTuple(args, "w*iiddddy*y*iOiw*w*w*w*w*", &b[0], &value, &size, &cell_m,
                          &half_w, &half_l, &half_diag, &b[1], &b[2], &k, &grid_obj, &threshold,
                          &b[3], &b[4], &b[5], &b[6], &b[7]))
        return NULL;
    const int has_grid = grid_obj != Py_None;
    if (has_grid && PyObject_GetBuffer(grid_obj, &grid, PyBUF_SIMPLE) < 0) {
        release(b, 8);
        return NULL;
    }
    const Py_ssize_t cells = (Py_ssize_t)size * size;
    ns_cells work;
    int32_t stamped = -1;
    int ok = k >= 0 && value >= 0 && value <= 255 && check_frame(size, cell_m) &&
             check_size(&b[0], cells, "m") && check_size(&b[1], (Py_ssize_t)k * 32, "centres") &&
             check_size(&b[2], (Py_ssize_t)k * 16, "origins") && cells_of(&b[3], &work) &&
             check_size(&b[7], (Py_ssize_t)k * 8, "far") &&
             (!has_grid || check_size(&grid, cells, "grid"));
    if (ok) {
        const ns_frame f = {size, cell_m};
        const ns_camera cam = {half_w, half_l, half_diag};
        const ns_poses poses = {b[1].buf, b[2].buf, k};
        const ns_occlusion occ = {has_grid ? grid.buf : NULL, threshold};
        stamped = ns_stamp(b[0].buf, (uint8_t)value, &f, &cam, &poses, has_grid ? &occ : NULL,
                           &work, b[7].buf);
        if (stamped < 0)
            PyErr_SetString(PyExc_ValueError,
                            "stamp: the cell buffers are too small, or an origin is not "
                            "finite or too far to sample");
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "stamp: bad count or value");
    }
    release(b, 8);
    if (has_grid)
        PyBuffer_Release(&grid);
    return stamped < 0 ? NULL : PyLong_FromLong(stamped);
}

static PyObject *visible_from(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* mask, points, clear */
    int size, n;
    double cell_m, x0, y0;
    if (!PyArg_ParseTuple(args, "y*idddy*iw*", &b[0], &size, &cell_m, &x0, &y0, &b[1], &n,
                          &b[2]))
        return NULL;
    int ok = n >= 0 && check_frame(size, cell_m) &&
             check_size(&b[0], (Py_ssize_t)size * size, "mask") &&
             check_size(&b[1], (Py_ssize_t)n * 16, "points") && check_size(&b[2], n, "clear");
    if (ok) {
        const ns_frame f = {size, cell_m};
        if (ns_visible_from(b[0].buf, &f, x0, y0, b[1].buf, n, b[2].buf) < 0) {
            PyErr_SetString(PyExc_ValueError, "visible_from: a segment is not finite or too long");
            ok = 0;
        }
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "visible_from: bad count");
    }
    release(b, 3);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *within(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[4]; /* mask, half, wide, out */
    int rows, cols, reach;
    if (!PyArg_ParseTuple(args, "y*iiy*iw*w*", &b[0], &rows, &cols, &b[1], &reach, &b[2], &b[3]))
        return NULL;
    const Py_ssize_t n = (Py_ssize_t)rows * cols;
    int ok = rows >= 0 && cols >= 0 && reach >= 0 && check_size(&b[0], n, "mask") &&
             check_size(&b[1], (Py_ssize_t)(2 * reach + 1) * 4, "half") &&
             check_size(&b[2], n, "wide") && check_size(&b[3], n, "out");
    if (ok)
        ns_within(b[0].buf, rows, cols, b[1].buf, reach, b[2].buf, b[3].buf);
    else if (!PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "within: bad shape or reach");
    release(b, 4);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *box_count(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3]; /* mask, table, out */
    int rows, cols, radius;
    if (!PyArg_ParseTuple(args, "y*iiiw*w*", &b[0], &rows, &cols, &radius, &b[1], &b[2]))
        return NULL;
    const Py_ssize_t n = (Py_ssize_t)rows * cols;
    int ok = rows >= 0 && cols >= 0 && radius >= 0 && check_size(&b[0], n, "mask") &&
             check_size(&b[1], (Py_ssize_t)(rows + 1) * (cols + 1) * 4, "table") &&
             check_size(&b[2], n * 4, "out");
    if (ok)
        ns_box_count(b[0].buf, rows, cols, radius, b[1].buf, b[2].buf);
    else if (!PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "box_count: bad shape or radius");
    release(b, 3);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *plan_snapshot(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[3], walls = {0}; /* grid, bumps, plan; walls (None: no wall memory) */
    PyObject *walls_obj;
    int n, remember, release_below, occupied;
    if (!PyArg_ParseTuple(args, "y*y*iOiiiw*", &b[0], &b[1], &n, &walls_obj, &remember,
                          &release_below, &occupied, &b[2]))
        return NULL;
    const int has_walls = walls_obj != Py_None;
    if (has_walls && PyObject_GetBuffer(walls_obj, &walls, PyBUF_WRITABLE) < 0) {
        release(b, 3);
        return NULL;
    }
    int ok = n >= 0 && occupied >= 0 && occupied <= 255 && check_size(&b[0], n, "grid") &&
             check_size(&b[1], n, "bumps") && check_size(&b[2], n, "plan") &&
             (!has_walls || check_size(&walls, n, "walls"));
    if (ok) {
        const ns_wall_memory mem = {has_walls ? walls.buf : NULL, remember, release_below};
        ns_plan_snapshot(b[0].buf, b[1].buf, n, &mem, (uint8_t)occupied, b[2].buf);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "plan_snapshot: bad size or threshold");
    }
    release(b, 3);
    if (has_walls)
        PyBuffer_Release(&walls);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *wall_ends(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[4]; /* occ, rows, cols, ahead */
    int rows, cols, radius;
    if (!PyArg_ParseTuple(args, "y*iiiw*w*w*", &b[0], &rows, &cols, &radius, &b[1], &b[2],
                          &b[3]))
        return NULL;
    const Py_ssize_t cap = b[1].len / 4;
    ns_ends ends = {b[1].buf, b[2].buf, b[3].buf, (int32_t)cap, 0};
    int ok = rows >= 0 && cols >= 0 && radius >= 0 && radius < 1024 && cap <= INT32_MAX &&
             check_size(&b[0], (Py_ssize_t)rows * cols, "occ") &&
             check_size(&b[1], cap * 4, "rows") && check_size(&b[2], cap * 4, "cols") &&
             check_size(&b[3], cap * 16, "ahead");
    if (ok && ns_wall_ends(b[0].buf, rows, cols, radius, &ends) < 0) {
        PyErr_SetString(PyExc_ValueError, "wall_ends: the end buffers are too small");
        ok = 0;
    } else if (!ok && !PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "wall_ends: bad shape or radius");
    }
    release(b, 4);
    return ok ? PyLong_FromLong(ends.n) : NULL;
}

static PyObject *extend_wall_ends(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer b[5]; /* grid, rows, cols, ahead, out */
    int rows, cols, n, free_threshold, max_cells;
    if (!PyArg_ParseTuple(args, "y*iiy*y*y*iiiw*", &b[0], &rows, &cols, &b[1], &b[2], &b[3], &n,
                          &free_threshold, &max_cells, &b[4]))
        return NULL;
    const Py_ssize_t cells = (Py_ssize_t)rows * cols;
    int ok = rows >= 0 && cols >= 0 && n >= 0 && check_size(&b[0], cells, "grid") &&
             check_size(&b[1], (Py_ssize_t)n * 4, "rows") &&
             check_size(&b[2], (Py_ssize_t)n * 4, "cols") &&
             check_size(&b[3], (Py_ssize_t)n * 16, "ahead") && check_size(&b[4], cells, "out");
    if (ok) {
        const ns_ends ends = {b[1].buf, b[2].buf, b[3].buf, n, n};
        ns_extend_wall_ends(b[0].buf, rows, cols, &ends, free_threshold, max_cells, b[4].buf);
    } else if (!PyErr_Occurred()) {
        PyErr_SetString(PyExc_ValueError, "extend_wall_ends: bad shape or count");
    }
    release(b, 5);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *nearest_occupied(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer grid;
    int size, threshold;
    int32_t window[4];
    double cell_m, x, y;
    if (!PyArg_ParseTuple(args, "y*iddd(iiii)i", &grid, &size, &cell_m, &x, &y, &window[0],
                          &window[1], &window[2], &window[3], &threshold))
        return NULL;
    int ok = check_frame(size, cell_m) && check_size(&grid, (Py_ssize_t)size * size, "grid");
    if (ok && !(window[0] >= 0 && window[1] <= size && window[2] >= 0 && window[3] <= size)) {
        PyErr_SetString(PyExc_ValueError, "nearest_occupied: the window leaves the map");
        ok = 0;
    }
    double out[3];
    int32_t found = 0;
    if (ok) {
        const ns_frame f = {size, cell_m};
        found = ns_nearest_occupied(grid.buf, &f, x, y, window, threshold, out);
    }
    PyBuffer_Release(&grid);
    if (!ok)
        return NULL;
    if (!found)
        Py_RETURN_NONE;
    return Py_BuildValue("(ddd)", out[0], out[1], out[2]);
}

static PyMethodDef methods[] = {
    {"footprint_cells", footprint_cells, METH_VARARGS, "ns_footprint_cells"},
    {"visible_each", visible_each, METH_VARARGS, "ns_visible_each"},
    {"stamp", stamp, METH_VARARGS, "ns_stamp"},
    {"visible_from", visible_from, METH_VARARGS, "ns_visible_from"},
    {"within", within, METH_VARARGS, "ns_within"},
    {"box_count", box_count, METH_VARARGS, "ns_box_count"},
    {"plan_snapshot", plan_snapshot, METH_VARARGS, "ns_plan_snapshot"},
    {"wall_ends", wall_ends, METH_VARARGS, "ns_wall_ends"},
    {"extend_wall_ends", extend_wall_ends, METH_VARARGS, "ns_extend_wall_ends"},
    {"nearest_occupied", nearest_occupied, METH_VARARGS, "ns_nearest_occupied"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "agent._sight", "the exploration's per-tick geometry (sight.h)", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__sight(void) { return PyModule_Create(&module); }
