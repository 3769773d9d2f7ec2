"""The numpy reference of the exploration's sight kernels (``agent/csrc/sight.c``): the tests
check each kernel against it, bit for bit.

- `footprints_cells`: the cells of several camera footprints, every bounding box tested in
  one expression on boxes padded to the widest.
- `visible_each`: the occlusion rays of those cells, all sampled at once as a
  ``(cells, samples)`` index array.
- `stamp_poses`: the two, then the stamp.
- `visible_from`: lines of sight through a mask, all segments sampled at once.
- `within`: the dilation by a disk, one shifted OR per row run of the disk.
- `box_count`: the mask cells in the square around each cell, from one summed-area table
  of the padded mask (two cumulative sums) and four shifted views of it.
- `nearest_occupied`: the nearest believed-occupied cell of a window, one expression.
- `wall_ends`, `extend_wall_ends`: the ends of mapped walls (each occupied cell's disk of
  neighbours gathered at once) and their continuation, all ends a step at a time.
- `plan_snapshot`: the map the planners plan on, in whole-map masks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agent.coverage import K_MAX, K_MIN
from agent.params import ExplorationParams
from agent.traversable import _disk_rows, pad
from protocol.geometry import MapFrame, axis_centre, axis_index

BoolGrid = NDArray[np.bool_]
U8Grid = NDArray[np.uint8]
FloatArray = NDArray[np.float64]
Cells = tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]


def footprints_cells(frame: MapFrame, poses: FloatArray, p: ExplorationParams) -> Cells:
    """The cells whose centre lies in the footprint of each of ``poses`` ``(K, 3)``:
    ``(rows, cols, owner)``, ``owner`` the index of the pose whose footprint holds the cell.
    A pose with a non-finite number has none."""
    size, w, l = frame.size, p.w, p.l  # noqa: E741
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    xc, yc = poses[:, 0] + p.r_c * c, poses[:, 1] + p.r_c * s
    half_diag = 0.5 * math.hypot(w, l)
    box = np.stack(
        [
            axis_index(frame, xc - half_diag),
            axis_index(frame, xc + half_diag) + 1,
            axis_index(frame, yc - half_diag),
            axis_index(frame, yc + half_diag) + 1,
        ]
    )
    box = np.where(np.isfinite(box).all(axis=0), np.clip(box, 0, size), 0).astype(np.intp)
    c0, c1, r0, r1 = box
    some = (c0 < c1) & (r0 < r1)
    empty = np.zeros(0, dtype=np.intp)
    if not some.any():
        return empty, empty, empty
    idx = np.nonzero(some)[0]
    c0, c1, r0, r1 = c0[idx], c1[idx], r0[idx], r1[idx]
    c, s, xc, yc = c[idx, None, None], s[idx, None, None], xc[idx], yc[idx]
    bw, bh = int((c1 - c0).max()), int((r1 - r0).max())
    col = c0[:, None] + np.arange(bw)  # (K, bw)
    row = r0[:, None] + np.arange(bh)  # (K, bh)
    dx = (axis_centre(frame, col) - xc[:, None])[:, None, :]  # (K, 1, bw)
    dy = (axis_centre(frame, row) - yc[:, None])[:, :, None]  # (K, bh, 1)
    a1 = dx * c + dy * s
    a2 = -dx * s + dy * c
    eps = 1e-9
    inside = (np.abs(a1) <= 0.5 * w + eps) & (np.abs(a2) <= 0.5 * l + eps)
    inside &= (col < c1[:, None])[:, None, :] & (row < r1[:, None])[:, :, None]
    kk, rr, cc = np.nonzero(inside)
    return row[kk, rr], col[kk, cc], idx[kk]


def visible_each(
    grid: U8Grid, cell_m: float, origins: FloatArray, cells: Cells, occupied_threshold: int
) -> NDArray[np.bool_]:
    """Which of the ``cells`` ``(rows, cols, owner)`` are in line of sight from the origin
    ``origins[owner]`` (x, y) [m] of each.

    Each origin's rays are sampled at ``n`` points, ``n`` set by its farthest cell (a quarter
    cell apart at most); samples past a ray's own ``n`` never block, nor does a sample off
    the map, in the target cell or in the origin's cell.
    """
    rows, cols, owner = cells
    size = grid.shape[0]
    frame = MapFrame(size, cell_m)
    ox, oy = origins[:, 0], origins[:, 1]
    tx, ty = axis_centre(frame, cols), axis_centre(frame, rows)
    o_x, o_y = ox[owner], oy[owner]
    dist = np.hypot(tx - o_x, ty - o_y)
    far = np.zeros(len(ox))
    np.maximum.at(far, owner, dist)
    n = np.maximum(np.ceil(far / (0.25 * cell_m)), 1.0)  # (origins,) samples per ray
    n_cell = n[owner]
    j = np.arange(int(n.max()), dtype=np.float64)
    f = j[None, :] / n_cell[:, None]  # (cells, S) in [0, 1) up to each ray's n
    px = o_x[:, None] + f * (tx - o_x)[:, None]
    py = o_y[:, None] + f * (ty - o_y)[:, None]
    pc = axis_index(frame, px).astype(np.intp)
    pr = axis_index(frame, py).astype(np.intp)
    # unsigned view: negative indices become huge, so one compare per axis tests both bounds
    inside = (pc.view(np.uintp) < size) & (pr.view(np.uintp) < size)
    flat = pr * size + pc
    occ = grid.reshape(-1).take(flat, mode="clip") <= occupied_threshold
    occ &= inside
    occ &= j[None, :] < n_cell[:, None]
    occ &= flat != (rows * size + cols)[:, None]
    o_r, o_c = axis_index(frame, oy), axis_index(frame, ox)
    o_in = (o_r >= 0) & (o_r < size) & (o_c >= 0) & (o_c < size)  # (false for nan)
    o_cell = (np.where(o_in, o_r, 0) * size + np.where(o_in, o_c, 0)).astype(np.intp)
    o_flat = np.where(o_in, o_cell, -1)[owner]  # -1: no cell (outside samples never block)
    occ &= flat != o_flat[:, None]
    keep: NDArray[np.bool_] = ~occ.any(axis=1)
    return keep


def stamp_poses(
    m: U8Grid,
    poses: FloatArray,
    k: int,
    cell_m: float,
    p: ExplorationParams,
    occlusion_grid: U8Grid | None = None,
) -> None:
    """Stamp time step ``k`` on the (visible) footprint cells of ``poses`` ``(K, 3)``."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    value = np.uint8(min(max(int(k), K_MIN), K_MAX))
    cells = footprints_cells(MapFrame(m.shape[0], cell_m), poses, p)
    rows, cols, _ = cells
    if occlusion_grid is not None and rows.size:
        keep = visible_each(occlusion_grid, cell_m, poses[:, :2], cells, p.occupied_threshold)
        rows, cols = rows[keep], cols[keep]
    m[rows, cols] = value


