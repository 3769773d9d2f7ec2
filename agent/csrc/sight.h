/*
 * The exploration's per-tick geometry on the 8-bit maps, in plain C99 over caller-owned
 * buffers: camera footprints, their occlusion rays and the stamping of the coverage map;
 * lines of sight through a mask; the dilation of a mask by a disk; the ends of mapped walls;
 * the nearest occupied cell; the map snapshot the planners plan on.
 *
 * Written as the Crazyflie's firmware would run them: no allocation, no globals that
 * change, no library beyond <math.h>, <stddef.h>, <stdint.h> and <string.h>; every buffer
 * belongs to the caller, who states its size. The Python binding (agent/csrc/sight_module.c)
 * only turns numpy arrays into these buffers.
 *
 * Maps are square, `size` x `size` cells of `cell_m` metres, row-major, centred on the map
 * frame's origin: the cell of (x, y) is row floor(y / cell_m + size / 2), column
 * floor(x / cell_m + size / 2), and its centre is ((col - size / 2 + 0.5) * cell_m, ...)
 * (protocol.geometry.MapFrame); the masks of the dilation and of the wall ends may be
 * rectangular. The arithmetic is that of the numpy reference, operation for operation, so
 * the results are the same bit for bit.
 */
#ifndef NANOSWARM_SIGHT_H
#define NANOSWARM_SIGHT_H

#include <stdint.h>

/* A square map's geometry. */
typedef struct {
    int32_t size;  /* cells a side */
    double cell_m; /* cell side [m] */
} ns_frame;

/* The camera footprint: a rectangle of half extents `half_w` along the heading and
 * `half_l` across it (each with the inclusion tolerance added), `half_diag` half its
 * diagonal [m]. */
typedef struct {
    double half_w;
    double half_l;
    double half_diag;
} ns_camera;

/* Poses: `k` rows of `centres` (footprint centre x, y [m], cos and sin of the heading; may
 * be NULL where only origins are read) and of `origins` (the UAV's x, y [m]). */
typedef struct {
    const double *centres;
    const double *origins;
    int32_t k;
} ns_poses;

/* The map the occlusion rays are traced through: a cell of value <= `occupied_threshold`
 * blocks. */
typedef struct {
    const uint8_t *grid;
    int32_t occupied_threshold;
} ns_occlusion;

/* Cells (row, col), the index of the pose each belongs to, and whether it is kept; `cap`
 * entries each. */
typedef struct {
    int32_t *rows;
    int32_t *cols;
    int32_t *owner;
    uint8_t *keep;
    int32_t cap;
} ns_cells;

/*
 * The cells whose centre lies in the footprint of each pose (`poses->centres`): per pose (in
 * order, a pose with a non-finite number has none) the cells of its bounding box clipped
 * to the map, row by row. Returns the number written to `out`, or -1 when `out->cap` is too
 * small.
 */
int32_t ns_footprint_cells(const ns_frame *f, const ns_camera *cam, const ns_poses *poses,
                           const ns_cells *out);

/*
 * Which of the first `n` of `cells` (owner an index into `poses->origins`) are in line of
 * sight from their origin: the ray to the cell centre is sampled at
 * n_o = max(ceil(far_o / (cell_m / 4)), 1) points j / n_o (j = 0 ... n_o - 1), far_o the
 * origin's farthest cell; a sample blocks when it lies on the map in a cell of `occ`'s grid
 * that blocks, other than the target cell and the origin's cell. An origin whose cells'
 * bounding box (with the origin, one cell of margin) holds no blocking cell sees all of
 * them without a ray. Writes `cells->keep` (1: visible); `far` is poses->k doubles of work.
 * Returns 0, or -1 when an origin with cells is not finite or too far to sample.
 */
int32_t ns_visible_each(const ns_occlusion *occ, const ns_frame *f, const ns_poses *poses,
                        const ns_cells *cells, int32_t n, double *far);

/*
 * Stamp `value` into the coverage map `m` on the footprints of `poses`; with `occ` (may be
 * NULL) only the cells ns_visible_each keeps. `work` holds the cells (cap as for
 * ns_footprint_cells), `far` poses->k doubles. Returns the cells stamped, or -1 (buffer too
 * small, or an origin not finite).
 */
int32_t ns_stamp(uint8_t *m, uint8_t value, const ns_frame *f, const ns_camera *cam,
                 const ns_poses *poses, const ns_occlusion *occ, const ns_cells *work,
                 double *far);

