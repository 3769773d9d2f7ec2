/*
 * The alignment's and the swarm's per-tick kernels, in plain C99 over caller-owned buffers.
 *
 * Written as the Crazyflie's firmware would run them: no allocation, no globals that
 * change, no library beyond <math.h>, <stdint.h>, <stddef.h> and <string.h>; every buffer
 * belongs to the caller, who states its size. The Python binding (agent/csrc/align_module.c,
 * called from agent.points, agent.walls, agent.icp, agent.acceptance, agent.neighbours and
 * agent.placement) only turns numpy arrays and packets into these buffers.
 *
 * The floating-point results are those of the numpy code they replace (tests/reference_align.py),
 * bit for bit: the same operations in the same order, and where numpy's matrix products go
 * through an FMA BLAS (OpenBLAS's Haswell kernels) the same fused multiply-adds (`fma`).
 */
#ifndef NANOSWARM_ALIGN_H
#define NANOSWARM_ALIGN_H

#include <stddef.h>
#include <stdint.h>

/* A square 8-bit map, row-major. */
typedef struct {
    const uint8_t *cells;
    int32_t rows;
    int32_t cols;
} ns_map8;

/* A set of planar points [m]: `n` rows of (x, y). */
typedef struct {
    const double *xy;
    int32_t n;
} ns_points;

/* Wall segments: `n` rows of (ax, ay, bx, by) [m] and their unit normals (nx, ny). */
typedef struct {
    const double *segments;
    const double *normals;
    int32_t n;
} ns_walls;

/*
 * Raster-order greedy cover of the obstacle cells (value < `occupied_below`): keep a cell
 * when no kept cell covers it; a kept cell covers the cells of its disk in the rows at and
 * after its own, `half[dr]` (dr = 0 .. n_half - 1) columns either side in row + dr. Stops
 * after `limit` kept cells. `covered` is rows * cols work bytes, `kept` (at least `limit`)
 * receives the flat indices row * cols + col. Returns how many were kept.
 */
int32_t ns_greedy_cover(ns_map8 map, int32_t occupied_below, const int32_t *half,
                        int32_t n_half, int32_t limit, uint8_t *covered, int32_t *kept);

/*
 * Each point of P (in a square map's frame: centred, `cell_m` cells) moved to the centroid of
 * the 3 x 3 cells around its cell, each weighted by how much darker than unknown (127) it
 * is (`agent.points.refine_subcell`); a point with no dark cell around stays. `out` holds
 * P.n rows.
 */
void ns_refine_subcell(ns_points P, ns_map8 map, double cell_m, double *out);

/*
 * Each cell's Euclidean distance [cells] to the nearest feature cell (nonzero in
 * `features`) where that is at most `radius`, INFINITY farther (`agent.points
 * .distance_within`). `g` is rows * cols work doubles, `d` the rows * cols out.
 */
void ns_distance_within(ns_map8 features, int32_t radius, double *g, double *d);

/* The score field exp(-(d res / sigma)^2 / 2) of `n` distances [cells], in place. */
void ns_likelihood(double *d, size_t n, double res, double sigma);

/*
 * The coarse search's volume (`agent.icp._score_volume`): for rotation a (of `n_rot`), x
 * step b and y step e (of `n_steps` each, the steps -n .. n times `shift` cells), the sum of
 * the field `S` (rows x cols) at the `k` binned points (ci, ri) of rotation a (n_rot x k
 * each, row-major) shifted by (b, e) and clipped to the field, summed in numpy's pairwise
 * order. `work` holds k doubles; `vol` is n_rot x n_steps x n_steps.
 */
typedef struct {
    const int64_t *ci;
    const int64_t *ri;
    int32_t n_rot;
    int32_t k;
} ns_binned;

void ns_score_volume(const double *S, int32_t rows, int32_t cols, ns_binned bins,
                     int32_t shift, int32_t n_steps, double *work, double *vol);

/*
 * One Gauss–Newton step's sums of the robust point-to-line ICP (`agent.icp._Refinement`)
 * for `h` starts `T` (h × 3): P mapped through each, matched within `gate_m` of the walls,
 * Cauchy-weighted with scale² `cauchy2`; start a's 3 × 3 `H` (row-major, h × 9, with
 * 1e-6 × count on its diagonal), its `g` (h × 3) and its match count `count` (h).
 */
void ns_refine_sums(ns_points P, const double *T, int32_t h, ns_walls walls, double gate_m,
                    double cauchy2, double *H, double *g, int32_t *count);

/*
 * The score of P mapped through `T` against the walls (`agent.acceptance.evaluate`): every
 * point's distance to the walls `dist` (P.n), and over the inliers (dist <= inlier_m) the
 * sum of their residual weights `w_sum` (2 × 2, row-major). Returns the inlier count.
 */
int32_t ns_fit_score(ns_points P, const double *T, ns_walls walls, double inlier_m,
                     double *dist, double *w_sum);

/*
 * How many points of P mapped through `T` lie within their `reach` (P.n, [m], with a
 * relative and absolute 1e-9 of slack) of a point of Q (`agent.acceptance
 * .inliers_within_reach`). Q.n >= 1.
 */
int32_t ns_count_near(ns_points P, const double *T, ns_points Q, const double *reach);

/*
 * The wall model of Q (`agent.walls.wall_model`, two neighbours): each point joined to its
 * two nearest within `max_link` times the median nearest-neighbour distance, isolated points
 * as zero-length segments. Q.n >= 2. Work: `near` (Q.n × 3 int32), `dist` (Q.n × 3),
 * `keys` (2 Q.n int64). Out: `segments` (3 Q.n × 4), `normals` (3 Q.n × 2). Returns the
 * number of segments.
 */
int32_t ns_wall_model(ns_points Q, double max_link, int32_t *near, double *dist, int64_t *keys,
                      double *segments, double *normals);

/* What `ns_take_pose` knows of one neighbour: its last pose and the tick it came. */
typedef struct {
    double x, y, theta;
    int64_t tick;
} ns_pose_record;

/* The limits of a pose that follows the last one (`agent.neighbours.restarted`). */
typedef struct {
    int64_t fresh_ticks;
    double jump_m;
    double max_step_m;
} ns_follow_limits;

/*
 * Decode one radio pose packet (`protocol.radio`: 17 bytes, CRC-8 last): whether it is a
 * valid pose, and then its sender, x, y [m] and heading [rad] (as `decode_radio` computes
 * them).
 */
int ns_decode_pose(const uint8_t *packet, size_t n, int32_t *sender, double *x, double *y,
                   double *theta);

/*
 * Whether the pose (x, y) heard at `tick` follows `last`: fresh (0 < ticks <= fresh) and
 * no farther than a UAV flies in those ticks plus the jump allowance.
 */
int ns_pose_follows(const ns_pose_record *last, int64_t tick, double x, double y,
                    ns_follow_limits limits);

/*
 * A neighbour's pose placed through `T` = (x, y, theta, cos theta, sin theta) (this map <-
 * its map; the cosine and sine as numpy's `cos` and `sin` give them), as numpy's
 * `protocol.geometry.apply_poses_each`: out = (R p + t, wrap(theta_p + theta)).
 */
void ns_place_pose(const double *T, const double *pose, double *out);

/*
 * `a` composed with `b` (apply b, then a), as numpy's `protocol.geometry.compose`. Returns
 * the largest |a_i| (NaN when one is NaN), the size of `a` as a step.
 */
double ns_compose(const double *a, const double *b, double *out);

#endif
