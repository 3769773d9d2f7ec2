/*
 * The exploration's per-tick geometry (sight.h). Each function reproduces the numpy
 * reference (tests/reference_sight.py) operation for operation: the same products, sums and
 * floors in double precision, compared as the reference compares them.
 */
#include "sight.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

/* A float index as numpy's cast to a 64-bit integer gives it on x86-64: out of range (and
 * nan) becomes INT64_MIN. */
static int64_t to_index(double v)
{
    if (v >= -9223372036854775808.0 && v < 9223372036854775808.0)
        return (int64_t)v;
    return INT64_MIN;
}

/* The row (of y) or column (of x) of a coordinate [m]: floor(v / cell_m + size / 2). */
static double axis_index(const ns_frame *f, double v)
{
    return floor(v / f->cell_m + (double)f->size / 2.0);
}

/* The centre [m] of a row or column: (index - size / 2 + 0.5) * cell_m. */
static double axis_centre(const ns_frame *f, int64_t index)
{
    return ((double)index - (double)f->size / 2.0 + 0.5) * f->cell_m;
}

static int on_map(const ns_frame *f, int64_t row, int64_t col)
{
    return row >= 0 && row < f->size && col >= 0 && col < f->size;
}

static double clip(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* ---------------------------------------------------------------------- footprints */

int32_t ns_footprint_cells(const ns_frame *f, const ns_camera *cam, const ns_poses *poses,
                           const ns_cells *out)
{
    int32_t n = 0;
    const double size = (double)f->size;
    const double *centres = poses->centres;
    for (int32_t i = 0; i < poses->k; i++) {
        const double xc = centres[4 * i], yc = centres[4 * i + 1];
        const double c = centres[4 * i + 2], s = centres[4 * i + 3];
        /* 1. the bounding box, clipped to the map; none when a bound is not finite */
        double box[4] = {
            axis_index(f, xc - cam->half_diag),
            axis_index(f, xc + cam->half_diag) + 1.0,
            axis_index(f, yc - cam->half_diag),
            axis_index(f, yc + cam->half_diag) + 1.0,
        };
        if (!(isfinite(box[0]) && isfinite(box[1]) && isfinite(box[2]) && isfinite(box[3])))
            continue;
        const int32_t c0 = (int32_t)clip(box[0], 0.0, size), c1 = (int32_t)clip(box[1], 0.0, size);
        const int32_t r0 = (int32_t)clip(box[2], 0.0, size), r1 = (int32_t)clip(box[3], 0.0, size);
        /* 2. its cells whose centre projects inside the rectangle */
        for (int32_t r = r0; r < r1; r++) {
            const double dy = axis_centre(f, r) - yc;
            for (int32_t col = c0; col < c1; col++) {
                const double dx = axis_centre(f, col) - xc;
                const double a1 = dx * c + dy * s;
                const double a2 = -dx * s + dy * c;
                if (!(fabs(a1) <= cam->half_w && fabs(a2) <= cam->half_l))
                    continue;
                if (n >= out->cap)
                    return -1;
                out->rows[n] = r;
                out->cols[n] = col;
                out->owner[n] = i;
                n++;
            }
        }
    }
    return n;
}

/* ---------------------------------------------------------------------- occlusion rays */

/* Whether the rectangle rows r0 ... r1, columns c0 ... c1 (inclusive, clipped to the map)
 * holds a cell of value <= threshold. */
static int any_occupied(const uint8_t *grid, const ns_frame *f, double r0, double r1,
                        double c0, double c1, int32_t threshold)
{
    const double hi = (double)f->size - 1.0;
    const int32_t ra = (int32_t)clip(r0, 0.0, hi), rb = (int32_t)clip(r1, 0.0, hi);
    const int32_t ca = (int32_t)clip(c0, 0.0, hi), cb = (int32_t)clip(c1, 0.0, hi);
    if (r1 < 0.0 || c1 < 0.0 || r0 > hi || c0 > hi)
        return 0;
    for (int32_t r = ra; r <= rb; r++) {
        const uint8_t *row = grid + (size_t)r * (size_t)f->size;
        for (int32_t c = ca; c <= cb; c++)
            if (row[c] <= threshold)
                return 1;
    }
    return 0;
}

/* Whether the ray from (ox, oy) to the centre of (tr, tc) is blocked, sampled at n points. */
static int ray_blocked(const uint8_t *grid, const ns_frame *f, int32_t threshold, double ox,
                       double oy, int64_t o_r, int64_t o_c, int32_t tr, int32_t tc, double n)
{
    const double tx = axis_centre(f, tc), ty = axis_centre(f, tr);
    const double ddx = tx - ox, ddy = ty - oy;
    const int64_t size = f->size;
    for (double j = 0.0; j < n; j += 1.0) {
        const double t = j / n;
        const int64_t pc = to_index(axis_index(f, ox + t * ddx));
        const int64_t pr = to_index(axis_index(f, oy + t * ddy));
        if (!on_map(f, pr, pc))
            continue;
        if (grid[pr * size + pc] > threshold)
            continue;
        if ((pr == tr && pc == tc) || (pr == o_r && pc == o_c))
            continue;
        return 1;
    }
    return 0;
}

int32_t ns_visible_each(const ns_occlusion *occ, const ns_frame *f, const ns_poses *poses,
                        const ns_cells *cells, int32_t n, double *far)
{
    const uint8_t *grid = occ->grid;
    const int32_t occupied_threshold = occ->occupied_threshold;
    const double *origins = poses->origins;
    const int32_t k = poses->k;
    uint8_t *keep = cells->keep;
    /* 1. each origin's farthest cell (0 without cells: np.maximum.at on zeros) */
    for (int32_t o = 0; o < k; o++)
        far[o] = 0.0;
    for (int32_t i = 0; i < n; i++) {
        const int32_t o = cells->owner[i];
        const double d = hypot(axis_centre(f, cells->cols[i]) - origins[2 * o],
                               axis_centre(f, cells->rows[i]) - origins[2 * o + 1]);
        if (d > far[o] || isnan(d))  /* a nan stays, as in np.maximum */
            far[o] = d;
    }
    /* 2. per run of cells of one origin: no ray where nothing near can block */
    int32_t i = 0;
    while (i < n) {
        const int32_t o = cells->owner[i];
        int32_t end = i;
        double r0 = INFINITY, r1 = -INFINITY, c0 = INFINITY, c1 = -INFINITY;
        for (; end < n && cells->owner[end] == o; end++) {
            r0 = fmin(r0, cells->rows[end]);
            r1 = fmax(r1, cells->rows[end]);
            c0 = fmin(c0, cells->cols[end]);
            c1 = fmax(c1, cells->cols[end]);
        }
        const double ox = origins[2 * o], oy = origins[2 * o + 1];
        const double samples = fmax(ceil(far[o] / (0.25 * f->cell_m)), 1.0);
        if (!isfinite(ox) || !isfinite(oy) || !(samples < 1e9))  /* also nan */
            return -1;
        const double orow = axis_index(f, oy), ocol = axis_index(f, ox);
        const int blockable =
            any_occupied(grid, f, fmin(r0, orow) - 1.0, fmax(r1, orow) + 1.0,
                         fmin(c0, ocol) - 1.0, fmax(c1, ocol) + 1.0, occupied_threshold);
        /* 3. the rays: the origin's own cell never blocks (nor, off the map, any cell) */
        const int o_in = orow >= 0.0 && orow < f->size && ocol >= 0.0 && ocol < f->size;
        const int64_t o_r = o_in ? (int64_t)orow : -1, o_c = o_in ? (int64_t)ocol : -1;
        for (; i < end; i++)
            keep[i] = !(blockable && ray_blocked(grid, f, occupied_threshold, ox, oy, o_r, o_c,
                                                 cells->rows[i], cells->cols[i], samples));
    }
    return 0;
}

int32_t ns_stamp(uint8_t *m, uint8_t value, const ns_frame *f, const ns_camera *cam,
                 const ns_poses *poses, const ns_occlusion *occ, const ns_cells *work,
                 double *far)
{
    const int32_t n = ns_footprint_cells(f, cam, poses, work);
    if (n < 0)
        return -1;
    uint8_t *keep = work->keep;
    if (occ != NULL) {
        if (ns_visible_each(occ, f, poses, work, n, far) < 0)
            return -1;
    } else {
        memset(keep, 1, (size_t)n);
    }
    int32_t stamped = 0;
    for (int32_t i = 0; i < n; i++) {
        if (keep[i]) {
            m[(size_t)work->rows[i] * (size_t)f->size + (size_t)work->cols[i]] = value;
            stamped++;
        }
    }
    return stamped;
}

/* ---------------------------------------------------------------------- line of sight */

int32_t ns_visible_from(const uint8_t *mask, const ns_frame *f, double x0, double y0,
                        const double *points, int32_t n, uint8_t *clear)
{
    if (n <= 0)
        return 0;
    /* 1. the one sample count of every segment, set by the longest */
    double far = -INFINITY;
    for (int32_t i = 0; i < n; i++) {
        const double d = hypot(points[2 * i] - x0, points[2 * i + 1] - y0);
        if (isnan(d))
            return -1;
        if (d > far)
            far = d;
    }
    const double q = ceil(far / (0.25 * f->cell_m));
    if (!(q < 1e9))  /* also nan */
        return -1;
    const int64_t m = (q > 1.0 ? (int64_t)q : 1) + 1;
    const double step = 1.0 / (double)(m - 1);
    const int64_t r0 = to_index(axis_index(f, y0)), c0 = to_index(axis_index(f, x0));
    const int64_t size = f->size;
    /* 2. each segment's samples at linspace(0, 1, m), the last exactly at its end */
    for (int32_t i = 0; i < n; i++) {
        const double dx = points[2 * i] - x0, dy = points[2 * i + 1] - y0;
        const int64_t rl = to_index(axis_index(f, y0 + 1.0 * dy));
        const int64_t cl = to_index(axis_index(f, x0 + 1.0 * dx));
        int ok = 1;
        for (int64_t j = 0; j < m && ok; j++) {
            const double t = j == m - 1 ? 1.0 : (double)j * step + 0.0;
            const int64_t pc = to_index(axis_index(f, x0 + t * dx));
            const int64_t pr = to_index(axis_index(f, y0 + t * dy));
            if ((pr == r0 && pc == c0) || (pr == rl && pc == cl))
                continue;
            ok = on_map(f, pr, pc) && mask[pr * size + pc] != 0;
        }
        clear[i] = (uint8_t)ok;
    }
    return 0;
}

/* ---------------------------------------------------------------------- dilation */

/* dst[i] |= src[i] for i < n (the buffers do not overlap), eight bytes at a time. */
static void or_into(uint8_t *restrict dst, const uint8_t *restrict src, size_t n)
{
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
        uint64_t a, b;
        memcpy(&a, dst + i, 8);
        memcpy(&b, src + i, 8);
        a |= b;
        memcpy(dst + i, &a, 8);
    }
    for (; i < n; i++)
        dst[i] |= src[i];
}

