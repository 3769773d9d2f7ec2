"""The camera coverage map m: when each cell was last inside some camera footprint.

The map is a ``uint8`` grid on the SLAM map's grid (``m[row, col]``), in the centred cells of
`protocol.geometry.MapFrame` (the agent's map frame [m], origin at the map centre).
A value 0 means never seen; k ∈ 1…255 is the coverage time step k = ⌊t/Δt⌋ at which the
cell was last seen (the paper's landscape of time-stamps, "The camera coverage map").

The camera footprint (paper, "Model") of a pose (x, y, θ) is the rectangle centred at
x_c = x + r_c [cos θ, sin θ], extent w along v1 = [cos θ, sin θ] and l along
v2 = [−sin θ, cos θ]. `footprint_mask` tests all cells of the rectangle's bounding box in one
numpy expression (projections onto v1 and v2); the optional occlusion test samples every
ray from the UAV to a footprint cell at once as an (cells × samples) index array.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agent.params import ExplorationParams
from protocol.geometry import MapFrame, axis_centre, axis_index

BoolGrid = NDArray[np.bool_]
U8Grid = NDArray[np.uint8]
FloatArray = NDArray[np.float64]

K_MIN = 1
K_MAX = 255


def new_coverage_map(size: int) -> U8Grid:
    """An all-unseen coverage map of ``size × size`` cells."""
    return np.zeros((size, size), dtype=np.uint8)


def time_step(t_s: float, dt_s: float) -> int:
    """The coverage time step k = ⌊t/Δt⌋ clipped to 1…255.

    Args:
        t_s: mission time [s], ≥ 0.
        dt_s: time step length Δt [s], > 0.
    """
    if dt_s <= 0.0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    return int(min(max(math.floor(t_s / dt_s), K_MIN), K_MAX))


def footprint_mask(
    frame: MapFrame,
    pose: Sequence[float] | FloatArray,
    p: ExplorationParams,
    occlusion_grid: U8Grid | None = None,
) -> BoolGrid:
    """Cells of ``frame`` whose centre lies in the camera footprint of ``pose``.

    Args:
        pose: (x [m], y [m], θ [rad]) in the map frame.
        p: the camera model ``r_c``, ``w``, ``l`` [m] (see module docstring).
        occlusion_grid: optional SLAM grid (0 occupied … 255 free); when given, only cells
            whose straight line from the UAV position (x, y) crosses no cell of value
            ≤ ``p.occupied_threshold`` are kept (the target cell itself may be occupied: a
            wall is seen, not what is behind it).

    Returns:
        ``(size, size)`` bool grid.
    """
    size = frame.size
    mask = np.zeros((size, size), dtype=bool)
    rows, cols, _ = _footprints_cells(frame, np.asarray([pose], dtype=np.float64), p)
    if occlusion_grid is not None and rows.size:
        origin = (float(pose[0]), float(pose[1]))
        keep = _visible(occlusion_grid, frame.cell_m, origin, rows, cols, p.occupied_threshold)
        rows, cols = rows[keep], cols[keep]
    mask[rows, cols] = True
    return mask


def in_footprint(
    point_xy: Sequence[float] | FloatArray,
    pose: Sequence[float] | FloatArray,
    p: ExplorationParams,
) -> bool:
    """Whether map-frame point ``point_xy`` [m] lies in the camera footprint of ``pose``."""
    th = float(pose[2])
    c, s = math.cos(th), math.sin(th)
    dx = float(point_xy[0]) - (float(pose[0]) + p.r_c * c)
    dy = float(point_xy[1]) - (float(pose[1]) + p.r_c * s)
    return abs(dx * c + dy * s) <= 0.5 * p.w and abs(-dx * s + dy * c) <= 0.5 * p.l


def visible_cells(
    grid: U8Grid,
    cell_m: float,
    origin_xy: Sequence[float] | FloatArray,
    mask: BoolGrid,
    occupied_threshold: int,
) -> BoolGrid:
    """Subset of ``mask`` in line of sight from ``origin_xy`` [m] through the SLAM ``grid``.

    A ray from the origin to a cell centre is blocked when a sample strictly before the
    target cell (and outside the origin's own cell) falls in a cell of value
    ≤ ``occupied_threshold``. All rays are sampled at
    once at a quarter-cell spacing ((cells, samples) index arrays).
    """
    rows, cols = np.nonzero(mask)
    out = np.zeros_like(mask)
    if rows.size == 0:
        return out
    keep = _visible(grid, cell_m, origin_xy, rows, cols, occupied_threshold)
    out[rows[keep], cols[keep]] = True
    return out


def _visible(
    grid: U8Grid,
    cell_m: float,
    origin_xy: Sequence[float] | FloatArray,
    rows: NDArray[np.intp],
    cols: NDArray[np.intp],
    occupied_threshold: int,
) -> NDArray[np.bool_]:
    """Which of the (non-empty) cells ``(rows, cols)`` `visible_cells` keeps."""
    origins = np.array([[float(origin_xy[0]), float(origin_xy[1])]])
    owner = np.zeros(rows.size, dtype=np.intp)
    return _visible_each(grid, cell_m, origins, (rows, cols, owner), occupied_threshold)


def _visible_each(
    grid: U8Grid,
    cell_m: float,
    origins: FloatArray,
    cells: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
    occupied_threshold: int,
) -> NDArray[np.bool_]:
    """Which of the ``cells`` ``(rows, cols, owner)`` are in line of sight from the origin
    ``origins[owner]`` (x, y) [m] of each (see `visible_cells`).

    Each origin's rays are sampled at ``n`` points, ``n`` set by its farthest cell (a quarter
    cell apart at most); the rays of all origins go in one ``(cells, max n)`` array, samples
    past a ray's own ``n`` never blocking. Samples are compared by flat cell index
    ``row * size + col``; a sample outside the map (where flat indices would alias other
    cells) never blocks, and an origin outside the map owns no cell.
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
    # Samples in the target cell itself or in the origin's cell never block.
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
    """Stamp the footprints of several poses ``(K, 3)`` (x, y, θ), already in this map frame.

    Used for the agent itself (K = 1) and for the other agents, whose received poses the
    caller has carried into this agent's frame through the transform chain. The cells of
    every `footprint_mask` at once: all K bounding boxes in one array, all rays of the
    occlusion test in another (each pose's rays sampled as `visible_cells` samples them).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    value = np.uint8(min(max(int(k), K_MIN), K_MAX))
    cells = _footprints_cells(MapFrame(m.shape[0], cell_m), poses, p)
    rows, cols, _ = cells
    if occlusion_grid is not None and rows.size:
        keep = _visible_each(occlusion_grid, cell_m, poses[:, :2], cells, p.occupied_threshold)
        rows, cols = rows[keep], cols[keep]
    m[rows, cols] = value


def _footprints_cells(
    frame: MapFrame, poses: FloatArray, p: ExplorationParams
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """The cells whose centre lies in the footprint of each of ``poses`` ``(K, 3)``:
    ``(rows, cols, owner)``, ``owner`` the index of the pose whose footprint holds the cell.

    Only each rectangle's bounding box (clipped to the map) is tested, all K boxes in one
    expression on boxes padded to the widest. A pose with a non-finite number has none."""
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
    # clipped to the map (a box off it is then empty), non-finite ones emptied before the cast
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