def visible_from(
    mask: BoolGrid, cell_m: float, p0: Sequence[float] | FloatArray, points: FloatArray
) -> BoolGrid:
    """Line of sight from ``p0`` to each of ``points`` ``(N, 2)`` [m] through ``mask``: every
    sample (quarter-cell spacing) in a ``True`` cell, or in the start or end cell."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    size = mask.shape[0]
    frame = MapFrame(size, cell_m)
    x0, y0 = float(p0[0]), float(p0[1])
    dx, dy = pts[:, 0] - x0, pts[:, 1] - y0
    dist = np.hypot(dx, dy)
    n = max(math.ceil(float(dist.max()) / (0.25 * cell_m)), 1) + 1
    f = np.linspace(0.0, 1.0, n)[None, :]
    pc = axis_index(frame, x0 + f * dx[:, None]).astype(np.intp)
    pr = axis_index(frame, y0 + f * dy[:, None]).astype(np.intp)
    inside = (pc >= 0) & (pc < size) & (pr >= 0) & (pr < size)
    ok = (
        inside
        & mask[np.minimum(np.maximum(pr, 0), size - 1), np.minimum(np.maximum(pc, 0), size - 1)]
    )
    r0, c0 = frame.cell_of(x0, y0)
    ends = ((pr == r0) & (pc == c0)) | ((pr == pr[:, -1:]) & (pc == pc[:, -1:]))
    clear: BoolGrid = (ok | ends).all(axis=1)
    return clear


def within(mask: BoolGrid, radius_m: float, cell_m: float) -> BoolGrid:
    """Cells whose centre lies within ``radius_m`` [m] of the centre of a ``mask`` cell, by
    dilation with the disk of `agent.traversable.within`."""
    reach = max(int(radius_m / cell_m) + 1, 0)
    rows, cols = mask.shape
    padded = pad(np.asarray(mask, dtype=bool), reach)
    half = _disk_rows(radius_m, cell_m, reach)
    wide = [padded]
    for w in range(1, max(half.values(), default=0) + 1):
        cur = wide[-1].copy()
        cur[:, w:] |= padded[:, :-w]
        cur[:, :-w] |= padded[:, w:]
        wide.append(cur)
    out: BoolGrid = np.zeros(mask.shape, dtype=bool)
    for dr, w in half.items():
        out |= wide[w][reach - dr : reach - dr + rows, reach : reach + cols]
    return out


def box_count(mask: BoolGrid, radius: int) -> NDArray[np.int32]:
    """For every cell, how many ``mask`` cells lie in the (2·radius + 1)² square around it,
    off the grid none."""
    n = 2 * radius + 1
    table = np.zeros((mask.shape[0] + n, mask.shape[1] + n), dtype=np.int32)
    table[1:, 1:] = pad(np.asarray(mask, dtype=bool), radius).astype(np.int32).cumsum(0).cumsum(1)
    out: NDArray[np.int32] = table[n:, n:] - table[:-n, n:] - table[n:, :-n] + table[:-n, :-n]
    return out


def nearest_occupied(
    grid: U8Grid,
    cell_m: float,
    uav_xy: Sequence[float] | FloatArray,
    radius_m: float,
    occupied_threshold: int,
) -> tuple[FloatArray, float] | None:
    """`agent.avoidance.map_obstacle`: the nearest cell of value ≤ ``occupied_threshold``
    within ``radius_m`` of the UAV, as (unit vector towards it, distance [m])."""
    size = grid.shape[0]
    frame = MapFrame(size, cell_m)
    ux, uy = float(uav_xy[0]), float(uav_xy[1])
    k = math.ceil(radius_m / cell_m) + 1
    r0, c0 = frame.cell_of(ux, uy)
    rs, re = max(r0 - k, 0), min(r0 + k + 1, size)
    cs, ce = max(c0 - k, 0), min(c0 + k + 1, size)
    if rs >= re or cs >= ce:
        return None
    rr, cc = np.nonzero(grid[rs:re, cs:ce] <= occupied_threshold)
    if rr.size == 0:
        return None
    dx = axis_centre(frame, cc + cs) - ux
    dy = axis_centre(frame, rr + rs) - uy
    d = np.hypot(dx, dy)
    i = int(np.argmin(d))
    if d[i] > radius_m or d[i] < 1e-9:
        return None
    return np.array([dx[i], dy[i]]) / d[i], float(d[i])


def wall_ends(
    occ: BoolGrid, radius: int = 3
) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp]], FloatArray]:
    """The occupied cells at the end of a mapped wall, as ``(rows, cols)``, and per end the
    unit ``(drow, dcol)`` pointing away from the wall's body.

    An end is an occupied cell whose occupied neighbours within ``radius`` cells lie mostly
    to one side: their centroid is more than a cell away; the direction runs from that
    centroid through the end.
    """
    # only occupied cells can be ends: gather each one's disk of neighbours (K, D) at once
    dr, dc = _disk_offsets(radius)
    rows, cols = np.nonzero(occ)
    padded = pad(occ, radius)
    win = padded[rows[:, None] + radius + dr, cols[:, None] + radius + dc].astype(np.float64)
    cnt = win.sum(axis=1)
    vec = np.stack([win @ dr, win @ dc], axis=1) / cnt[:, None]  # the centroid; cnt >= 1
    off = np.hypot(vec[:, 0], vec[:, 1])
    end = (cnt >= 3) & (off > 1.0)
    ahead: FloatArray = -vec[end] / off[end, None]
    return (rows[end], cols[end]), ahead


def _disk_offsets(radius: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The ``(drow, dcol)`` offsets of the cells within ``radius`` cells (row-major order)."""
    hit = _DISKS.get(radius)
    if hit is None:
        r = np.arange(-radius, radius + 1)
        dr, dc = np.meshgrid(r, r, indexing="ij")
        disk = dr * dr + dc * dc <= radius * radius
        hit = (dr[disk], dc[disk])
        for a in hit:
            a.setflags(write=False)  # shared by every call
        _DISKS[radius] = hit
    return hit


