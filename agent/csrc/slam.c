/* tinySLAM's per-tick kernels: see slam.h. */
#include "slam.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#define FREE 255
#define UNKNOWN 127
#define NO_Y 0xFFFF /* an entry of the `ymin` work map that no ray aims at */
#define PAD 2       /* the scorer's border of unknown cells, as agent.slam_match reads it */
#define PW_BLOCK 128 /* numpy's pairwise summation block */
#define MAX_CELLS 0x1p30 /* a ray ending farther from the map [cells] has no cells */

/* On x86-64 with GNU C the nearest-cell scorer is built twice, for processors with fused
 * multiply-add (where `fma` is one instruction rather than a call into the C library) and
 * for any; the loader picks one. Both round every product-sum once, so they agree bit for
 * bit. Elsewhere (the Cortex-M4 among them) it is built once. */
#if defined(__x86_64__) && defined(__linux__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define FMA_CLONES __attribute__((target_clones("fma", "default")))
#endif
#endif
#ifndef FMA_CLONES
#define FMA_CLONES
#endif

/* ---- the map update ------------------------------------------------------------------- */

/* One ray in cell units: its start, unit direction, the integer-DDA steps and, for a hit
 * ray, the range to the hit [m]. */
typedef struct {
    double sc[2], u[2];
    int64_t s[2], d[2], n;
    double range;
} ray;

/* `floor(v)` as numpy's `astype(int64)` gives it on x86-64: the minimum when out of range. */
static int64_t floor_i64(double v)
{
    const double f = floor(v);
    return (f >= -9223372036854775808.0 && f < 9223372036854775808.0) ? (int64_t)f : INT64_MIN;
}

static void to_map(const double pose[3], double c, double s, const double *p, double out[2])
{
    out[0] = pose[0] + c * p[0] - s * p[1];
    out[1] = pose[1] + s * p[0] + c * p[1];
}

static void ray_of(const ns_frame *f, const double start[2], const double end[2], ray *r)
{
    const double off[2] = {f->cols / 2.0, f->rows / 2.0};
    double ec[2];
    for (int i = 0; i < 2; i++) {
        r->sc[i] = start[i] / f->cell_m + off[i];
        ec[i] = end[i] / f->cell_m + off[i];
        if (!(fabs(r->sc[i]) <= MAX_CELLS && fabs(ec[i]) <= MAX_CELLS)) {
            r->n = -1; /* no cells */
            return;
        }
        r->s[i] = (int64_t)floor(r->sc[i]);
        r->d[i] = (int64_t)floor(ec[i]) - r->s[i];
    }
    const int64_t ax = r->d[0] < 0 ? -r->d[0] : r->d[0];
    const int64_t ay = r->d[1] < 0 ? -r->d[1] : r->d[1];
    r->n = ax > ay ? ax : ay;
    const double vx = ec[0] - r->sc[0], vy = ec[1] - r->sc[1];
    const double h = hypot(vx, vy);
    const double norm = h >= 1e-9 ? h : 1e-9;
    r->u[0] = vx / norm;
    r->u[1] = vy / norm;
}

/* Cell `k` of the ray: its column and row; whether it lies on the map. */
static int ray_cell(const ns_frame *f, const ray *r, int64_t k, int64_t *ix, int64_t *iy)
{
    const double frac = (double)k / (double)(r->n > 1 ? r->n : 1);
    *ix = r->s[0] + (int64_t)rint(frac * (double)r->d[0]);
    *iy = r->s[1] + (int64_t)rint(frac * (double)r->d[1]);
    return *ix >= 0 && *ix < f->cols && *iy >= 0 && *iy < f->rows;
}

/* The distance [m] from the ray's start along it of the projection of cell (ix, iy)'s
 * centre: the hole profile is evaluated where the cell is. */
