"""Metrics against ground truth, for the monitor: coverage, trajectory error, maps, ICP.

Frames: the world frame is the floor plan's; agent i's map frame has its origin at its start
pose ``starts[i]`` (x axis along the start heading), so a world point p is
``inv(S_i) · p`` in it, with S_i the SE(2) transform of the start pose.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from world.camera import L_M, R_C_M, W_M
from world.geometry import distance_to_walls, segments_cross
from world.worldfile import World

FloatArray = NDArray[np.float64]


def to_frame(start: FloatArray, poses: FloatArray) -> FloatArray:
    """World poses ``(T, 3)`` (or points ``(T, 2)``) expressed in the frame of pose ``start``."""
    poses = np.asarray(poses, dtype=np.float64)
    c, s = math.cos(start[2]), math.sin(start[2])
    d = poses[:, :2] - start[:2]
    out = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
    if poses.shape[1] >= 3:
        yaw = np.arctan2(np.sin(poses[:, 2] - start[2]), np.cos(poses[:, 2] - start[2]))
        out = np.concatenate([out, yaw[:, None]], axis=1)
    return out


def from_frame(start: FloatArray, points: FloatArray) -> FloatArray:
    """Points ``(K, 2)`` in the frame of pose ``start`` expressed in the world frame."""
    c, s = math.cos(start[2]), math.sin(start[2])
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return np.stack([c * p[:, 0] - s * p[:, 1] + start[0], s * p[:, 0] + c * p[:, 1] + start[1]], 1)


class CoverageTruth:
    """Ground-truth camera coverage: free 10 cm cells seen inside a footprint, in line of sight."""

    def __init__(
        self,
        world: World,
        r_c: float = R_C_M,
        w: float = W_M,
        l: float = L_M,  # noqa: E741
    ) -> None:
        self.world = world
        self.r_c, self.w, self.l = r_c, w, l
        free = world.free
        self.seen = np.zeros_like(free.mask)
        self._total = int(free.mask.sum())
        self._reach = r_c + math.hypot(w / 2, l / 2)

    @property
    def fraction(self) -> float:
        return float(self.seen.sum()) / max(self._total, 1)

    def update(self, poses: FloatArray, active: NDArray[np.bool_]) -> None:
        """Mark what each active UAV's camera sees at true poses ``(N, 3)`` [world frame]."""
        free = self.world.free
        h, wdt = free.mask.shape
        cell = free.cell_m
        for pose, on in zip(poses, active, strict=True):
            if not on:
                continue
            cx = pose[0] + self.r_c * math.cos(pose[2])
            cy = pose[1] + self.r_c * math.sin(pose[2])
            half = math.hypot(self.w / 2, self.l / 2)
            c0 = max(int((cx - half - free.origin[0]) / cell), 0)
            c1 = min(int((cx + half - free.origin[0]) / cell) + 1, wdt)
            r0 = max(int((cy - half - free.origin[1]) / cell), 0)
            r1 = min(int((cy + half - free.origin[1]) / cell) + 1, h)
            if c0 >= c1 or r0 >= r1:
                continue
            sub = free.mask[r0:r1, c0:c1] & ~self.seen[r0:r1, c0:c1]
            rows, cols = np.nonzero(sub)
            if len(rows) == 0:
                continue
            pts = np.stack(
                [
                    free.origin[0] + (cols + c0 + 0.5) * cell,
                    free.origin[1] + (rows + r0 + 0.5) * cell,
                ],
                axis=1,
            )
            c, s = math.cos(pose[2]), math.sin(pose[2])
            d = pts - (cx, cy)
            inside = (np.abs(d[:, 0] * c + d[:, 1] * s) <= self.w / 2) & (
                np.abs(-d[:, 0] * s + d[:, 1] * c) <= self.l / 2
            )
            if not inside.any():
                continue
            pts, rows, cols = pts[inside], rows[inside], cols[inside]
            origin = np.repeat(pose[None, :2], len(pts), axis=0)
            visible = ~segments_cross(self.world.walls, origin, pts)
            self.seen[rows[visible] + r0, cols[visible] + c0] = True


def rmse(errors_xy: FloatArray) -> float | None:
    """Root-mean-square of position errors ``(T, 2)`` [m]; None when empty."""
    if len(errors_xy) == 0:
        return None
    return float(np.sqrt(np.mean(np.sum(np.square(errors_xy), axis=1))))


def map_cells_world(
    grid: NDArray[np.uint8], cell_m: float, start: FloatArray, occupied_below: int = 90
) -> FloatArray:
    """World coordinates ``(K, 2)`` of a map's occupied cells (value < ``occupied_below``).

    Map convention: ``grid[row, col]``; the cell centre in the agent's map frame is
    ``((col − S/2 + 0.5) cell_m, (row − S/2 + 0.5) cell_m)``.
    """
    size = grid.shape[0]
    rows, cols = np.nonzero(grid < occupied_below)
    local = np.stack([(cols - size / 2 + 0.5) * cell_m, (rows - size / 2 + 0.5) * cell_m], axis=1)
    return from_frame(start, local)


def map_scores(
    world: World,
    grid: NDArray[np.uint8],
    cell_m: float,
    start: FloatArray,
    samples: FloatArray | None = None,
) -> tuple[float | None, float | None]:
    """``(map_precision, map_wall_coverage)`` of an agent's SLAM map.

    precision: share of its occupied cells within 0.2 m of a true wall.
    wall coverage: share of the true reachable wall length (walls sampled every 5 cm, kept when
    within 0.15 m of free space) that has an occupied cell within 0.15 m.
    ``samples``: `wall_samples` of ``world``, when the caller scores many maps of one world.
    """
    from scipy.spatial import cKDTree  # scipy costs ~0.5 s to import: only when scoring maps

    occ = map_cells_world(grid, cell_m, start)
    if len(occ) == 0:
        return None, 0.0
    precision = float(np.mean(distance_to_walls(world.walls, occ) <= 0.2))
    if samples is None:
        samples = wall_samples(world)
    if len(samples) == 0:
        return precision, None
    d, _ = cKDTree(occ).query(samples, k=1)
    return precision, float(np.mean(d <= 0.15))


def wall_samples(world: World, step_m: float = 0.05) -> FloatArray:
    """Points every ``step_m`` along the walls that face reachable free space."""
    pts = []
    for x1, y1, x2, y2 in world.walls:
        n = max(int(math.hypot(x2 - x1, y2 - y1) / step_m), 1)
        t = (np.arange(n) + 0.5) / n
        pts.append(np.stack([x1 + t * (x2 - x1), y1 + t * (y2 - y1)], axis=1))
    samples = np.concatenate(pts)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(world.free.centres()).query(samples, k=1)
    out: FloatArray = samples[d <= 0.15]
    return out


def true_transform(start_i: FloatArray, start_j: FloatArray) -> FloatArray:
    """The SE(2) transform (x, y, θ) mapping agent j's map frame into agent i's."""
    p = to_frame(start_i, np.asarray(start_j, dtype=np.float64)[None, :])[0]
    return p


def transform_error(est: FloatArray, truth: FloatArray) -> tuple[float, float]:
    """(translation error [m], rotation error [deg]) between two (x, y, θ) transforms."""
    dt = float(math.hypot(est[0] - truth[0], est[1] - truth[1]))
    dr = math.degrees(abs(math.atan2(math.sin(est[2] - truth[2]), math.cos(est[2] - truth[2]))))
    return dt, dr
