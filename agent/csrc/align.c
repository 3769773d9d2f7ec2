/* The alignment's and the swarm's per-tick kernels: see align.h. */
#include "align.h"

#include <math.h>
#include <string.h>

#define PI 3.141592653589793

/* numpy's pairwise sum of n doubles (its float64 reductions along a contiguous axis) */
static double pairwise_sum(const double *a, int32_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (int32_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        int32_t i;
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        for (i = 8; i < n - n % 8; i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    int32_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* -- the map's points -------------------------------------------------------------------- */

int32_t ns_greedy_cover(ns_map8 map, int32_t occupied_below, const int32_t *half,
                        int32_t n_half, int32_t limit, uint8_t *covered, int32_t *kept)
{
    const int32_t rows = map.rows, cols = map.cols;
    const int32_t n = rows * cols;
    int32_t n_kept = 0;
    if (limit < 1)
        return 0;
    memset(covered, 0, (size_t)n);
    for (int32_t idx = 0; idx < n; idx++) {
        if (map.cells[idx] >= occupied_below || covered[idx])
            continue;
        kept[n_kept++] = idx;
        if (n_kept >= limit)
            break;
        /* the disk's rows r, r + 1, ...: the rows before r are behind the walk */
        const int32_t r = idx / cols, c = idx % cols;
        const int32_t last = n_half < rows - r ? n_half : rows - r;
        for (int32_t dr = 0; dr < last; dr++) {
            const int32_t lo = c - half[dr] > 0 ? c - half[dr] : 0;
            const int32_t hi = c + half[dr] + 1 < cols ? c + half[dr] + 1 : cols;
            memset(covered + (size_t)(r + dr) * cols + lo, 1, (size_t)(hi - lo));
        }
    }
    return n_kept;
}

void ns_distance_within(ns_map8 features, int32_t radius, double *g, double *d)
{
    const int32_t rows = features.rows, cols = features.cols;
    const int32_t rc = radius < cols - 1 ? radius : cols - 1;
    const int32_t rr = radius < rows - 1 ? radius : rows - 1;
    /* 1. along rows: the squared distance to the nearest feature within rc columns */
    for (int32_t r = 0; r < rows; r++) {
        const uint8_t *f = features.cells + (size_t)r * cols;
        double *gr = g + (size_t)r * cols;
        int32_t last = -1; /* the last feature column seen, left to right */
        for (int32_t c = 0; c < cols; c++) {
            if (f[c])
                last = c;
            const int32_t dc = c - last;
            gr[c] = last >= 0 && dc <= rc ? (double)dc * dc : INFINITY;
        }
        last = -1;
        for (int32_t c = cols - 1; c >= 0; c--) {
            if (f[c])
                last = c;
            const int32_t dc = last - c;
            if (last >= 0 && dc <= rc && (double)dc * dc < gr[c])
                gr[c] = (double)dc * dc;
        }
    }
    /* 2. down columns: the best of the rows within rr, plus their squared offset; a row
     * without a finite distance changes nothing (the minima are exact: any order) */
    memcpy(d, g, (size_t)rows * cols * sizeof(double));
    for (int32_t q = 0; q < rows; q++) {
        const double *restrict gq = g + (size_t)q * cols;
        int finite = 0;
        for (int32_t c = 0; c < cols && !finite; c++)
            finite = gq[c] < INFINITY;
        if (!finite)
            continue;
        const int32_t lo = q - rr > 0 ? q - rr : 0, hi = q + rr < rows - 1 ? q + rr : rows - 1;
        for (int32_t r = lo; r <= hi; r++) {
            if (r == q)
                continue;
            const double off = (double)(r - q) * (r - q);
            double *restrict dr = d + (size_t)r * cols;
            for (int32_t c = 0; c < cols; c++) {
                const double v = gq[c] + off;
                dr[c] = v < dr[c] ? v : dr[c];
            }
        }
    }
    for (size_t i = 0; i < (size_t)rows * cols; i++) {
        d[i] = sqrt(d[i]);
        if (d[i] > radius + 1e-9)
            d[i] = INFINITY;
    }
}

void ns_likelihood(double *d, size_t n, double res, double sigma)
{
    for (size_t i = 0; i < n; i++) {
        const double t = d[i] * res / sigma;
        d[i] = exp(-0.5 * (t * t));
    }
}

static int64_t clip(int64_t v, int64_t hi)
{
    return v < 0 ? 0 : v > hi ? hi : v;
}

void ns_score_volume(const double *S, int32_t rows, int32_t cols, ns_binned bins,
                     int32_t shift, int32_t n_steps, double *work, double *vol)
{
    const int32_t n = (n_steps - 1) / 2;
    for (int32_t a = 0; a < bins.n_rot; a++) {
        const int64_t *ci = bins.ci + (size_t)a * bins.k, *ri = bins.ri + (size_t)a * bins.k;
        for (int32_t b = 0; b < n_steps; b++) {
            const int64_t dx = (int64_t)shift * (b - n);
            for (int32_t e = 0; e < n_steps; e++) {
                const int64_t dy = (int64_t)shift * (e - n);
                for (int32_t i = 0; i < bins.k; i++)
                    work[i] = S[clip(ri[i] + dy, rows - 1) * cols + clip(ci[i] + dx, cols - 1)];
                vol[((size_t)a * n_steps + b) * n_steps + e] = pairwise_sum(work, bins.k);
            }
        }
    }
}

void ns_refine_subcell(ns_points P, ns_map8 map, double cell_m, double *out)
{
    const int32_t size = map.rows;
    const double half = size / 2.0;
    for (int32_t i = 0; i < P.n; i++) {
        const double px = P.xy[2 * i], py = P.xy[2 * i + 1];
        const int64_t r = (int64_t)floor(py / cell_m + half);
        const int64_t c = (int64_t)floor(px / cell_m + half);
        double w[9], wx[9], wy[9];
        for (int dr = 0; dr < 3; dr++) {
            const int64_t rr = r + dr - 1 < 0 ? 0 : r + dr - 1 > size - 1 ? size - 1 : r + dr - 1;
            for (int dc = 0; dc < 3; dc++) {
                const int64_t cc =
                    c + dc - 1 < 0 ? 0 : c + dc - 1 > size - 1 ? size - 1 : c + dc - 1;
                /* darkness beyond unknown's (127) counts */
                const double dark = (255.0 - (double)map.cells[rr * map.cols + cc]) - 128.0;
                const int k = 3 * dr + dc;
                w[k] = dark >= 0.0 ? dark : 0.0;
                wx[k] = w[k] * (((double)cc - half + 0.5) * cell_m);
                wy[k] = w[k] * (((double)rr - half + 0.5) * cell_m);
            }
        }
        const double total = pairwise_sum(w, 9);
        if (total > 0.0) {
            out[2 * i] = pairwise_sum(wx, 9) / total;
            out[2 * i + 1] = pairwise_sum(wy, 9) / total;
        } else {
            out[2 * i] = px;
            out[2 * i + 1] = py;
        }
    }
}

/* -- SE(2) as numpy rounds it ------------------------------------------------------------ */

/*
 * numpy's `p @ R.T` of n > 1 points goes through BLAS dgemm, which accumulates the two
 * products of each entry as fma(p1, b1, p0 * b0); one point, (1 x 2) @ (2 x 2), goes
 * through dgemv, which accumulates them as fma(p0, b0, p1 * b1).
 */
static void rotate(double c, double s, int gemv, double p0, double p1, double *x, double *y)
{
    if (gemv) {
        *x = fma(p0, c, p1 * -s);
        *y = fma(p0, s, p1 * c);
    } else {
        *x = fma(p1, -s, p0 * c);
        *y = fma(p1, c, p0 * s);
    }
}

/* numpy's `np.pi - np.mod(np.pi - a, 2 pi)` (`protocol.geometry.wrap_angle`) */
static double wrap_angle(double a)
{
    const double b = 2.0 * PI;
    double mod = fmod(PI - a, b);
    if (mod != 0.0) {
        if ((mod < 0.0) != (b < 0.0))
            mod += b;
    } else {
        mod = 0.0;
    }
    return PI - mod;
}

void ns_place_pose(const double *T, const double *pose, double *out)
{
    /* (1 x 2) @ (2 x 2): dgemv's order */
    out[0] = fma(pose[0], T[3], pose[1] * -T[4]) + T[0];
    out[1] = fma(pose[0], T[4], pose[1] * T[3]) + T[1];
    out[2] = wrap_angle(pose[2] + T[2]);
}

double ns_compose(const double *a, const double *b, double *out)
{
    const double c = cos(a[2]), s = sin(a[2]);
    /* R(a) @ b[:2]: (2 x 2) @ (2,), dgemv's order */
    out[0] = fma(c, b[0], -s * b[1]) + a[0];
    out[1] = fma(s, b[0], c * b[1]) + a[1];
    out[2] = wrap_angle(a[2] + b[2]);
    double big = 0.0;
    for (int i = 0; i < 3; i++) {
        const double v = fabs(a[i]);
        if (v != v)
            return v;
        big = v > big ? v : big;
    }
    return big;
}

/* -- the walls --------------------------------------------------------------------------- */

typedef struct {
    double cx, cy; /* the closest point */
    double d2;     /* its squared distance */
    int32_t k;     /* its segment */
    int inside;    /* within the segment, not at a vertex */
} closest_t;

/* The closest point of the walls to (x, y), with the arithmetic of the numpy reference's
 * `closest` (tests/reference_align.py): the first segment of least squared distance. */
static closest_t closest_of(double x, double y, ns_walls walls)
{
    closest_t best = {0.0, 0.0, INFINITY, 0, 0};
    double best_u = 0.0;
    const double *seg = walls.segments;
    for (int32_t m = 0; m < walls.n; m++, seg += 4) {
        const double ax = seg[0], ay = seg[1];
        const double dvx = seg[2] - ax, dvy = seg[3] - ay;
        const double L2 = dvx * dvx + dvy * dvy;
        double u = (x - ax) * dvx;
        u += (y - ay) * dvy;
        u /= L2 >= 1e-12 ? L2 : 1e-12;
        u = u >= 0.0 ? u : 0.0;
        u = u <= 1.0 ? u : 1.0;
        const double ex = x - (ax + u * dvx);
        const double ey = y - (ay + u * dvy);
        double d2 = ex * ex;
        d2 += ey * ey;
        if (d2 < best.d2 || m == 0) {
            best.d2 = d2;
            best.k = m;
            best_u = u;
        }
    }
    seg = walls.segments + 4 * (ptrdiff_t)best.k;
    const double dvx = seg[2] - seg[0], dvy = seg[3] - seg[1];
    const double L2 = dvx * dvx + dvy * dvy;
    best.inside = best_u > 1e-9 && best_u < 1.0 - 1e-9 && L2 > 0.0;
    best.cx = seg[0] + best_u * dvx;
    best.cy = seg[1] + best_u * dvy;
    return best;
}

/* The residual weight W of a match: n n^T inside a segment (it slides along the wall), I
 * at a vertex; row-major. */
static void weight_of(const closest_t *c, ns_walls walls, double W[4])
{
    if (c->inside) {
        const double n0 = walls.normals[2 * c->k], n1 = walls.normals[2 * c->k + 1];
        W[0] = n0 * n0;
        W[1] = n0 * n1;
        W[2] = n1 * n0;
        W[3] = n1 * n1;
    } else {
        W[0] = 1.0;
        W[1] = 0.0;
        W[2] = 0.0;
        W[3] = 1.0;
    }
}

/* Add `v` to the running sum `acc` of `n` values; the first one is copied (numpy's
 * reduction starts from the first element, not from 0). */
static void accumulate(double *acc, const double *v, int n, int first)
{
    for (int i = 0; i < n; i++)
        acc[i] = first ? v[i] : acc[i] + v[i];
}

/* One match's terms of the normal equations (`agent.icp._Refinement._normal_equations`),
 * in numpy's rounding: HH (3 x 3) and gg (3). */
static void match_terms(double x0, double x1, const closest_t *c, ns_walls walls,
                        double cauchy2, double HH[9], double gg[3])
{
    double W[4];
    weight_of(c, walls, W);
    const double e0 = x0 - c->cx, e1 = x1 - c->cy;
    /* We = W @ e: (2 x 2) @ (2 x 1), dgemv */
    const double We0 = fma(W[0], e0, W[1] * e1);
    const double We1 = fma(W[2], e0, W[3] * e1);
    const double r2 = e0 * We0 + e1 * We1;
    const double w = 1.0 / (1.0 + r2 / cauchy2);
    /* J = [[1, 0, -x1], [0, 1, x0]]; wJt = J^T w (3 x 2) */
    const double J[2][3] = {{1.0, 0.0, -x1}, {0.0, 1.0, x0}};
    double wJt[3][2];
    for (int r = 0; r < 3; r++) {
        wJt[r][0] = J[0][r] * w;
        wJt[r][1] = J[1][r] * w;
    }
    /* WJ = W @ J (2 x 3) and HH = wJt @ WJ (3 x 3): dgemm */
    double WJ[2][3];
    for (int r = 0; r < 2; r++)
        for (int col = 0; col < 3; col++)
            WJ[r][col] = fma(W[2 * r + 1], J[1][col], W[2 * r] * J[0][col]);
    for (int r = 0; r < 3; r++)
        for (int col = 0; col < 3; col++)
            HH[3 * r + col] = fma(wJt[r][1], WJ[1][col], wJt[r][0] * WJ[0][col]);
    /* gg = wJt @ We: numpy's own loop (the operand is not contiguous for BLAS) */
    for (int r = 0; r < 3; r++)
        gg[r] = wJt[r][0] * We0 + wJt[r][1] * We1;
}

void ns_refine_sums(ns_points P, const double *T, int32_t h, ns_walls walls, double gate_m,
                    double cauchy2, double *H, double *g, int32_t *count)
{
    for (int32_t a = 0; a < h; a++) {
        const double *Ta = T + 3 * (ptrdiff_t)a;
        double *Ha = H + 9 * (ptrdiff_t)a, *ga = g + 3 * (ptrdiff_t)a;
        const double c = cos(Ta[2]), s = sin(Ta[2]);
        int32_t n = 0;
        memset(Ha, 0, 9 * sizeof(double));
        memset(ga, 0, 3 * sizeof(double));
        for (int32_t i = 0; i < P.n; i++) {
            double x0, x1;
            rotate(c, s, P.n == 1, P.xy[2 * i], P.xy[2 * i + 1], &x0, &x1);
            x0 += Ta[0];
            x1 += Ta[1];
            const closest_t m = closest_of(x0, x1, walls);
            if (!(sqrt(m.d2) <= gate_m))
                continue;
            double HH[9], gg[3];
            match_terms(x0, x1, &m, walls, cauchy2, HH, gg);
            accumulate(Ha, HH, 9, n == 0);
            accumulate(ga, gg, 3, n == 0);
            n++;
        }
        const double damping = 1e-6 * (double)n;
        Ha[0] += damping;
        Ha[4] += damping;
        Ha[8] += damping;
        count[a] = n;
    }
}

int32_t ns_fit_score(ns_points P, const double *T, ns_walls walls, double inlier_m,
                     double *dist, double *w_sum)
{
    const double c = cos(T[2]), s = sin(T[2]);
    int32_t n = 0;
    memset(w_sum, 0, 4 * sizeof(double));
    for (int32_t i = 0; i < P.n; i++) {
        double x0, x1;
        rotate(c, s, P.n == 1, P.xy[2 * i], P.xy[2 * i + 1], &x0, &x1);
        const closest_t m = closest_of(x0 + T[0], x1 + T[1], walls);
        dist[i] = sqrt(m.d2);
        if (!(dist[i] <= inlier_m))
            continue;
        double W[4];
        weight_of(&m, walls, W);
        accumulate(w_sum, W, 4, n == 0);
        n++;
    }
    return n;
}

int32_t ns_count_near(ns_points P, const double *T, ns_points Q, const double *reach)
{
    const double c = cos(T[2]), s = sin(T[2]);
    int32_t count = 0;
    for (int32_t i = 0; i < P.n; i++) {
        double x, y;
        rotate(c, s, P.n == 1, P.xy[2 * i], P.xy[2 * i + 1], &x, &y);
        x += T[0];
        y += T[1];
        double best = INFINITY;
        for (int32_t j = 0; j < Q.n; j++) {
            const double dx = x - Q.xy[2 * j], dy = y - Q.xy[2 * j + 1];
            const double d2 = dx * dx + dy * dy;
            best = d2 < best ? d2 : best;
        }
        count += sqrt(best) <= reach[i] * (1.0 + 1e-9) + 1e-9;
    }
    return count;
}

/* -- the wall model ---------------------------------------------------------------------- */

/* Sort `v` (n) ascending in place (heapsort: no buffer). */
static void sort_doubles(double *v, int32_t n)
{
    for (int32_t start = n / 2 - 1, end = n;; ) {
        int32_t root;
        if (start >= 0) {
            root = start--;
        } else {
            if (--end <= 0)
                break;
            const double t = v[0];
            v[0] = v[end];
            v[end] = t;
            root = 0;
        }
        for (int32_t child; (child = 2 * root + 1) < end; root = child) {
            if (child + 1 < end && v[child + 1] > v[child])
                child++;
            if (!(v[child] > v[root]))
                break;
            const double t = v[root];
            v[root] = v[child];
            v[child] = t;
        }
    }
}

static void sort_keys(int64_t *v, int32_t n)
{
    for (int32_t start = n / 2 - 1, end = n;; ) {
        int32_t root;
        if (start >= 0) {
            root = start--;
        } else {
            if (--end <= 0)
                break;
            const int64_t t = v[0];
            v[0] = v[end];
            v[end] = t;
            root = 0;
        }
        for (int32_t child; (child = 2 * root + 1) < end; root = child) {
            if (child + 1 < end && v[child + 1] > v[child])
                child++;
            if (!(v[child] > v[root]))
                break;
            const int64_t t = v[root];
            v[root] = v[child];
            v[child] = t;
        }
    }
}

/* Each point's `kk` nearest points of Q (itself among them), in the order of a stable sort
 * of its row of squared distances, and their distances. */
static void nearest_of_each(ns_points Q, int32_t kk, int32_t *near, double *dist)
{
    for (int32_t i = 0; i < Q.n; i++) {
        double best[3];
        int32_t idx[3];
        int32_t have = 0;
        const double xi = Q.xy[2 * i], yi = Q.xy[2 * i + 1];
        for (int32_t j = 0; j < Q.n; j++) {
            const double dx = xi - Q.xy[2 * j], dy = yi - Q.xy[2 * j + 1];
            const double d2 = dx * dx + dy * dy;
            if (have == kk && !(d2 < best[kk - 1]))
                continue; /* ties keep the earlier index: a stable sort's order */
            int32_t at = have < kk ? have++ : kk - 1;
            while (at > 0 && d2 < best[at - 1]) {
                best[at] = best[at - 1];
                idx[at] = idx[at - 1];
                at--;
            }
            best[at] = d2;
            idx[at] = j;
        }
        for (int32_t r = 0; r < kk; r++) {
            near[3 * i + r] = idx[r];
            dist[3 * i + r] = sqrt(best[r]);
        }
    }
}

/* numpy's median of the n values v[3 i + 1]; `work` holds n doubles. */
static double median_of_second(const double *dist, int32_t n, double *work)
{
    for (int32_t i = 0; i < n; i++)
        work[i] = dist[3 * i + 1];
    sort_doubles(work, n);
    if (n % 2)
        return work[n / 2];
    return (work[n / 2 - 1] + work[n / 2]) / 2.0;
}

int32_t ns_wall_model(ns_points Q, double max_link, int32_t *near, double *dist, int64_t *keys,
                      double *segments, double *normals)
{
    const int32_t n = Q.n;
    const int32_t kk = n < 3 ? n : 3;
    nearest_of_each(Q, kk, near, dist);
    /* 1. the links within reach, as sorted unique pairs (lo * n + hi) */
    const double reach = max_link * median_of_second(dist, n, (double *)keys);
    int32_t n_keys = 0;
    for (int32_t i = 0; i < n; i++)
        for (int32_t r = 1; r < kk; r++) {
            if (!(dist[3 * i + r] <= reach))
                continue;
            const int32_t j = near[3 * i + r];
            const int32_t lo = i < j ? i : j, hi = i < j ? j : i;
            keys[n_keys++] = (int64_t)lo * n + hi;
        }
    sort_keys(keys, n_keys);
    int32_t n_pairs = 0;
    for (int32_t q = 0; q < n_keys; q++)
        if (q == 0 || keys[q] != keys[q - 1])
            keys[n_pairs++] = keys[q];
    /* 2. the points on no link: zero-length segments, after the links (`near` is free now) */
    uint8_t *linked = (uint8_t *)near;
    memset(linked, 0, (size_t)n);
    for (int32_t q = 0; q < n_pairs; q++) {
        linked[keys[q] / n] = 1;
        linked[keys[q] % n] = 1;
    }
    int32_t m = 0;
    for (int32_t q = 0; q < n_pairs + n; q++) {
        int32_t a, b;
        if (q < n_pairs) {
            a = (int32_t)(keys[q] / n);
            b = (int32_t)(keys[q] % n);
        } else if (!linked[q - n_pairs]) {
            a = b = q - n_pairs;
        } else {
            continue;
        }
        double *seg = segments + 4 * (ptrdiff_t)m, *nrm = normals + 2 * (ptrdiff_t)m;
        seg[0] = Q.xy[2 * a];
        seg[1] = Q.xy[2 * a + 1];
        seg[2] = Q.xy[2 * b];
        seg[3] = Q.xy[2 * b + 1];
        const double dvx = seg[2] - seg[0], dvy = seg[3] - seg[1];
        const double ln = hypot(dvx, dvy);
        if (ln == 0.0) {
            nrm[0] = 0.0;
            nrm[1] = 1.0;
        } else {
            nrm[0] = -dvy / ln;
            nrm[1] = dvx / ln;
        }
        m++;
    }
    return m;
}

/* -- the radio --------------------------------------------------------------------------- */

#define POSE_BYTES 17
#define POSE_HEAD 0x11 /* kind 1 << 4 | version 1 */

/* CRC-8 (polynomial 0x07, initial 0) of each byte value */
static const uint8_t CRC8_TABLE[256] = {
    0x00, 0x07, 0x0e, 0x09, 0x1c, 0x1b, 0x12, 0x15, 0x38, 0x3f, 0x36, 0x31,
    0x24, 0x23, 0x2a, 0x2d, 0x70, 0x77, 0x7e, 0x79, 0x6c, 0x6b, 0x62, 0x65,
    0x48, 0x4f, 0x46, 0x41, 0x54, 0x53, 0x5a, 0x5d, 0xe0, 0xe7, 0xee, 0xe9,
    0xfc, 0xfb, 0xf2, 0xf5, 0xd8, 0xdf, 0xd6, 0xd1, 0xc4, 0xc3, 0xca, 0xcd,
    0x90, 0x97, 0x9e, 0x99, 0x8c, 0x8b, 0x82, 0x85, 0xa8, 0xaf, 0xa6, 0xa1,
    0xb4, 0xb3, 0xba, 0xbd, 0xc7, 0xc0, 0xc9, 0xce, 0xdb, 0xdc, 0xd5, 0xd2,
    0xff, 0xf8, 0xf1, 0xf6, 0xe3, 0xe4, 0xed, 0xea, 0xb7, 0xb0, 0xb9, 0xbe,
    0xab, 0xac, 0xa5, 0xa2, 0x8f, 0x88, 0x81, 0x86, 0x93, 0x94, 0x9d, 0x9a,
    0x27, 0x20, 0x29, 0x2e, 0x3b, 0x3c, 0x35, 0x32, 0x1f, 0x18, 0x11, 0x16,
    0x03, 0x04, 0x0d, 0x0a, 0x57, 0x50, 0x59, 0x5e, 0x4b, 0x4c, 0x45, 0x42,
    0x6f, 0x68, 0x61, 0x66, 0x73, 0x74, 0x7d, 0x7a, 0x89, 0x8e, 0x87, 0x80,
    0x95, 0x92, 0x9b, 0x9c, 0xb1, 0xb6, 0xbf, 0xb8, 0xad, 0xaa, 0xa3, 0xa4,
    0xf9, 0xfe, 0xf7, 0xf0, 0xe5, 0xe2, 0xeb, 0xec, 0xc1, 0xc6, 0xcf, 0xc8,
    0xdd, 0xda, 0xd3, 0xd4, 0x69, 0x6e, 0x67, 0x60, 0x75, 0x72, 0x7b, 0x7c,
    0x51, 0x56, 0x5f, 0x58, 0x4d, 0x4a, 0x43, 0x44, 0x19, 0x1e, 0x17, 0x10,
    0x05, 0x02, 0x0b, 0x0c, 0x21, 0x26, 0x2f, 0x28, 0x3d, 0x3a, 0x33, 0x34,
    0x4e, 0x49, 0x40, 0x47, 0x52, 0x55, 0x5c, 0x5b, 0x76, 0x71, 0x78, 0x7f,
    0x6a, 0x6d, 0x64, 0x63, 0x3e, 0x39, 0x30, 0x37, 0x22, 0x25, 0x2c, 0x2b,
    0x06, 0x01, 0x08, 0x0f, 0x1a, 0x1d, 0x14, 0x13, 0xae, 0xa9, 0xa0, 0xa7,
    0xb2, 0xb5, 0xbc, 0xbb, 0x96, 0x91, 0x98, 0x9f, 0x8a, 0x8d, 0x84, 0x83,
    0xde, 0xd9, 0xd0, 0xd7, 0xc2, 0xc5, 0xcc, 0xcb, 0xe6, 0xe1, 0xe8, 0xef,
    0xfa, 0xfd, 0xf4, 0xf3
};

static uint8_t crc8(const uint8_t *data, size_t n)
{
    uint8_t c = 0;
    for (size_t i = 0; i < n; i++)
        c = CRC8_TABLE[c ^ data[i]];
    return c;
}

static int32_t le_i32(const uint8_t *p)
{
    const uint32_t u = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 |
                       (uint32_t)p[3] << 24;
    return (int32_t)u; /* two's complement on every target the firmware runs on */
}

int ns_decode_pose(const uint8_t *packet, size_t n, int32_t *sender, double *x, double *y,
                   double *theta)
{
    if (n != POSE_BYTES || packet[0] != POSE_HEAD || crc8(packet, n - 1) != packet[n - 1])
        return 0;
    const int16_t th = (int16_t)((uint16_t)packet[14] | (uint16_t)packet[15] << 8);
    if (!(th > -18000 && th <= 18000))
        return 0;
    *sender = packet[1];
    *x = (double)le_i32(packet + 6) / 1000.0;
    *y = (double)le_i32(packet + 10) / 1000.0;
    *theta = ((double)th / 100.0) * (PI / 180.0);
    return 1;
}

int ns_pose_follows(const ns_pose_record *last, int64_t tick, double x, double y,
                    ns_follow_limits limits)
{
    const int64_t ticks = tick - last->tick;
    if (!(ticks > 0 && ticks <= limits.fresh_ticks))
        return 0;
    const double step = hypot(x - last->x, y - last->y);
    const double bound = limits.jump_m + limits.max_step_m * (double)ticks;
    /* a hypot within a few ulps of the bound: the caller's own hypot decides */
    if (fabs(step - bound) <= 8.0 * 2.220446049250313e-16 * bound)
        return -1;
    return step <= bound;
}
