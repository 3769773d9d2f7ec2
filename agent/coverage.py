"""The camera coverage map m: when each cell was last inside some camera footprint.

The map is a ``uint8`` grid on the SLAM map's grid (``m[row, col]``), in the centred cells of
`protocol.geometry.MapFrame` (the agent's map frame [m], origin at the map centre).
A value 0 means never seen; k ∈ 1…255 is the coverage time step k = ⌊t/Δt⌋ at which the
cell was last seen (the paper's landscape of time-stamps, "The camera coverage map").

The camera footprint (paper, "Model") of a pose (x, y, θ) is the rectangle centred at
x_c = x + r_c [cos θ, sin θ], extent w along v1 = [cos θ, sin θ] and l along
v2 = [−sin θ, cos θ]. `footprint_mask` tests the cells of the rectangle's bounding box
(projections onto v1 and v2); the optional occlusion test samples the ray from the UAV to
each footprint cell. Both are C kernels (``agent/csrc/sight.c``) on the ``uint8`` maps; their
numpy reference is ``tests/reference_sight.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

import agent._sight as _kernels
from agent.params import ExplorationParams
from protocol.geometry import MapFrame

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
    ≤ ``occupied_threshold``. The rays are sampled at a quarter-cell spacing.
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
    ``origins[owner]`` (x, y) [m] of each (see `visible_cells`): the kernel
    ``ns_visible_each``.

    Each origin's rays are sampled at ``n`` points, ``n`` set by its farthest cell (a quarter
    cell apart at most); a sample off the map never blocks, and an origin off the map owns
    no cell. An origin with no believed-occupied cell between it and its cells traces no ray
    (none could block).
    """
    rows, cols, owner = cells
    n = int(rows.size)
    ws = _cells(n)
    ws.rows[:n], ws.cols[:n], ws.owner[:n] = rows, cols, owner
    o = np.ascontiguousarray(origins, dtype=np.float64)
    g = np.ascontiguousarray(grid, dtype=np.uint8)
    far = np.empty(len(o))
    _kernels.visible_each(
        g, g.shape[0], cell_m, occupied_threshold, o, len(o), ws.rows, ws.cols, ws.owner,
        ws.keep, n, far,
    )  # fmt: skip
    keep: NDArray[np.bool_] = ws.keep[:n].copy()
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
    every `footprint_mask` at once, each pose's occlusion rays sampled as `visible_cells`
    samples them (the kernel ``ns_stamp``); ``occlusion_grid`` lies on ``m``'s grid.
    """
    if m.dtype != np.uint8 or not m.flags.c_contiguous:
        raise ValueError("the coverage map must be a C-contiguous uint8 grid")
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    value = min(max(int(k), K_MIN), K_MAX)
    size = m.shape[0]
    half_w, half_l, half_diag, side = _camera(p, cell_m)
    K = len(poses)
    ws = _cells(K * side * side)
    grid = None if occlusion_grid is None else np.ascontiguousarray(occlusion_grid, np.uint8)
    _kernels.stamp(
        m, value, size, cell_m, half_w, half_l, half_diag, _centres(poses, p.r_c),
        np.ascontiguousarray(poses[:, :2]), K, grid, p.occupied_threshold,
        ws.rows, ws.cols, ws.owner, ws.keep, np.empty(K),
    )  # fmt: skip


def _footprints_cells(
    frame: MapFrame, poses: FloatArray, p: ExplorationParams
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """The cells whose centre lies in the footprint of each of ``poses`` ``(K, 3)``:
    ``(rows, cols, owner)``, ``owner`` the index of the pose whose footprint holds the cell
    (the kernel ``ns_footprint_cells``).

    Only each rectangle's bounding box (clipped to the map) is tested. A pose with a
    non-finite number has none."""
    half_w, half_l, half_diag, side = _camera(p, frame.cell_m)
    K = len(poses)
    ws = _cells(K * side * side)
    n = _kernels.footprint_cells(
        _centres(poses, p.r_c), K, frame.size, frame.cell_m, half_w, half_l, half_diag,
        ws.rows, ws.cols, ws.owner, ws.keep,
    )  # fmt: skip
    return (
        ws.rows[:n].astype(np.intp),
        ws.cols[:n].astype(np.intp),
        ws.owner[:n].astype(np.intp),
    )


def _centres(poses: FloatArray, r_c: float) -> FloatArray:
    """Per pose the footprint centre x_c (x, y) and the heading's cosine and sine: ``(K, 4)``."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out = np.empty((len(poses), 4))
    out[:, 0] = poses[:, 0] + r_c * c
    out[:, 1] = poses[:, 1] + r_c * s
    out[:, 2] = c
    out[:, 3] = s
    return out


def _camera(p: ExplorationParams, cell_m: float) -> tuple[float, float, float, int]:
    """The footprint's half extents with the inclusion tolerance, its half diagonal [m], and
    the side [cells] no footprint's bounding box exceeds."""
    eps = 1e-9
    half_diag = 0.5 * math.hypot(p.w, p.l)
    return 0.5 * p.w + eps, 0.5 * p.l + eps, half_diag, int(2.0 * half_diag / cell_m) + 3


class _Cells:
    """The kernels' cell buffers: rows, columns, owners (int32) and kept flags."""

    def __init__(self, cap: int) -> None:
        self.cap = cap
        self.rows = np.empty(cap, dtype=np.int32)
        self.cols = np.empty(cap, dtype=np.int32)
        self.owner = np.empty(cap, dtype=np.int32)
        self.keep = np.empty(cap, dtype=bool)


_CELLS = [_Cells(1024)]


def _cells(cap: int) -> _Cells:
    """Buffers for ``cap`` cells, reused from call to call (grown to the largest asked for)."""
    ws = _CELLS[0]
    if ws.cap < cap:
        ws = _CELLS[0] = _Cells(cap)
    return ws
