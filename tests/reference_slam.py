"""The numpy reference of the SLAM's C kernels (`agent._slam`): the tests check each kernel
against it, bit for bit.

- `update_map`: eq. (1) along integer-DDA rays, all rays of a scan at once as a padded
  ``(rays, cells)`` index array plus a mask (`ray_cells`), the hole function's ``y``
  (`hole_profile`), and one eq. (1) per distinct cell with the darkest ``y`` from one sort of
  the keys ``cell * 512 + y`` (`apply`).
- `Scorer`: the map padded with unknown cells, a per-cell table of bilinear coefficients,
  every candidate's cell coordinates from one float32 matrix product, four gathers per point.
- `match_scan`: the batched random walk over `Scorer`, drawing one round's normals at a time.
- `structure`: the structure tensor of `agent.slam_gating.constrained_direction`.
- `scan`: `agent.slam_scan.ScanAccumulator.scan`, every stored beam moved at once.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.random import Generator
from numpy.typing import NDArray

from agent.slam_map import FREE, UNKNOWN, Contra, MapArray, MapUpdate, Rays
from agent.slam_match import Interp, MatchConfig
from agent.slam_scan import ScanAccumulator
from protocol.geometry import MapFrame, apply_points_f, wrap_angle_atan2

FloatArray = NDArray[np.float64]

_PAD = 2


def eq1(
    n: NDArray[np.integer], y: NDArray[np.integer], alpha: int | NDArray[np.integer]
) -> NDArray[np.uint8]:
    """The paper's eq. (1) exactly: ``((255 - alpha) n + alpha y) // 255`` in integers
    (``alpha`` one for all cells, or one per cell)."""
    n32 = n.astype(np.int32)
    out = ((255 - alpha) * n32 + alpha * y.astype(np.int32)) // 255
    return out.astype(np.uint8)


def ray_cells(
    grid_shape: tuple[int, int],
    cell_m: float,
    starts: FloatArray,
    ends: FloatArray,
) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, NDArray[np.bool_]]:
    """Cells of the integer-DDA (Bresenham) line from each start to each end (map frame, m).

    Returns ``(ix, iy, t, mask)``, each ``(R, L)``: cell indices, the distance [m] from the
    start along the ray of the cell centre's projection, and which entries are on the line
    and inside the map.
    """
    h, w = grid_shape
    off = np.array([w / 2.0, h / 2.0])
    sc = starts / cell_m + off
    ec = ends / cell_m + off
    s = np.floor(sc).astype(np.int64)
    e = np.floor(ec).astype(np.int64)
    d = e - s
    n = np.maximum(np.abs(d[:, 0]), np.abs(d[:, 1]))
    k = np.arange(int(n.max()) + 1 if len(n) else 1)
    frac = k[None, :] / np.maximum(n, 1)[:, None]
    ix = s[:, 0:1] + np.rint(frac * d[:, 0:1]).astype(np.int64)
    iy = s[:, 1:2] + np.rint(frac * d[:, 1:2]).astype(np.int64)
    mask = (k[None, :] <= n[:, None]) & (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    v = ec - sc
    u = v / np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-9)[:, None]
    t = ((ix + 0.5 - sc[:, 0:1]) * u[:, 0:1] + (iy + 0.5 - sc[:, 1:2]) * u[:, 1:2]) * cell_m
    return ix, iy, t, mask


def apply(
    grid: MapArray,
    flat: NDArray[np.int64],
    y: NDArray[np.int64],
    alpha: int,
    contra: Contra | None = None,
) -> None:
    """Eq. (1) once per distinct cell of ``flat``, with the darkest ``y`` aimed at it."""
    if len(flat) == 0 or alpha <= 0:
        return
    keys = np.sort(flat * 512 + y)
    cells = keys >> 9
    first = np.empty(len(keys), dtype=bool)
    first[0] = True
    np.not_equal(cells[1:], cells[:-1], out=first[1:])
    cells, ymin = cells[first], keys[first] & 511
    g = grid.reshape(-1)
    n = g[cells]
    if contra is None:
        g[cells] = eq1(n, ymin, alpha)
        return
    against = (n <= contra.occupied_at) & (ymin > n)
    g[cells] = eq1(n, ymin, np.where(against, contra.alpha, alpha))


def hole_profile(t: FloatArray, r: FloatArray, half: float) -> NDArray[np.int64]:
    """The hole function's ``y`` (0..255) at distances ``t`` [m] along rays whose hits lie
    at ranges ``r`` [m], for a trough ``2 half`` wide."""
    front = np.minimum(half, r)[:, None]  # compressed front slope for short ranges
    dt = t - r[:, None]
    prof = np.where(dt < 0.0, -dt / np.maximum(front, 1e-6), dt / half)
    return np.rint(np.minimum(np.maximum(prof, 0.0), 1.0) * FREE).astype(np.int64)


def update_map(
    grid: MapArray,
    cell_m: float,
    pose: tuple[float, float, float],
    hits: Rays,
    params: MapUpdate,
    free: Rays | None = None,
) -> None:
    """`agent.slam_map.update_map` in numpy."""
    half = params.hole_width_m / 2.0
    n_free = len(free.ends) if free is not None else 0
    origins_body, hits_body = hits
    if n_free == 0 and len(hits_body) == 0:
        return
    v = hits_body - origins_body
    r = np.hypot(v[:, 0], v[:, 1])
    r_safe = np.maximum(r, 1e-6)
    ends_body = hits_body + v * (half / r_safe)[:, None]
    if free is not None and n_free:
        ends_body = np.concatenate([free.ends, ends_body])
        origins_body = np.concatenate([free.origins, origins_body])
    ix, iy, t, mask = ray_cells(
        grid.shape, cell_m, apply_points_f(pose, origins_body), apply_points_f(pose, ends_body)
    )
    cells = iy * grid.shape[1] + ix
    if n_free:
        flat = cells[:n_free][mask[:n_free]]
        if params.free_floor > 0:
            flat = flat[grid.reshape(-1)[flat] >= params.free_floor]
        apply(grid, flat, np.full(len(flat), FREE, dtype=np.int64), params.alpha // 4)
    if len(hits_body) == 0:
        return
    t, mask, cells = t[n_free:], mask[n_free:], cells[n_free:]
    y = hole_profile(t, r, half)
    apply(grid, cells[mask], y[mask], params.alpha, params.contra)


def _padded(grid: MapArray) -> MapArray:
    """``grid`` with a border of unknown cells, so off-map hit points score 127."""
    out = np.full((grid.shape[0] + 2 * _PAD, grid.shape[1] + 2 * _PAD), UNKNOWN, dtype=grid.dtype)
    out[_PAD:-_PAD, _PAD:-_PAD] = grid
    return out


def _bilinear_table(grid_padded: MapArray) -> NDArray[np.float32]:
    """Per-cell coefficients ``a, b, c, d`` of the bilinear patch whose lower-left sample is
    that cell: the map between four cell centres reads ``a + b fx + fy (c + d fx)``."""
    wp = grid_padded.shape[1]
    g = grid_padded.reshape(-1).astype(np.float32)
    out = np.zeros((4, g.size), dtype=np.float32)
    out[0] = g
    np.subtract(g[1:], g[:-1], out=out[1, :-1])
    np.subtract(g[wp:], g[:-wp], out=out[2, :-wp])
    np.subtract(out[1, wp:-1], out[1, : -wp - 1], out=out[3, : -wp - 1])
    return out


class Scorer:
    """`agent.slam_match.Scorer` in numpy: one ``(2C, 3) @ (3, P)`` product for all the
    candidates' cell coordinates, float32 for bilinear reads."""

    def __init__(
        self, grid: MapArray, cell_m: float, points_body: FloatArray, interp: Interp
    ) -> None:
        grid_padded = _padded(grid)
        self.hp, self.wp = grid_padded.shape
        self.dtype = np.float32 if interp == "bilinear" else np.float64
        self.cell_m = cell_m
        self.n_points = len(points_body)
        P = np.empty((3, self.n_points), dtype=self.dtype)
        P[0:2] = np.asarray(points_body, dtype=np.float64).T / cell_m
        P[2] = 1.0
        self.P = P
        self.flat = grid_padded.reshape(-1)
        self.table = _bilinear_table(grid_padded) if interp == "bilinear" else None
        half = 0.5 if interp != "nearest" else 0.0
        self.ox = (self.wp - 2 * _PAD) / 2.0 + _PAD - half
        self.oy = (self.hp - 2 * _PAD) / 2.0 + _PAD - half

    def coords(self, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(C, P)`` x and y of every candidate's hit points [cells of the padded map]."""
        n = len(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        A = np.empty((2 * n, 3), dtype=self.dtype)
        A[:n, 0] = c
        A[:n, 1] = -s
        A[:n, 2] = poses[:, 0] / self.cell_m + self.ox
        A[n:, 0] = s
        A[n:, 1] = c
        A[n:, 2] = poses[:, 1] / self.cell_m + self.oy
        XY = A @ self.P
        return XY[:n], XY[n:]

    def __call__(self, poses: FloatArray) -> FloatArray:
        """``(C,)`` scores in 0..255 of the ``(C, 3)`` candidate poses (lower = better)."""
        X, Y = self.coords(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        npts = max(self.n_points, 1)
        if self.table is None:
            ix = np.minimum(np.maximum(X, 0), self.wp - 1).astype(np.intp)
            iy = np.minimum(np.maximum(Y, 0), self.hp - 1).astype(np.intp)
            vals = self.flat[iy * self.wp + ix]
            out: FloatArray = vals.sum(axis=1, dtype=np.int64) / npts
            return out
        return self.bilinear(X, Y, self.table) / npts

    def bilinear(self, X: FloatArray, Y: FloatArray, table: NDArray[np.float32]) -> FloatArray:
        """``(C,)`` sums of the bilinear reads at the ``(C, P)`` cell coordinates."""
        hp, wp = self.hp, self.wp
        np.minimum(np.maximum(X, 0.0, out=X), wp - 2.000001, out=X)
        np.minimum(np.maximum(Y, 0.0, out=Y), hp - 2.000001, out=Y)
        x0 = np.floor(X)
        y0 = np.floor(Y)
        fx = X - x0
        fy = Y - y0
        i00 = (y0 * wp + x0).astype(np.intp)
        a, b, c, d = table
        v = a[i00] + fx * b[i00] + fy * (c[i00] + fx * d[i00])
        out: FloatArray = v.sum(axis=1, dtype=np.float64)
        return out


def match_scan(
    grid: MapArray,
    cell_m: float,
    points_body: FloatArray,
    start_pose: tuple[float, float, float],
    rng: Generator,
    config: MatchConfig,
) -> tuple[tuple[float, float, float], float]:
    """`agent.slam_match.match_scan` in numpy, one round of candidates at a time."""
    score = Scorer(grid, cell_m, points_body, config.interp)
    best = np.array(start_pose[:3], dtype=np.float64)
    sig = np.array([config.sigma_xy_m, config.sigma_xy_m, config.sigma_theta_rad])
    batch = config.batch
    n_rounds = max(0, -(-(config.n_steps - 1) // batch))
    best_s = math.inf
    stalled = 0
    for r in range(n_rounds):
        cand = best + rng.standard_normal((batch, 3)) * sig
        if r == 0:
            both = score(np.concatenate([best[None, :], cand]))
            best_s, sc = float(both[0]), both[1:]
        else:
            sc = score(cand)
        k = int(np.argmin(sc))
        if sc[k] < best_s:
            best, best_s, stalled = cand[k], float(sc[k]), 0
        else:
            stalled += 1
            if stalled >= config.patience:
                sig *= 0.5
                stalled = 0
    if n_rounds == 0:
        best_s = float(score(best[None, :])[0])
    return (float(best[0]), float(best[1]), wrap_angle_atan2(float(best[2]))), best_s


def structure(grid: MapArray, cell_m: float, points: FloatArray) -> FloatArray | None:
    """``J`` of `agent.slam_gating.constrained_direction` (``None`` when fewer than 3 hits lie
    on walls)."""
    size = grid.shape[0]
    rows, cols = MapFrame(size, cell_m).cells_of(points)
    ix = np.minimum(np.maximum(cols, 2), size - 3)
    iy = np.minimum(np.maximum(rows, 2), size - 3)
    off = np.arange(-1, 2)
    cx = (ix[:, None, None] + off[None, None, :]).repeat(3, axis=1)  # (N, 3, 3)
    cy = (iy[:, None, None] + off[None, :, None]).repeat(3, axis=2)
    gx = grid[cy, cx + 1].astype(np.float64) - grid[cy, cx - 1]
    gy = grid[cy + 1, cx].astype(np.float64) - grid[cy - 1, cx]
    txx, txy, tyy = (gx * gx).sum((1, 2)), (gx * gy).sum((1, 2)), (gy * gy).sum((1, 2))
    tr = txx + tyy
    ok = tr > 9.0 * 4.0
    if ok.sum() < 3:
        return None
    return np.array(
        [
            [(txx[ok] / tr[ok]).sum(), (txy[ok] / tr[ok]).sum()],
            [(txy[ok] / tr[ok]).sum(), (tyy[ok] / tr[ok]).sum()],
        ]
    )


def scan(acc: ScanAccumulator) -> tuple[FloatArray, FloatArray]:
    """`agent.slam_scan.ScanAccumulator.scan` in numpy: ``(origins, hits)``."""
    n = len(acc)
    if n == 0:
        z = np.zeros((0, 2))
        return z, z
    last = (acc.count - 1) % acc.k
    idx = (last - np.arange(n)) % acc.k  # newest first
    poses = acc.poses[idx].astype(np.float64)
    r = acc.ranges[idx].astype(np.float64)
    ref = poses[0]
    c0, s0 = math.cos(ref[2]), math.sin(ref[2])
    dx, dy = poses[:, 0] - ref[0], poses[:, 1] - ref[1]
    rel_x = c0 * dx + s0 * dy
    rel_y = -s0 * dx + c0 * dy
    rel_t = poses[:, 2] - ref[2]
    ok = np.isfinite(r)
    tick, beam = np.nonzero(ok)  # row-major: by tick, then by beam
    ang = rel_t[tick] + acc.beam_angles[beam]
    origins = np.empty((len(tick), 2))
    origins[:, 0] = rel_x[tick]
    origins[:, 1] = rel_y[tick]
    dirs = np.empty((len(tick), 2))
    dirs[:, 0] = np.cos(ang)
    dirs[:, 1] = np.sin(ang)
    hits = origins + dirs * r[ok][:, None]
    return origins, hits