_DISKS: dict[int, tuple[NDArray[np.intp], NDArray[np.intp]]] = {}


def extend_wall_ends(
    grid: U8Grid,
    ends: tuple[NDArray[np.intp], NDArray[np.intp]],
    ahead: FloatArray,
    free_threshold: int,
    max_cells: int,
) -> BoolGrid:
    """Cells continuing each wall end straight ahead, up to ``max_cells``, while the map does
    not believe them free (below ``free_threshold``): a wall seen edge-on (a door jamb) maps
    short, its last decimetres grey, and the path through the door otherwise grazes its
    true end. A continuation stops at the first free cell (the door itself) or the map's
    edge. ``ends`` and ``ahead`` as `wall_ends_and_directions` gives them.
    """
    out: BoolGrid = np.zeros(grid.shape, dtype=bool)
    rows, cols = ends
    going = np.ones(len(rows), dtype=bool)
    for k in range(1, max_cells + 1):
        r = np.rint(rows + k * ahead[:, 0]).astype(np.intp)
        c = np.rint(cols + k * ahead[:, 1]).astype(np.intp)
        inside = (r >= 0) & (r < grid.shape[0]) & (c >= 0) & (c < grid.shape[1])
        going &= inside
        going[going] &= grid[r[going], c[going]] < free_threshold
        if not going.any():
            break
        out[r[going], c[going]] = True
    return out


def plan_snapshot(
    grid: U8Grid, bumps: BoolGrid, walls: U8Grid | None, p: ExplorationParams
) -> U8Grid:
    """The map with the bumps as obstacles; the walls remembered (``walls`` updated) and those
    the map holds below ``p.wall_release`` at most ``p.occupied_threshold``."""
    plan: U8Grid = np.where(bumps, np.uint8(0), grid).astype(np.uint8)
    if walls is not None and (p.wall_guard_m > 0.0 or p.wall_release > 0):
        walls[grid <= p.wall_memory_threshold] = 0
        if p.wall_release > 0:
            held = (walls == 0) & (grid < p.wall_release)
            plan[held] = np.minimum(plan[held], np.uint8(p.occupied_threshold))
    return plan