static double ray_t(const ns_frame *f, const ray *r, int64_t ix, int64_t iy)
{
    return (((double)ix + 0.5 - r->sc[0]) * r->u[0] + ((double)iy + 0.5 - r->sc[1]) * r->u[1]) *
           f->cell_m;
}

/* The hole function's y (0..255) at distance `t` [m] along a ray hitting at `range`. */
static int32_t hole_y(double t, double range, double half)
{
    double front = half < range ? half : range; /* the front slope, compressed when short */
    if (!(front >= 1e-6))
        front = 1e-6;
    const double dt = t - range;
    double prof = dt < 0.0 ? -dt / front : dt / half;
    prof = prof >= 0.0 ? prof : 0.0;
    prof = prof <= 1.0 ? prof : 1.0;
    return (int32_t)rint(prof * FREE);
}

static uint8_t eq1(int32_t n, int32_t y, int32_t alpha)
{
    return (uint8_t)(((255 - alpha) * n + alpha * y) / 255);
}

/* The rays of one pass (the no-return ones or the hit ones), in the map frame. */
typedef struct {
    const ns_rays *rays;
    int is_hit;
    double half; /* half the hole's width [m] */
} pass_rays;

static void pass_ray(const ns_frame *f, const double pose[3], double c, double s,
                     const pass_rays *p, int32_t i, ray *r)
{
    const double *o = p->rays->origins + 2 * (ptrdiff_t)i;
    const double *h = p->rays->ends + 2 * (ptrdiff_t)i;
    double end_b[2], start[2], end[2];
    r->range = 0.0;
    if (p->is_hit) { /* drawn half the hole beyond the hit, for the trough's far half */
        const double v[2] = {h[0] - o[0], h[1] - o[1]};
        r->range = hypot(v[0], v[1]);
        const double safe = r->range >= 1e-6 ? r->range : 1e-6;
        const double q = p->half / safe;
        end_b[0] = h[0] + v[0] * q;
        end_b[1] = h[1] + v[1] * q;
    } else {
        end_b[0] = h[0];
        end_b[1] = h[1];
    }
    to_map(pose, c, s, o, start);
    to_map(pose, c, s, end_b, end);
    ray_of(f, start, end, r);
}

/* One pass of eq. (1) with `alpha`: first the darkest y aimed at each cell into `ymin`,
 * then each aimed cell updated once (and its `ymin` entry cleared). */
static void integrate(uint8_t *cells, const ns_frame *f, const double pose[3],
                      const pass_rays *p, const ns_map_update *params, int32_t alpha,
                      uint16_t *ymin)
{
    const double c = cos(pose[2]), s = sin(pose[2]);
    ray r;
    int64_t ix, iy;
    /* 1. the darkest y per cell (no-return rays skip cells darker than the floor) */
    for (int32_t i = 0; i < p->rays->n; i++) {
        pass_ray(f, pose, c, s, p, i, &r);
        for (int64_t k = 0; k <= r.n; k++) {
            if (!ray_cell(f, &r, k, &ix, &iy))
                continue;
            const int64_t cell = iy * f->cols + ix;
            int32_t y = FREE;
            if (p->is_hit)
                y = hole_y(ray_t(f, &r, ix, iy), r.range, p->half);
            else if (params->free_floor > 0 && cells[cell] < params->free_floor)
                continue;
            if (y < ymin[cell])
                ymin[cell] = (uint16_t)y;
        }
    }
    /* 2. eq. (1) once per cell aimed at */
    for (int32_t i = 0; i < p->rays->n; i++) {
        pass_ray(f, pose, c, s, p, i, &r);
        for (int64_t k = 0; k <= r.n; k++) {
            if (!ray_cell(f, &r, k, &ix, &iy))
                continue;
            const int64_t cell = iy * f->cols + ix;
            if (ymin[cell] == NO_Y)
                continue;
            const int32_t n = cells[cell], y = ymin[cell];
            int32_t a = alpha;
            if (p->is_hit && params->has_contra && n <= params->contra_occupied && y > n)
                a = params->contra_alpha;
            cells[cell] = eq1(n, y, a);
            ymin[cell] = NO_Y;
        }
    }
}