void ns_box_count(const uint8_t *mask, int32_t rows, int32_t cols, int32_t radius,
                  int32_t *table, int32_t *out)
{
    const ptrdiff_t w = (ptrdiff_t)cols + 1;
    for (int32_t c = 0; c <= cols; c++)
        table[c] = 0;
    for (int32_t r = 0; r < rows; r++) {
        const uint8_t *m = mask + (ptrdiff_t)r * cols;
        const int32_t *above = table + (ptrdiff_t)r * w;
        int32_t *row = table + (ptrdiff_t)(r + 1) * w, run = 0;
        row[0] = 0;
        for (int32_t c = 0; c < cols; c++) {
            run += m[c] != 0;
            row[c + 1] = above[c + 1] + run;
        }
    }
    for (int32_t r = 0; r < rows; r++) {
        const int32_t r0 = r - radius > 0 ? r - radius : 0;
        const int32_t r1 = r + radius + 1 < rows ? r + radius + 1 : rows;
        const int32_t *lo = table + (ptrdiff_t)r0 * w, *hi = table + (ptrdiff_t)r1 * w;
        int32_t *o = out + (ptrdiff_t)r * cols;
        for (int32_t c = 0; c < cols; c++) {
            const int32_t c0 = c - radius > 0 ? c - radius : 0;
            const int32_t c1 = c + radius + 1 < cols ? c + radius + 1 : cols;
            o[c] = hi[c1] - lo[c1] - hi[c0] + lo[c0];
        }
    }
}

