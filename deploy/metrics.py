"""Metrics against ground truth, for the monitor: coverage, trajectory error, maps, ICP.

Frames: the world frame is the floor plan's; agent i's map frame has its origin at its start
pose ``starts[i]`` (x axis along the start heading), so a world point p is
``inv(S_i) · p`` in it, with S_i the SE(2) transform of the start pose.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agent.grid import label
from protocol.geometry import in_frame, wrap_angles_atan2
from world.camera import L_M, R_C_M, W_M
from world.geometry import distance_to_walls, segments_cross
from world.worldfile import World

FloatArray = NDArray[np.float64]

BATCH_TICKS = 10  # CoverageTruth: ticks of poses stamped together
#: a connected piece of free space no camera saw counts as an unseen region from this area
#: [m²] (twice the camera footprint's 0.48 m²: no UAV ever looked there)
UNSEEN_REGION_M2 = 1.0


def to_frame(start: FloatArray, poses: FloatArray) -> FloatArray:
    """World poses ``(T, 3)`` (or points ``(T, 2)``) expressed in the frame of pose ``start``."""
    poses = np.asarray(poses, dtype=np.float64)
    out = in_frame(start, poses[:, :2])
    if poses.shape[1] >= 3:
        yaw = wrap_angles_atan2(poses[:, 2] - start[2])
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
        self._seen = np.zeros_like(free.mask)
        self._total = int(free.mask.sum())
        self._reach = r_c + math.hypot(w / 2, l / 2)
        self._pending: list[FloatArray] = []  # the active poses of ticks not yet stamped

    @property
    def seen(self) -> NDArray[np.bool_]:
        """Free cells seen so far ``[row, col]`` (the world's free-space grid)."""
        self.flush()
        return self._seen

    @property
    def fraction(self) -> float:
        return float(self.seen.sum()) / max(self._total, 1)

    def unseen_regions(self, min_m2: float = UNSEEN_REGION_M2) -> tuple[int, float]:
        """The pieces of free space no camera saw (8-connected) of at least ``min_m2``
        [m²]: how many, and their total area [m²]. Free space is reachable from the first
        start, so each is reachable space the swarm left unexplored."""
        unseen = self.world.free.mask & ~self.seen
        labels, count = label(unseen, 8)
        if not count:
            return 0, 0.0
        cells = np.bincount(labels.ravel(), minlength=count + 1)[1:]
        big = cells * self.world.free.cell_m**2 >= min_m2
        return int(big.sum()), float(cells[big].sum()) * self.world.free.cell_m**2

    def update(self, poses: FloatArray, active: NDArray[np.bool_]) -> None:
        """Mark what each active UAV's camera sees at true poses ``(N, 3)`` [world frame].

        The poses of up to ``BATCH_TICKS`` calls are stamped together, when the batch is full
        or `seen` or `fraction` is read: the cells seen are a union, so stamping them later
        gives the same cells, for a fraction of the CPU.
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)[np.asarray(active, dtype=bool)]
        if len(p):
            self._pending.append(p)
        if len(self._pending) >= BATCH_TICKS:
            self.flush()

    def flush(self) -> None:
        """Stamp the poses buffered by `update`."""
        if self._pending:
            p = np.concatenate(self._pending)
            self._pending = []
            self._stamp(p)

    def _stamp(self, p: FloatArray) -> None:
        """Mark what a camera sees at each true pose ``(K, 3)`` [world frame].

        All poses at once: each one's cells not yet seen within its footprint's bounding box,
        gathered from one ``(K, B, B)`` window stack, tested for the footprint and for line of
        sight in one expression each (a loop over the poses takes twice as long).
        """
        free = self.world.free
        h, wdt = free.mask.shape
        cell = free.cell_m
        # per pose in float math, as the footprint test below reads them
        cos = np.array([math.cos(t) for t in p[:, 2]])
        sin = np.array([math.sin(t) for t in p[:, 2]])
        cx = p[:, 0] + self.r_c * cos
        cy = p[:, 1] + self.r_c * sin
        half = math.hypot(self.w / 2, self.l / 2)
        c0 = np.floor((cx - half - free.origin[0]) / cell).astype(np.int64)
        r0 = np.floor((cy - half - free.origin[1]) / cell).astype(np.int64)
        b = math.ceil(2.0 * half / cell) + 2  # cells of the box's side, with a cell to spare
        k = np.arange(b)
        rr = r0[:, None, None] + k[None, :, None]  # (K, B, 1)
        cc = c0[:, None, None] + k[None, None, :]  # (K, 1, B)
        inside_map = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < wdt)
        rc, ccc = np.minimum(np.maximum(rr, 0), h - 1), np.minimum(np.maximum(cc, 0), wdt - 1)
        todo = inside_map & free.mask[rc, ccc] & ~self._seen[rc, ccc]
        u, i, j = np.nonzero(todo)
        if len(u) == 0:
            return
        rows, cols = r0[u] + i, c0[u] + j
        pts = np.stack(
            [free.origin[0] + (cols + 0.5) * cell, free.origin[1] + (rows + 0.5) * cell], axis=1
        )
        dx, dy = pts[:, 0] - cx[u], pts[:, 1] - cy[u]
        c, s = cos[u], sin[u]
        inside = (np.abs(dx * c + dy * s) <= self.w / 2) & (np.abs(-dx * s + dy * c) <= self.l / 2)
        if not inside.any():
            return
        pts, rows, cols, u = pts[inside], rows[inside], cols[inside], u[inside]
        visible = ~segments_cross(self.world.walls, p[u, :2], pts)
        self._seen[rows[visible], cols[visible]] = True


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
    occ = map_cells_world(grid, cell_m, start)
    if len(occ) == 0:
        return None, 0.0
    precision = float(np.mean(distance_to_walls(world.walls, occ) <= 0.2))
    if samples is None:
        samples = wall_samples(world)
    if len(samples) == 0:
        return precision, None
    return precision, float(np.mean(near_any(occ, samples, 0.15)))


def wall_samples(world: World, step_m: float = 0.05) -> FloatArray:
    """Points every ``step_m`` along the walls that face reachable free space."""
    pts = []
    for x1, y1, x2, y2 in world.walls:
        n = max(int(math.hypot(x2 - x1, y2 - y1) / step_m), 1)
        t = (np.arange(n) + 0.5) / n
        pts.append(np.stack([x1 + t * (x2 - x1), y1 + t * (y2 - y1)], axis=1))
    samples = np.concatenate(pts)
    out: FloatArray = samples[near_any(world.free.centres(), samples, 0.15)]
    return out


def near_any(points: FloatArray, queries: FloatArray, radius: float) -> NDArray[np.bool_]:
    """Whether each of ``queries`` ``(Q, 2)`` has one of ``points`` ``(P, 2)`` within
    ``radius`` [m] (Euclidean, inclusive).

    The points are binned in square buckets of side just over ``radius``, so a query's
    neighbours lie in its own bucket or the eight around it: each query meets only those few
    points (all pairs at once, as flat index arrays); it spares the monitor SciPy's import.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    qs = np.asarray(queries, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(qs), dtype=bool)
    if len(pts) == 0 or len(qs) == 0 or not radius >= 0.0:
        return out
    side = float(radius) * (1.0 + 1e-6) + 1e-12  # a point at exactly ``radius`` one bucket away
    lo = np.minimum(pts.min(axis=0), qs.min(axis=0))
    pk = np.floor((pts - lo) / side).astype(np.int64) + 1  # one empty ring of buckets
    qk = np.floor((qs - lo) / side).astype(np.int64) + 1
    width = int(max(pk[:, 0].max(), qk[:, 0].max())) + 2
    key = pk[:, 1] * width + pk[:, 0]
    order = np.argsort(key, kind="stable")
    skey, spts = key[order], pts[order]
    qkey = qk[:, 1] * width + qk[:, 0]
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            todo = np.flatnonzero(~out)
            if todo.size == 0:
                return out
            k = qkey[todo] + dr * width + dc
            first = np.searchsorted(skey, k, side="left")
            cnt = np.searchsorted(skey, k, side="right") - first
            total = int(cnt.sum())
            if total == 0:
                continue
            qi = np.repeat(todo, cnt)
            # the pair's point: its bucket's first point plus its rank within the bucket
            pi = np.repeat(first - np.cumsum(cnt) + cnt, cnt) + np.arange(total)
            d = spts[pi] - qs[qi]
            hit = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) <= radius
            out[qi[hit]] = True
    return out


def true_transform(start_i: FloatArray, start_j: FloatArray) -> FloatArray:
    """The SE(2) transform (x, y, θ) mapping agent j's map frame into agent i's."""
    p = to_frame(start_i, np.asarray(start_j, dtype=np.float64)[None, :])[0]
    return p