/*
 * Line of sight from (x0, y0) to each of `n` points (`points`, n x 2 [m]) through `mask`
 * (nonzero: passable): every segment is sampled at the same m = max(ceil(far / (cell_m / 4)),
 * 1) + 1 points j / (m - 1), far the longest segment; it is clear when every sample lies on
 * the map in a passable cell, or in the start's or the end's cell. `clear` out, n bytes.
 * Returns 0, or -1 when a distance is not finite or too long to sample.
 */
int32_t ns_visible_from(const uint8_t *mask, const ns_frame *f, double x0, double y0,
                        const double *points, int32_t n, uint8_t *clear);

/*
 * The dilation of a rows x cols mask (bytes 0 or 1) by a disk: out[r][c] = 1 when some mask
 * cell (r + dr, c + dc) has |dc| <= half[dr + reach] (half < 0: no cell of that row offset;
 * dr = -reach ... reach), else 0. `wide` is rows * cols bytes of work (the mask dilated along
 * its rows); `out` rows * cols bytes.
 */
void ns_within(const uint8_t *mask, int32_t rows, int32_t cols, const int32_t *half,
               int32_t reach, uint8_t *wide, uint8_t *out);

/*
 * For every cell of a rows x cols mask (bytes 0 or 1), how many mask cells lie in the
 * (2 radius + 1)^2 square around it, off the grid none: one summed-area table in `table`
 * ((rows + 1) x (cols + 1) int32 of work), four lookups a cell into `out` (rows x cols
 * int32).
 */
void ns_box_count(const uint8_t *mask, int32_t rows, int32_t cols, int32_t radius,
                  int32_t *table, int32_t *out);

/* Wall ends: cells (row, col) and per end the unit (drow, dcol) `ahead` (2 doubles each)
 * pointing away from the wall's body; `cap` entries each, `n` of them set. */
typedef struct {
    int32_t *rows;
    int32_t *cols;
    double *ahead;
    int32_t cap;
    int32_t n;
} ns_ends;

/*
 * The ends of the walls of a rows x cols mask of occupied cells (nonzero): in row-major
 * order, each mask cell whose mask cells within `radius` cells (offsets dr^2 + dc^2 <=
 * radius^2, off the grid none) number at least 3 and have their centroid more than a cell
 * away; `ahead` runs from that centroid through the end. Sets `out->n` and returns 0, or
 * returns -1 when `out->cap` is too small.
 */
int32_t ns_wall_ends(const uint8_t *occ, int32_t rows, int32_t cols, int32_t radius,
                     ns_ends *out);

/*
 * Marks in `out` (rows x cols bytes, not cleared) the cells continuing each of `ends`
 * straight ahead: cell k = 1 ... max_cells at (rint(row + k * ahead_r), rint(col + k *
 * ahead_c)), stopping at the grid's edge or at the first cell of `grid` (rows x cols) not
 * below `free_threshold`.
 */
void ns_extend_wall_ends(const uint8_t *grid, int32_t rows, int32_t cols, const ns_ends *ends,
                         int32_t free_threshold, int32_t max_cells, uint8_t *out);

/*
 * The nearest cell of value <= `occupied_threshold` to (x, y) [m] (straight distance to its
 * centre, the first in row-major order of equally near ones) among the cells
 * rows r0 ... r1 - 1 and columns c0 ... c1 - 1 (on the map). Writes the offset to its centre
 * and its distance to `out` (dx, dy, d [m]) and returns 1, or returns 0 when there is none.
 */
int32_t ns_nearest_occupied(const uint8_t *grid, const ns_frame *f, double x, double y,
                            const int32_t window[4], int32_t occupied_threshold, double out[3]);

/* The walls an explorer remembers: `walls` (a map's cells, 0 where the SLAM map once held a
 * cell at or below `memory_threshold`, else 255; NULL: none remembered), and `release`: a
 * remembered wall is planned around while the map holds it below this (0: never). */
typedef struct {
    uint8_t *walls;
    int32_t memory_threshold;
    int32_t release;
} ns_wall_memory;

/*
 * The map snapshot the planners plan on, for each of the `n` cells of `grid` (the SLAM map):
 * 0 where `bumps` (bytes 0 or 1) marks the cell, else the map's value; with `mem->walls`
 * the cell is first remembered as a wall when the map holds it at or below
 * `mem->memory_threshold`, and a remembered wall the map holds below `mem->release` is at
 * most `occupied` in the snapshot. Writes `plan` (n bytes) and updates `mem->walls`.
 */
void ns_plan_snapshot(const uint8_t *grid, const uint8_t *bumps, int32_t n,
                      const ns_wall_memory *mem, uint8_t occupied, uint8_t *plan);

#endif
