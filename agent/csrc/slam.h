/*
 * tinySLAM's per-tick kernels, in plain C99 over caller-owned buffers: the 8-bit map's
 * update along rays, the scan window's beams moved into one body frame, the score of
 * candidate poses and the random-walk search over them, and the structure tensor of a
 * scan's hits with its 2 x 2 eigen-decomposition.
 *
 * Written as the Crazyflie's firmware would run them: no allocation, no globals that
 * change, no library beyond <math.h>, <stdint.h>, <stddef.h> and <string.h>; every buffer
 * belongs to the caller, who states its size. The Python binding (agent/csrc/slam_module.c,
 * agent/slam_map.py, agent/slam_match.py, agent/slam_scan.py, agent/slam_gating.py) only
 * turns numpy arrays into these buffers.
 *
 * The map is `rows x cols` uint8, row-major (`cells[row * cols + col]`), 0 occupied, 255
 * free, 127 unknown, on the centred grid: column `floor(x / cell_m + cols / 2)`, row
 * `floor(y / cell_m + rows / 2)`. Poses are map-frame (x [m], y [m], yaw [rad]); points and
 * rays are `(n, 2)` arrays of (x, y) [m].
 *
 * The arithmetic is numpy's, operation for operation (the Python reference in
 * tests/reference_slam.py gives the same bits): double where it uses float64, float where
 * it uses float32, its pairwise summation where it sums floats, the fused multiply-adds of
 * the BLAS matrix product that turns a pose into the scan's cell coordinates, and LAPACK's
 * steps for the eigen-decomposition.
 */
#ifndef NANOSWARM_SLAM_H
#define NANOSWARM_SLAM_H

#include <stdint.h>

/* The map's shape and cell side [m]. */
typedef struct {
    int32_t rows, cols;
    double cell_m;
} ns_frame;

/* `n` rays from `origins` to `ends`, each `(n, 2)`, in the body frame [m]. */
typedef struct {
    const double *origins;
    const double *ends;
    int32_t n;
} ns_rays;

/* How rays change the map (agent.slam_map.MapUpdate). `alpha` (0..255) is eq. (1)'s
 * confidence for hit rays, no-return rays clear with `alpha / 4`; `hole_width_m` (> 0) the
 * trough around a hit; no-return rays leave cells darker than `free_floor` as they are;
 * with `has_contra`, a hit ray aiming a cell at most `contra_occupied` brighter updates it
 * with `contra_alpha` (0..255). */
typedef struct {
    int32_t alpha;
    double hole_width_m;
    int32_t free_floor;
    int32_t has_contra, contra_alpha, contra_occupied;
} ns_map_update;

/*
 * Integrate one tick's rays into `cells` at `pose` (x, y, yaw): tinySLAM's eq. (1)
 * `n <- ((255 - a) n + a y) / 255` along integer-DDA (Bresenham) rays, the no-return rays
 * `free` (may have n = 0) first, aimed at 255, then the hit rays `hits`, drawn half the hole
 * beyond the hit with the hole function's `y`. A cell several rays of one pass cross is
 * updated once, with the darkest `y`. A ray with an end more than 2^30 cells away (or not
 * finite) has no cells.
 *
 * `ymin` is a work map of `rows * cols` uint16, every entry 0xFFFF on entry; it is so again
 * on return.
 */
void ns_update_map(uint8_t *cells, const ns_frame *frame, const double pose[3],
                   const ns_rays *hits, const ns_rays *free_rays, const ns_map_update *params,
                   uint16_t *ymin);

/* The scan window: the last `k` ticks of `n_beams` ranges [m] (nan = no return) and the
 * odometry poses, float as stored, in a ring of `k` rows, `count` ticks pushed so far. */
typedef struct {
    const float *ranges; /* (k, n_beams) */
    const float *poses;  /* (k, 3) */
    const double *beam_angles; /* (n_beams,) body-frame directions [rad] */
    int32_t k, n_beams;
    int64_t count;
} ns_window;

/*
 * The accumulated scan: every stored beam with a return, newest tick first and by beam,
 * moved into the body frame of the latest tick by the odometry, as `(n, 2)` sensor origins
 * and hit points [m]; each buffer holds `k * n_beams` points. Returns n.
 */
int32_t ns_scan(const ns_window *window, double *origins, double *hits);

/* How the map is read between cells. */
typedef enum { NS_NEAREST = 0, NS_BILINEAR = 1 } ns_interp;

/*
 * tinySLAM's score of a pose for one scan on one map: the mean map value at the scan's
 * `n_points` hit points moved by the pose (lower is better), off-map points reading 127.
 * The points are given divided by the cell side, as `(2, n_points)` rows (all x, then all
 * y): `points_f` in float for bilinear reads (the reads and the coordinates are float),
 * `points_d` in double for nearest-cell reads; the other pointer may be NULL.
 */
typedef struct {
    const uint8_t *cells;
    ns_frame frame;
    ns_interp interp;
    int32_t n_points;
    const float *points_f;
    const double *points_d;
} ns_scorer;

/* The scores of `n` poses `(n, 3)` into `scores`. */
void ns_score_poses(const ns_scorer *scorer, const double *poses, int32_t n, double *scores);

/* The random walk: `rounds` rounds of `batch` candidates around the best pose so far, the
 * steps halving after `patience` rounds without improvement. */
typedef struct {
    double sigma_xy_m, sigma_theta_rad;
    int32_t rounds, batch, patience;
} ns_walk;

/*
 * tinySLAM's Monte Carlo random walk from `pose` (in: the start, out: the best pose, its yaw
 * not wrapped). `normals` holds the walk's standard normal draws, `(rounds, batch, 3)`: a
 * round's candidates are `best + normals * sigmas`. The start pose is scored first. Returns
 * the best score.
 */
double ns_random_walk(const ns_scorer *scorer, const ns_walk *walk, const double *normals,
                      double pose[3]);

/*
 * The structure tensor `J` (row-major 2 x 2) of `n` map-frame hit points [m] on a square
 * `size x size` map: the sum over the hits whose 3 x 3 cells' gradients are strong enough
 * of those gradients' outer products, each hit's normalised to trace 1. `work` holds 3 n
 * doubles. Returns the number of hits summed (J is meaningful from 3).
 */
int32_t ns_structure(const uint8_t *cells, int32_t size, double cell_m, const double *points,
                     int32_t n, double *work, double J[4]);

/*
 * The eigen-decomposition of the symmetric 2 x 2 matrix [[a, b], [b, c]] as LAPACK's dsyevd
 * computes it (numpy's `eigh`): dsteqr's deflation tests, then one dlaev2 rotation.
 * `w` the eigenvalues ascending, `v` the eigenvectors as columns, row-major. Returns 0
 * (w and v untouched) when an entry is not finite or the largest is outside
 * [2^-400, 2^480] while not 0: there LAPACK rescales the matrix first.
 */
int ns_eigh2(double a, double b, double c, double w[2], double v[4]);

#endif
