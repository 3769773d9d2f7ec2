"""The SLAM's 8-bit occupancy map and its update: tinySLAM's eq. (1) along Bresenham rays.

The map is ``uint8``: 0 occupied, 255 free, 127 unknown (the paper's representation), on the
centred grid of :class:`protocol.geometry.MapFrame`: cell ``grid[iy, ix]`` covers
``x in [(ix - W/2) c, (ix + 1 - W/2) c)`` and likewise for y, ``c = cell_m``, metres in the
map frame.

:func:`update_map` applies the paper's eq. (1) ``n <- ((255 - a) n + a y) // 255`` in integer
arithmetic along integer-DDA (Bresenham) rays, all rays of a scan at once: a padded
``(rays, cells)`` index array plus a mask. ``y`` follows tinySLAM's hole function: free (255)
up to ``hole/2`` before the hit, then a V-shaped trough reaching 0 at the hit and rising back
to 255 ``hole/2`` behind it. A cell touched by several rays of one scan is updated once, with
the darkest ``y``. Ranges shorter than ``hole/2`` are kept: the front half of the trough is
compressed to fit between the sensor and the hit, so the sensor's own cell stays free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import apply_points_f

FloatArray = NDArray[np.float64]
MapArray = NDArray[np.uint8]

FREE = 255
UNKNOWN = 127


class Rays(NamedTuple):
    """``(N, 2)`` ray origins (the sensors) and ends, in the body frame [m]."""

    origins: FloatArray
    ends: FloatArray


class Contra(NamedTuple):
    """A hit ray aiming a settled wall (a cell at most ``occupied_at``) brighter updates it
    with ``alpha`` instead of the full alpha: one reading against a settled cell."""

    alpha: int
    occupied_at: int


@dataclass(frozen=True)
class MapUpdate:
    """How rays change the map.

    ``alpha``: eq. (1)'s confidence (0..255) for hit rays; no-return rays clear with
    ``alpha // 4`` (tinySLAM's quality / 4). ``hole_width_m``: the width of the trough around a
    hit [m]. ``free_floor``: no-return rays leave cells darker than this as they are (0: none).
    ``contra``: the lower alpha against settled walls (None: none).
    """

    alpha: int
    hole_width_m: float
    free_floor: int
    contra: Contra | None


def new_map(size: int) -> MapArray:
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
    contra: Contra | None = None,
) -> None:
    """Eq. (1) once per distinct cell of ``flat``, with the darkest ``y`` aimed at it.

    The darkest ``y`` per cell comes from one sort of the keys ``cell * 512 + y`` (``y`` in
    0..255): the first key of each cell's run holds its minimum.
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
    against = (n <= contra.occupied_at) & (ymin > n)
    g[cells] = eq1(n, ymin, np.where(against, contra.alpha, alpha))


def _hole_profile(t: FloatArray, r: FloatArray, half: float) -> NDArray[np.int64]:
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
    """Integrate rays into ``grid`` in place (eq. (1) along Bresenham rays, hole function).

    ``pose``: the body's pose in the map frame (x [m], y [m], yaw [rad]); ``hits``: the rays
    that returned, ending at their hit points; ``free``: no-return rays, their cells all
    aimed at 255 (free). Hit rays are drawn ``hole/2`` beyond the hit, for the trough's far
    half.
    """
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
    # every ray, free ones first, in one pass: a ray's cells do not depend on the others
    ix, iy, t, mask = _ray_cells(
        grid.shape, cell_m, apply_points_f(pose, origins_body), apply_points_f(pose, ends_body)
    )
    cells = iy * grid.shape[1] + ix
    if n_free:
        flat = cells[:n_free][mask[:n_free]]
        if params.free_floor > 0:
            flat = flat[grid.reshape(-1)[flat] >= params.free_floor]
        _apply(grid, flat, np.full(len(flat), FREE, dtype=np.int64), params.alpha // 4)
    if len(hits_body) == 0:
        return
    t, mask, cells = t[n_free:], mask[n_free:], cells[n_free:]
    y = _hole_profile(t, r, half)
    _apply(grid, cells[mask], y[mask], params.alpha, params.contra)