void ns_within(const uint8_t *mask, int32_t rows, int32_t cols, const int32_t *half,
               int32_t reach, uint8_t *wide, uint8_t *out)
{
    const size_t n = (size_t)rows * (size_t)cols;
    int32_t widest = -1;
    for (int32_t i = 0; i <= 2 * reach; i++)
        widest = half[i] > widest ? half[i] : widest;
    memset(out, 0, n);
    memcpy(wide, mask, n);
    /* the horizontal dilations by 0 ... widest, one shift at a time, each ORed into the
     * rows of the disk that are that wide */
    for (int32_t w = 0; w <= widest; w++) {
        if (w > 0 && w < cols) {
            for (int32_t r = 0; r < rows; r++) {
                uint8_t *row = wide + (size_t)r * (size_t)cols;
                const uint8_t *m = mask + (size_t)r * (size_t)cols;
                or_into(row + w, m, (size_t)(cols - w));
                or_into(row, m + w, (size_t)(cols - w));
            }
        }
        for (int32_t dr = -reach; dr <= reach; dr++) {
            if (half[dr + reach] != w)
                continue;
            /* out row r takes wide row r + dr, where that row exists */
            const int32_t lo = dr < 0 ? -dr : 0, hi = dr > 0 ? rows - dr : rows;
            if (lo < hi)
                or_into(out + (size_t)lo * (size_t)cols, wide + (size_t)(lo + dr) * (size_t)cols,
                        (size_t)(hi - lo) * (size_t)cols);
        }
    }
}

/* ---------------------------------------------------------------------- wall ends */