void ns_update_map(uint8_t *cells, const ns_frame *frame, const double pose[3],
                   const ns_rays *hits, const ns_rays *free_rays, const ns_map_update *params,
                   uint16_t *ymin)
{
    const double half = params->hole_width_m / 2.0;
    const pass_rays free_pass = {free_rays, 0, half}, hit_pass = {hits, 1, half};
    if (free_rays->n > 0 && params->alpha / 4 > 0)
        integrate(cells, frame, pose, &free_pass, params, params->alpha / 4, ymin);
    if (hits->n > 0 && params->alpha > 0)
        integrate(cells, frame, pose, &hit_pass, params, params->alpha, ymin);
}

/* ---- the scan window ------------------------------------------------------------------ */

int32_t ns_scan(const ns_window *w, double *origins, double *hits)
{
    const int64_t n = w->count < w->k ? w->count : w->k;
    if (n <= 0)
        return 0;
    const int64_t last = (w->count - 1) % w->k;
    const float *ref_f = w->poses + 3 * last;
    const double ref[3] = {ref_f[0], ref_f[1], ref_f[2]};
    const double c0 = cos(ref[2]), s0 = sin(ref[2]);
    int32_t m = 0;
    for (int64_t j = 0; j < n; j++) { /* newest first */
        const int64_t row = ((last - j) % w->k + w->k) % w->k;
        const float *p = w->poses + 3 * row;
        const double dx = (double)p[0] - ref[0], dy = (double)p[1] - ref[1];
        const double rel_x = c0 * dx + s0 * dy, rel_y = -s0 * dx + c0 * dy;
        const double rel_t = (double)p[2] - ref[2];
        for (int32_t b = 0; b < w->n_beams; b++) {
            const double r = w->ranges[row * w->n_beams + b];
            if (!isfinite(r))
                continue;
            const double ang = rel_t + w->beam_angles[b];
            origins[2 * m] = rel_x;
            origins[2 * m + 1] = rel_y;
            hits[2 * m] = rel_x + cos(ang) * r;
            hits[2 * m + 1] = rel_y + sin(ang) * r;
            m++;
        }
    }
    return m;
}

/* ---- the score of a pose -------------------------------------------------------------- */

