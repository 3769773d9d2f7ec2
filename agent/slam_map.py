"""The 8-bit occupancy map."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import apply_points_f

FloatArray = NDArray[np.float64]
MapArray = NDArray[np.uint8]

OCCUPIED = 0
FREE = 255
UNKNOWN = 127


def new_map(size: int = 100) -> MapArray:
    """A ``size x size`` map, every cell unknown (127)."""
    return np.full((size, size), UNKNOWN, dtype=np.uint8)


def eq1(
    n: NDArray[np.integer], y: NDArray[np.integer], alpha: int | NDArray[np.integer]
) -> NDArray[np.uint8]:
    """The paper's eq. (1) exactly: ``((255 - alpha) n + alpha y) // 255`` in integers
    (``alpha`` one for all cells, or one per cell)."""
    n32 = n.astype(np.int32)
    out = ((255 - alpha) * n32 + alpha * y.astype(np.int32)) // 255
    return out.astype(np.uint8)


def _ray_cells(
    grid_shape: tuple[int, int],
    cell_m: float,
    starts: FloatArray,
    ends: FloatArray,
) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, NDArray[np.bool_]]:
    """Cells of the integer-DDA (Bresenham) line from each start to each end (map frame, m).

    Returns ``(ix, iy, t, mask)``, each ``(R, L)``: cell indices, the distance [m] from the
    start along the ray of the cell centre's projection (so the hole profile is evaluated
    where the cell is, without a half-cell bias), and which entries are on the line and
    inside the map.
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


def _apply(
    grid: MapArray,
    flat: NDArray[np.int64],
    y: NDArray[np.int64],
    alpha: int,
    contra: tuple[int, int, int] | None = None,
) -> None:
    """Eq. (1) once per distinct cell of ``flat``, with the darkest ``y`` aimed at it.

    The darkest ``y`` per cell comes from one sort of the keys ``cell * 512 + y`` (``y`` in
    0..255): the first key of each cell's run holds its minimum. ``contra = (alpha_low,
    occupied_at, free_at)``: a cell at most ``occupied_at`` aimed brighter, or at least
    ``free_at`` aimed darker, gets ``alpha_low`` instead (one reading against a settled cell).
    """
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
    lo, occ, free = contra
    against = ((n <= occ) & (ymin > n)) | ((n >= free) & (ymin < n))
    g[cells] = eq1(n, ymin, np.where(against, lo, alpha))


def update_map(
    grid: MapArray,
    cell_m: float,
    pose: tuple[float, ...],
    origins_body: FloatArray,
    hits_body: FloatArray,
    alpha: int,
    hole_width_m: float,
    free_ends_body: FloatArray | None = None,
    free_origins_body: FloatArray | None = None,
    alpha_free: int | None = None,
    free_floor: int = 0,
    contra: tuple[int, int, int] | None = None,
) -> None:
    """Integrate rays into ``grid`` in place (eq. (1) along Bresenham rays, hole function).

    Args:
        grid: the uint8 map, updated in place.
        cell_m: cell size [m].
        pose: the body's pose in the map frame (x, y, yaw) [m, m, rad].
        origins_body: ``(N, 2)`` sensor positions of the hit rays, body frame [m].
        hits_body: ``(N, 2)`` hit points, body frame [m].
        alpha: confidence alpha in 0..255 of eq. (1).
        hole_width_m: width of tinySLAM's trough around a hit [m].
        free_ends_body, free_origins_body: optional ``(M, 2)`` no-return rays, body frame [m];
            their cells are all aimed at 255 (free), with ``alpha_free``.
        alpha_free: alpha for no-return rays; default ``alpha // 4`` (tinySLAM's quality/4).
        free_floor: no-return rays leave cells darker than this as they are (0: none).
    """
    half = hole_width_m / 2.0
    n_free = 0
    if free_ends_body is not None and free_origins_body is not None and len(free_ends_body):
        n_free = len(free_ends_body)
    if n_free == 0 and len(hits_body) == 0:
        return
    v = hits_body - origins_body
    r = np.hypot(v[:, 0], v[:, 1])
    r_safe = np.maximum(r, 1e-6)
    ends_body = hits_body + v * (half / r_safe)[:, None]
    if n_free:
        assert free_ends_body is not None and free_origins_body is not None
        ends_body = np.concatenate([free_ends_body, ends_body])
        origins_body = np.concatenate([free_origins_body, origins_body])
    # every ray, free ones first, in one pass: a ray's cells do not depend on the others
    ix, iy, t, mask = _ray_cells(
        grid.shape, cell_m, apply_points_f(pose, origins_body), apply_points_f(pose, ends_body)
    )
    cells = iy * grid.shape[1] + ix
    if n_free:
        a_f = alpha // 4 if alpha_free is None else alpha_free
        flat = cells[:n_free][mask[:n_free]]
        if free_floor > 0:
            flat = flat[grid.reshape(-1)[flat] >= free_floor]
        _apply(grid, flat, np.full(len(flat), FREE, dtype=np.int64), a_f)
    if len(hits_body) == 0:
        return
    t, mask, cells = t[n_free:], mask[n_free:], cells[n_free:]
    front = np.minimum(half, r)[:, None]  # compressed front slope for short ranges
    dt = t - r[:, None]
    prof = np.where(dt < 0.0, -dt / np.maximum(front, 1e-6), dt / half)
    y = np.rint(np.minimum(np.maximum(prof, 0.0), 1.0) * FREE).astype(np.int64)
    _apply(grid, cells[mask], y[mask], alpha, contra)