int32_t ns_wall_ends(const uint8_t *occ, int32_t rows, int32_t cols, int32_t radius,
                     ns_ends *out)
{
    out->n = 0;
    for (int32_t r = 0; r < rows; r++) {
        for (int32_t c = 0; c < cols; c++) {
            if (!occ[(size_t)r * (size_t)cols + (size_t)c])
                continue;
            /* 1. the count and the summed offsets of the mask cells of its disk (integers:
             * exact in any order) */
            int64_t cnt = 0, sr = 0, sc = 0;
            for (int32_t dr = -radius; dr <= radius; dr++) {
                const int32_t rr = r + dr;
                if (rr < 0 || rr >= rows)
                    continue;
                const uint8_t *row = occ + (size_t)rr * (size_t)cols;
                for (int32_t dc = -radius; dc <= radius; dc++) {
                    const int32_t cc = c + dc;
                    if (dr * dr + dc * dc > radius * radius || cc < 0 || cc >= cols || !row[cc])
                        continue;
                    cnt++;
                    sr += dr;
                    sc += dc;
                }
            }
            /* 2. an end when its centroid lies more than a cell away */
            const double vr = (double)sr / (double)cnt, vc = (double)sc / (double)cnt;
            const double off = hypot(vr, vc);
            if (!(cnt >= 3 && off > 1.0))
                continue;
            if (out->n >= out->cap)
                return -1;
            out->rows[out->n] = r;
            out->cols[out->n] = c;
            out->ahead[2 * out->n] = -vr / off;
            out->ahead[2 * out->n + 1] = -vc / off;
            out->n++;
        }
    }
    return 0;
}

void ns_extend_wall_ends(const uint8_t *grid, int32_t rows, int32_t cols, const ns_ends *ends,
                         int32_t free_threshold, int32_t max_cells, uint8_t *out)
{
    for (int32_t i = 0; i < ends->n; i++) {
        const double r0 = ends->rows[i], c0 = ends->cols[i];
        const double ar = ends->ahead[2 * i], ac = ends->ahead[2 * i + 1];
        for (int32_t k = 1; k <= max_cells; k++) {
            const int64_t r = to_index(rint(r0 + (double)k * ar));
            const int64_t c = to_index(rint(c0 + (double)k * ac));
            if (r < 0 || r >= rows || c < 0 || c >= cols)
                break;
            const size_t at = (size_t)r * (size_t)cols + (size_t)c;
            if (grid[at] >= free_threshold)
                break;
            out[at] = 1;
        }
    }
}

/* ---------------------------------------------------------------------- nearest wall */

int32_t ns_nearest_occupied(const uint8_t *grid, const ns_frame *f, double x, double y,
                            const int32_t window[4], int32_t occupied_threshold, double out[3])
{
    int found = 0;
    double best = 0.0;
    for (int32_t r = window[0]; r < window[1]; r++) {
        const uint8_t *row = grid + (size_t)r * (size_t)f->size;
        const double dy = axis_centre(f, r) - y;
        for (int32_t c = window[2]; c < window[3]; c++) {
            if (row[c] > occupied_threshold)
                continue;
            const double dx = axis_centre(f, c) - x;
            const double d = hypot(dx, dy);
            if (!found || d < best) {  /* np.argmin: the first of equal minima */
                found = 1;
                best = d;
                out[0] = dx;
                out[1] = dy;
                out[2] = d;
            }
        }
    }
    return found;
}

void ns_plan_snapshot(const uint8_t *grid, const uint8_t *bumps, int32_t n,
                      const ns_wall_memory *mem, uint8_t occupied, uint8_t *plan)
{
    uint8_t *walls = mem->walls;
    if (walls == NULL) {
        for (int32_t i = 0; i < n; i++)
            plan[i] = bumps[i] ? 0 : grid[i];
        return;
    }
    /* "g <= remember" is "g < below_forget", "g < release" is "g < below_hold" (in 0 ... 256
     * for any int32 given); with masks of all ones or zeros, so that it runs without a branch */
    const int32_t remember = mem->memory_threshold, release = mem->release;
    const int32_t forget_below = remember < 0 ? 0 : remember >= 255 ? 256 : remember + 1;
    const int32_t hold_below = release <= 0 ? 0 : release > 256 ? 256 : release;
    for (int32_t i = 0; i < n; i++) {
        const int32_t g = grid[i];
        const uint8_t p = (uint8_t)(g & -(int32_t)(bumps[i] == 0));
        const uint8_t w = (uint8_t)(walls[i] & -(int32_t)(g >= forget_below));
        const int32_t hold = -(int32_t)((w == 0) & (g < hold_below));
        const uint8_t low = p < occupied ? p : occupied;
        walls[i] = w;
        plan[i] = (uint8_t)((low & hold) | (p & ~hold));
    }
}