/* numpy's pairwise summation (the `sum` of a float64 array) of `a[0..n)`. */
static double pairwise(const double *a, ptrdiff_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (ptrdiff_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= PW_BLOCK) {
        double r[8];
        ptrdiff_t i;
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    ptrdiff_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise(a, n2) + pairwise(a + n2, n - n2);
}

/* The map in the scorer's padded cell coordinates: unknown off the map. */
static int32_t padded_at(const ns_scorer *sc, int32_t row, int32_t col)
{
    const int32_t r = row - PAD, c = col - PAD;
    if (r < 0 || r >= sc->frame.rows || c < 0 || c >= sc->frame.cols)
        return UNKNOWN;
    return sc->cells[(ptrdiff_t)r * sc->frame.cols + c];
}

/* A pose as the rows of the matrix that maps a point [cells] to padded cell coordinates,
 * in float: x = ax[0] px + ax[1] py + ax[2], likewise y; and the largest coordinates. */
typedef struct {
    float ax[3], ay[3];
    float xmax, ymax;
} pose_f;

/* The rare case of `fma_f`: the double sum `s = p + cd` rounded to odd (its exact error
 * from Knuth's TwoSum), which then rounds to the correctly rounded float. */
static float fma_f_odd(double p, double cd, double s)
{
    uint64_t bits;
    memcpy(&bits, &s, sizeof bits);
    const double bb = s - p;
    const double e = (p - (s - bb)) + (cd - bb);
    if (e != 0.0 && (bits & 1u) == 0) { /* even: the odd neighbour on the exact sum's side */
        bits = (e > 0.0) == (s > 0.0) ? bits + 1u : bits - 1u;
        memcpy(&s, &bits, sizeof s);
    }
    return (float)s;
}

/* fmaf(a, b, c) in double arithmetic: the product is exact in double, and the double sum
 * rounds to the correctly rounded float unless it lies on a midpoint between two floats (or
 * among the subnormal floats) while the exact sum does not (then `fma_f_odd`). */
static float fma_f(float a, float b, float c)
{
    const double p = (double)a * (double)b, cd = (double)c;
    const double s = p + cd;
    uint64_t bits;
    memcpy(&bits, &s, sizeof bits);
    if ((bits & 0x1FFFFFFFu) != 0x10000000u &&
        (bits & 0x7FF0000000000000u) >= (uint64_t)(1023 - 125) << 52)
        return (float)s;
    return fma_f_odd(p, cd, s);
}

/* The bilinear reads of points `lo .. lo + n` (n <= PW_BLOCK) at pose `q` into `v`: first
 * the coordinates as the BLAS product computes them (a fused multiply-add for the second
 * term; a plain dot product for a scan of one point), then each clipped to the padded map
 * and read as `a + fx b + fy (c + fx d)` over the four cells around. */
static void bilinear_reads(const ns_scorer *sc, const pose_f *q, ptrdiff_t lo, ptrdiff_t n,
                           double *v)
{
    const int32_t np = sc->n_points, rows = sc->frame.rows, cols = sc->frame.cols;
    const float *xs = sc->points_f + lo, *ys = sc->points_f + np + lo;
    float X[PW_BLOCK], Y[PW_BLOCK];
    if (np == 1) {
        X[0] = (q->ax[0] * xs[0] + q->ax[1] * ys[0]) + q->ax[2];
        Y[0] = (q->ay[0] * xs[0] + q->ay[1] * ys[0]) + q->ay[2];
    } else {
        for (ptrdiff_t i = 0; i < n; i++) {
            X[i] = q->ax[2] + fma_f(q->ax[1], ys[i], q->ax[0] * xs[i]);
            Y[i] = q->ay[2] + fma_f(q->ay[1], ys[i], q->ay[0] * xs[i]);
        }
    }
    for (ptrdiff_t i = 0; i < n; i++) {
        float x = X[i], y = Y[i];
        x = x >= 0.0f ? x : 0.0f;
        x = x <= q->xmax ? x : q->xmax;
        y = y >= 0.0f ? y : 0.0f;
        y = y <= q->ymax ? y : q->ymax;
        const int32_t c0 = (int32_t)x, r0 = (int32_t)y; /* x, y >= 0: the floor */
        const float fx = x - (float)c0, fy = y - (float)r0;
        int32_t g00, g01, g10, g11;
        const int32_t r = r0 - PAD, c = c0 - PAD;
        if (r >= 0 && r + 1 < rows && c >= 0 && c + 1 < cols) {
            const uint8_t *g = sc->cells + (ptrdiff_t)r * cols + c;
            g00 = g[0];
            g01 = g[1];
            g10 = g[cols];
            g11 = g[cols + 1];
        } else {
            g00 = padded_at(sc, r0, c0);
            g01 = padded_at(sc, r0, c0 + 1);
            g10 = padded_at(sc, r0 + 1, c0);
            g11 = padded_at(sc, r0 + 1, c0 + 1);
        }
        const float a = (float)g00, b = (float)(g01 - g00), cc = (float)(g10 - g00);
        const float d = (float)((g11 - g10) - (g01 - g00));
        v[i] = (double)(a + fx * b + fy * (cc + fx * d));
    }
}

/* The pairwise sum (as float64) of the bilinear reads `lo .. lo + n` at pose `q`. */
static double bilinear_sum(const ns_scorer *sc, const pose_f *q, ptrdiff_t lo, ptrdiff_t n)
{
    if (n <= PW_BLOCK) {
        double v[PW_BLOCK];
        bilinear_reads(sc, q, lo, n, v);
        return pairwise(v, n);
    }
    ptrdiff_t n2 = n / 2;
    n2 -= n2 % 8;
    return bilinear_sum(sc, q, lo, n2) + bilinear_sum(sc, q, lo + n2, n - n2);
}

/* The bilinear score's sum at pose `q`; +inf as soon as the reads so far exceed `limit`
 * (checked every 16 reads, for scans of one pairwise block), which the sum of the rest,
 * reads of non-negative levels, cannot bring back below it. */
static double bilinear_total(const ns_scorer *sc, const pose_f *q, double limit)
{
    const ptrdiff_t n = sc->n_points;
    if (!(limit < INFINITY) || n > PW_BLOCK)
        return 0.0 + bilinear_sum(sc, q, 0, n);
    double v[PW_BLOCK], run = 0.0;
    for (ptrdiff_t lo = 0; lo < n; lo += 16) {
        const ptrdiff_t m = n - lo < 16 ? n - lo : 16;
        bilinear_reads(sc, q, lo, m, v + lo);
        for (ptrdiff_t i = lo; i < lo + m; i++)
            run += v[i];
        if (run > limit)
            return INFINITY;
    }
    return 0.0 + pairwise(v, n);
}

static double score_bilinear(const ns_scorer *sc, const double pose[3], double limit)
{
    const double ox = sc->frame.cols / 2.0 + PAD - 0.5, oy = sc->frame.rows / 2.0 + PAD - 0.5;
    const double c = cos(pose[2]), s = sin(pose[2]);
    const pose_f q = {
        {(float)c, (float)-s, (float)(pose[0] / sc->frame.cell_m + ox)},
        {(float)s, (float)c, (float)(pose[1] / sc->frame.cell_m + oy)},
        (float)(sc->frame.cols + 2 * PAD - 2.000001),
        (float)(sc->frame.rows + 2 * PAD - 2.000001),
    };
    return bilinear_total(sc, &q, limit);
}

/* The nearest-cell reads in double, the coordinates again as the BLAS product's. */
FMA_CLONES static double score_nearest(const ns_scorer *sc, const double pose[3], double limit)
{
    const int32_t np = sc->n_points, hp = sc->frame.rows + 2 * PAD, wp = sc->frame.cols + 2 * PAD;
    const double ox = sc->frame.cols / 2.0 + PAD - 0.0, oy = sc->frame.rows / 2.0 + PAD - 0.0;
    const double c = cos(pose[2]), s = sin(pose[2]);
    const double ax[3] = {c, -s, pose[0] / sc->frame.cell_m + ox};
    const double ay[3] = {s, c, pose[1] / sc->frame.cell_m + oy};
    int64_t total = 0;
    for (int32_t i = 0; i < np; i++) {
        const double px = sc->points_d[i], py = sc->points_d[np + i];
        double x, y;
        if (np == 1) {
            x = fma(ax[0], px, ax[1] * py) + ax[2];
            y = fma(ay[0], px, ay[1] * py) + ay[2];
        } else {
            x = ax[2] + fma(ax[1], py, ax[0] * px);
            y = ay[2] + fma(ay[1], py, ay[0] * px);
        }
        x = x >= 0.0 ? x : 0.0;
        x = x <= wp - 1 ? x : wp - 1;
        y = y >= 0.0 ? y : 0.0;
        y = y <= hp - 1 ? y : hp - 1;
        total += padded_at(sc, (int32_t)y, (int32_t)x);
        if ((i & 15) == 15 && (double)total > limit)
            return INFINITY; /* the rest only adds */
    }
    return (double)total;
}

/* The score of `pose`, exact when below `bound` (a score); else some value >= `bound`
 * (+inf when the reads stopped early). Every read is a level of 0 ... 255 (a bilinear read
 * a float32 mix of four, negative by rounding at most a few 1e-5), so a sum of reads that
 * passes `bound` times the count (by the margin those errors and the sums' rounding cannot
 * reach) ends at or above `bound`. */
static double score_below(const ns_scorer *sc, const double pose[3], double bound)
{
    const double n = (double)(sc->n_points > 1 ? sc->n_points : 1);
    double sum;
    if (sc->interp == NS_BILINEAR)
        sum = score_bilinear(sc, pose, bound * n + (1e-3 * n + 1e-6 * fabs(bound * n) + 1e-6));
    else /* integer totals: one more than the bound's */
        sum = score_nearest(sc, pose, bound * n + 0.5);
    return sum / n;
}

static double score_one(const ns_scorer *sc, const double pose[3])
{
    return score_below(sc, pose, INFINITY);
}

void ns_score_poses(const ns_scorer *scorer, const double *poses, int32_t n, double *scores)
{
    for (int32_t i = 0; i < n; i++)
        scores[i] = score_one(scorer, poses + 3 * (ptrdiff_t)i);
}

/* ---- the random walk ------------------------------------------------------------------ */

/* The random walk as numpy runs it: every candidate scored, numpy's argmin of each round (the
 * first least, or the first nan). */
static double walk_every_score(const ns_scorer *scorer, const ns_walk *walk,
                               const double *normals, double pose[3])
{
    double best[3] = {pose[0], pose[1], pose[2]};
    double sig[3] = {walk->sigma_xy_m, walk->sigma_xy_m, walk->sigma_theta_rad};
    double best_s = score_one(scorer, best);
    int32_t stalled = 0;
    for (int32_t r = 0; r < walk->rounds; r++) {
        /* 1. this round's candidates around the best pose; numpy's argmin of their scores
         * (the first least, or the first nan) */
        double kpose[3] = {0.0, 0.0, 0.0}, ks = 0.0;
        for (int32_t j = 0; j < walk->batch; j++) {
            const double *z = normals + ((ptrdiff_t)r * walk->batch + j) * 3;
            const double cand[3] = {best[0] + z[0] * sig[0], best[1] + z[1] * sig[1],
                                    best[2] + z[2] * sig[2]};
            const double sj = score_one(scorer, cand);
            if (j == 0 || (!isnan(ks) && !(sj >= ks))) {
                ks = sj;
                kpose[0] = cand[0];
                kpose[1] = cand[1];
                kpose[2] = cand[2];
            }
        }
        /* 2. accept the round's best, or count a stall and halve the steps after `patience` */
        if (ks < best_s) {
            best[0] = kpose[0];
            best[1] = kpose[1];
            best[2] = kpose[2];
            best_s = ks;
            stalled = 0;
        } else if (++stalled >= walk->patience) {
            for (int i = 0; i < 3; i++)
                sig[i] *= 0.5;
            stalled = 0;
        }
    }
    pose[0] = best[0];
    pose[1] = best[1];
    pose[2] = best[2];
    return best_s;
}

static int all_finite(const double *a, ptrdiff_t n)
{
    for (ptrdiff_t i = 0; i < n; i++)
        if (!isfinite(a[i]))
            return 0;
    return 1;
}

/* With finite draws and steps no score is nan: a round's first least candidate is then
 * accepted exactly when it beats the best so far, so each candidate needs its exact score
 * only while it beats the best of the round so far and the best before the round
 * (`score_below`), and candidates that cannot stop reading early. */
double ns_random_walk(const ns_scorer *scorer, const ns_walk *walk, const double *normals,
                      double pose[3])
{
    const double sig0[3] = {walk->sigma_xy_m, walk->sigma_xy_m, walk->sigma_theta_rad};
    if (!all_finite(pose, 3) || !all_finite(sig0, 3) ||
        !all_finite(normals, (ptrdiff_t)walk->rounds * walk->batch * 3))
        return walk_every_score(scorer, walk, normals, pose);
    double best[3] = {pose[0], pose[1], pose[2]};
    double sig[3] = {sig0[0], sig0[1], sig0[2]};
    double best_s = score_one(scorer, best);
    int32_t stalled = 0;
    for (int32_t r = 0; r < walk->rounds; r++) {
        double kpose[3] = {0.0, 0.0, 0.0}, ks = best_s;
        int found = 0;
        for (int32_t j = 0; j < walk->batch; j++) {
            const double *z = normals + ((ptrdiff_t)r * walk->batch + j) * 3;
            const double cand[3] = {best[0] + z[0] * sig[0], best[1] + z[1] * sig[1],
                                    best[2] + z[2] * sig[2]};
            const double sj = score_below(scorer, cand, ks);
            if (sj < ks) {
                ks = sj;
                found = 1;
                kpose[0] = cand[0];
                kpose[1] = cand[1];
                kpose[2] = cand[2];
            }
        }
        if (found) {
            best[0] = kpose[0];
            best[1] = kpose[1];
            best[2] = kpose[2];
            best_s = ks;
            stalled = 0;
        } else if (++stalled >= walk->patience) {
            for (int i = 0; i < 3; i++)
                sig[i] *= 0.5;
            stalled = 0;
        }
    }
    pose[0] = best[0];
    pose[1] = best[1];
    pose[2] = best[2];
    return best_s;
}

/* ---- the structure tensor ------------------------------------------------------------- */

int32_t ns_structure(const uint8_t *cells, int32_t size, double cell_m, const double *points,
                     int32_t n, double *work, double J[4])
{
    const double half = size / 2.0;
    int32_t m = 0;
    for (int32_t i = 0; i < n; i++) {
        int64_t col = floor_i64(points[2 * i] / cell_m + half);
        int64_t row = floor_i64(points[2 * i + 1] / cell_m + half);
        col = col < 2 ? 2 : (col > size - 3 ? size - 3 : col);
        row = row < 2 ? 2 : (row > size - 3 ? size - 3 : row);
        /* the 3 x 3 cells' central-difference gradients: integers, so their sums are exact */
        double txx = 0.0, txy = 0.0, tyy = 0.0;
        for (int64_t cy = row - 1; cy <= row + 1; cy++) {
            for (int64_t cx = col - 1; cx <= col + 1; cx++) {
                const double gx = (double)cells[cy * size + cx + 1] - cells[cy * size + cx - 1];
                const double gy = (double)cells[(cy + 1) * size + cx] - cells[(cy - 1) * size + cx];
                txx += gx * gx;
                txy += gx * gy;
                tyy += gy * gy;
            }
        }
        const double tr = txx + tyy;
        if (tr > 9.0 * 4.0) { /* on average a gradient of more than 2 levels per cell */
            work[m] = txx / tr;
            work[n + m] = txy / tr;
            work[2 * (ptrdiff_t)n + m] = tyy / tr;
            m++;
        }
    }
    J[0] = 0.0 + pairwise(work, m);
    J[1] = J[2] = 0.0 + pairwise(work + n, m);
    J[3] = 0.0 + pairwise(work + 2 * (ptrdiff_t)n, m);
    return m;
}

/* ---- the 2 x 2 eigen-decomposition ---------------------------------------------------- */

#define LAPACK_EPS 0x1p-53     /* dlamch('E') */
#define LAPACK_SAFMIN 0x1p-1022 /* dlamch('S') */

/* LAPACK's dlaev2: the eigenvalues rt1 (the larger in magnitude), rt2 of [[a, b], [b, c]]
 * and the unit eigenvector (cs1, sn1) of rt1, in its operation order. */
static void dlaev2(double a, double b, double c, double *rt1, double *rt2, double *cs1,
                   double *sn1)
{
    const double sm = a + c, df = a - c, adf = fabs(df), tb = b + b, ab = fabs(tb);
    const double acmx = fabs(a) > fabs(c) ? a : c, acmn = fabs(a) > fabs(c) ? c : a;
    double rt, t;
    if (adf > ab) {
        t = ab / adf;
        rt = adf * sqrt(1.0 + t * t);
    } else if (adf < ab) {
        t = adf / ab;
        rt = ab * sqrt(1.0 + t * t);
    } else {
        rt = ab * sqrt(2.0);
    }
    int sgn1, sgn2;
    if (sm < 0.0) {
        *rt1 = 0.5 * (sm - rt);
        sgn1 = -1;
        *rt2 = (acmx / *rt1) * acmn - (b / *rt1) * b;
    } else if (sm > 0.0) {
        *rt1 = 0.5 * (sm + rt);
        sgn1 = 1;
        *rt2 = (acmx / *rt1) * acmn - (b / *rt1) * b;
    } else {
        *rt1 = 0.5 * rt;
        *rt2 = -0.5 * rt;
        sgn1 = 1;
    }
    double cs;
    if (df >= 0.0) {
        cs = df + rt;
        sgn2 = 1;
    } else {
        cs = df - rt;
        sgn2 = -1;
    }
    if (fabs(cs) > ab) {
        const double ct = -tb / cs;
        *sn1 = 1.0 / sqrt(1.0 + ct * ct);
        *cs1 = ct * *sn1;
    } else if (ab == 0.0) {
        *cs1 = 1.0;
        *sn1 = 0.0;
    } else {
        const double tn = -cs / tb;
        *cs1 = 1.0 / sqrt(1.0 + tn * tn);
        *sn1 = tn * *cs1;
    }
    if (sgn1 == sgn2) {
        const double tn = *cs1;
        *cs1 = -*sn1;
        *sn1 = tn;
    }
}

int ns_eigh2(double a, double b, double c, double w[2], double v[4])
{
    if (!isfinite(a) || !isfinite(b) || !isfinite(c))
        return 0;
    double big = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
    big = big > fabs(c) ? big : fabs(c);
    if (big != 0.0 && (big < 0x1p-400 || big > 0x1p480))
        return 0;
    double d[2] = {a, c}, e = b;
    double z[2][2] = {{1.0, 0.0}, {0.0, 1.0}};
    /* 1. dsteqr's split test, then its deflation test (QL or QR as the diagonal orders) */
    if (e != 0.0 && fabs(e) <= (sqrt(fabs(d[0])) * sqrt(fabs(d[1]))) * LAPACK_EPS)
        e = 0.0;
    if (e != 0.0) {
        const double eps2 = LAPACK_EPS * LAPACK_EPS, tst = fabs(e) * fabs(e);
        const int small = fabs(d[1]) < fabs(d[0])
                              ? tst <= (eps2 * fabs(d[1])) * fabs(d[0]) + LAPACK_SAFMIN
                              : tst <= (eps2 * fabs(d[0])) * fabs(d[1]) + LAPACK_SAFMIN;
        if (!small) { /* 2. the 2 x 2 block: dlaev2, its rotation applied to Z = I (dlasr) */
            double rt1, rt2, cs, sn;
            dlaev2(d[0], e, d[1], &rt1, &rt2, &cs, &sn);
            for (int i = 0; i < 2; i++) {
                const double temp = z[i][1];
                z[i][1] = cs * temp - sn * z[i][0];
                z[i][0] = sn * temp + cs * z[i][0];
            }
            d[0] = rt1;
            d[1] = rt2;
        }
    }
    /* 3. ascending, the vectors with their values */
    const int swap = d[1] < d[0];
    w[0] = d[swap];
    w[1] = d[!swap];
    v[0] = z[0][swap];
    v[1] = z[0][!swap];
    v[2] = z[1][swap];
    v[3] = z[1][!swap];
    return 1;
}
