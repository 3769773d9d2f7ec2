"""How to get to a camera point through known free space: the path, and where to steer.

Grids and points as in `agent.traversable` (map frame, metres, `protocol.geometry.MapFrame`
cells). A path is Dijkstra on the 8-connected traversable grid (`agent.grid.path_lengths`,
a wavefront at a time), then line-of-sight string pulling. Line of sight samples a segment
at a quarter-cell spacing against a bool mask (a C kernel, ``agent/csrc/sight.c``). Near a
thin line of grey cells (`agent.traversable.near_grey`) a step costs ``grey_cost`` times its
length and the sight lines of the string pulling and of the steering keep out.
"""

from __future__ import annotations

import math

import numpy as np

import agent._sight as _sight
from agent.grid import descend, path_lengths
from agent.params import ExplorationParams
from agent.traversable import (
    XY,
    BoolGrid,
    FloatArray,
    U8Grid,
    grid_key,
    memo_get,
    memo_put,
    near_grey,
    snap_to_mask,
    traversable_mask,
)
from protocol.geometry import MapFrame, axis_centre


def distance_field(trav: BoolGrid, cell_m: float, start_rc: tuple[int, int]) -> FloatArray:
    """Shortest 8-connected path length [m] from traversable cell ``start_rc`` to every cell
    (``inf`` where unreachable); see `agent.grid.path_lengths`. Memoised: the target choice
    and the path search from the same cell in one tick."""
    key = ("dist", grid_key(trav), cell_m, int(start_rc[0]), int(start_rc[1]))
    hit = memo_get(key)
    if isinstance(hit, np.ndarray):
        return hit.copy()
    dist: FloatArray = path_lengths(trav, (int(start_rc[0]), int(start_rc[1]))) * cell_m
    memo_put(key, dist.copy())
    return dist


# --------------------------------------------------------------------------- line of sight


def visible_from(mask: BoolGrid, cell_m: float, p0: XY, points: FloatArray) -> BoolGrid:
    """Line of sight from ``p0`` to each of ``points`` ``(N, 2)`` [m] through ``mask``.

    A segment is clear when every sample lies in a ``True`` cell, except samples in the
    start or end cell, which never block. Outside the map blocks. Every segment is sampled
    at the same number of points, a quarter cell apart on the longest (the kernel
    ``ns_visible_from``; its numpy reference is ``tests/reference_sight.py``).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    n = pts.shape[0]
    clear: BoolGrid = np.empty(n, dtype=bool)
    if n:
        m = np.ascontiguousarray(mask, dtype=bool)
        _sight.visible_from(m, m.shape[0], cell_m, float(p0[0]), float(p0[1]), pts, n, clear)
    return clear


def line_of_sight(mask: BoolGrid, cell_m: float, p0: XY, p1: XY) -> bool:
    """Whether the segment ``p0 → p1`` [m] stays in ``mask`` (see `visible_from`)."""
    end = np.array([[float(p1[0]), float(p1[1])]])
    return bool(visible_from(mask, cell_m, p0, end)[0])


def _string_pull(path: FloatArray, mask: BoolGrid, cell_m: float) -> FloatArray:
    """Keep only the vertices needed so consecutive kept vertices see each other."""
    out = [path[0]]
    i = 0
    n = len(path)
    while i < n - 1:
        vis = visible_from(mask, cell_m, path[i], path[i + 1 :])
        # the farthest visible vertex; the immediate neighbour is always kept as fallback
        j = i + 1 + (int(np.nonzero(vis)[0].max()) if vis.any() else 0)
        out.append(path[j])
        i = j
    return np.asarray(out)


# --------------------------------------------------------------------------- paths


def plan_path(
    grid: U8Grid,
    cell_m: float,
    start_xy: XY,
    goal_xy: XY,
    p: ExplorationParams,
    simplify: bool = True,
) -> FloatArray | None:
    """Shortest path [m] through traversable space from ``start_xy`` to ``goal_xy``.

    Start and goal are snapped onto the traversable set (within ``p.snap_m``); the path is
    Dijkstra on the 8-connected grid, then string-pulled by line of sight when ``simplify``.
    A step into a cell near a thin grey cell (`near_grey`) costs ``p.grey_cost`` times its
    length (when above 1), and the string pulling keeps out of those cells: a soft clearance
    from a jamb the map holds grey (the path may still pass through them, as through a door
    narrower than twice the clearance). That search stops once the goal is settled.

    Returns:
        ``(N, 2)`` waypoints, the first ``start_xy`` and the last ``goal_xy``; ``None`` when
        start or goal cannot be snapped or no path joins them.
    """
    trav = traversable_mask(grid, cell_m, p)
    s = snap_to_mask(trav, start_xy, cell_m, p.snap_m)
    g = snap_to_mask(trav, goal_xy, cell_m, p.snap_m)
    if s is None or g is None:
        return None
    near = near_grey(grid, trav, cell_m, p)
    sight, weights = trav, None
    if near.any():
        sight = trav & ~near
        if p.grey_cost > 1.0:
            weights = np.where(near, p.grey_cost, 1.0)
    if weights is None:
        dist = distance_field(trav, cell_m, s)
    else:
        # only the goal's length is wanted: the search ends once it is settled
        dist = path_lengths(trav, (int(s[0]), int(s[1])), weights, (int(g[0]), int(g[1]))) * cell_m
    back = descend(trav, dist, g, cell_m, weights)
    if not back:
        return None
    frame = MapFrame(trav.shape[0], cell_m)
    rc = np.asarray(back[::-1])
    cells = np.stack([axis_centre(frame, rc[:, 1]), axis_centre(frame, rc[:, 0])], axis=1)
    path = np.vstack([np.asarray(start_xy, dtype=np.float64)[None, :2], cells])
    path = np.vstack([path, np.asarray(goal_xy, dtype=np.float64)[None, :2]])
    if simplify:
        # the legs to the real start and goal may leave the traversable set: pull inside only
        inner = _string_pull(path[1:-1], sight, cell_m)
        path = np.vstack([path[:1], inner, path[-1:]])
    return path


def next_waypoint(path: FloatArray, mask: BoolGrid, cell_m: float, pos_xy: XY) -> FloatArray:
    """The farthest vertex of ``path`` visible from ``pos_xy`` through ``mask``, or the
    second vertex (the snapped start) when none is visible.

    A vertex within a cell of the UAV is reached and the next one is taken instead: the
    snapped start is often a centimetre or two from the UAV, and a bearing to it is noise.
    """
    vis = visible_from(mask, cell_m, pos_xy, path[1:])
    i = 1 + (int(np.nonzero(vis)[0].max()) if vis.any() else 0)
    i = min(i, len(path) - 1)
    px, py = float(pos_xy[0]), float(pos_xy[1])
    while i < len(path) - 1 and math.hypot(path[i, 0] - px, path[i, 1] - py) <= cell_m:
        i += 1
    out: FloatArray = path[i]
    return out


def steer_point(
    grid: U8Grid,
    cell_m: float,
    uav_xy: XY,
    target_xy: XY,
    path: FloatArray | None,
    p: ExplorationParams,
) -> tuple[float, float]:
    """The point to hand the control law as its desired camera point.

    The target itself when it is in line of sight (the body's leg up to where the camera
    would reach the target stays traversable, and the rest is not through a believed wall);
    otherwise the farthest visible vertex W of ``path``, pushed r_c beyond W along the
    body's bearing to W, so that the *body* (not the camera, which runs r_c ahead) passes
    through W and sees the next vertex. Without a path, the target. The body's lines of
    sight keep out of the cells near thin grey ones (`near_grey`), as `plan_path`'s string
    pulling does.
    """
    r_c = p.r_c
    tx, ty = float(target_xy[0]), float(target_xy[1])
    ux, uy = float(uav_xy[0]), float(uav_xy[1])
    trav, clear = _sight_masks(grid, cell_m, p)
    d = math.hypot(tx - ux, ty - uy)
    stop = max(d - r_c, 0.0)
    sx, sy = (ux + (tx - ux) * stop / d, uy + (ty - uy) * stop / d) if d > 0 else (ux, uy)
    if line_of_sight(trav, cell_m, (ux, uy), (sx, sy)) and line_of_sight(
        clear, cell_m, (ux, uy), (tx, ty)
    ):
        return tx, ty
    if path is None or len(path) < 2:
        return tx, ty
    wp = next_waypoint(path, trav, cell_m, (ux, uy))
    gx, gy = float(path[-1, 0]), float(path[-1, 1])
    # np.allclose(wp, path[-1]) (its tolerances), without its overhead on a hot path
    if abs(float(wp[0]) - gx) <= 1e-8 + 1e-5 * abs(gx) and abs(
        float(wp[1]) - gy
    ) <= 1e-8 + 1e-5 * abs(gy):
        return tx, ty
    bx, by = float(wp[0]) - ux, float(wp[1]) - uy
    b = math.hypot(bx, by)
    if b < 1e-9:
        return float(wp[0]), float(wp[1])
    return float(wp[0]) + r_c * bx / b, float(wp[1]) + r_c * by / b


def _sight_masks(grid: U8Grid, cell_m: float, p: ExplorationParams) -> tuple[BoolGrid, BoolGrid]:
    """`steer_point`'s two masks: the traversable cells away from thin grey ones (the body's
    sight lines) and the cells not believed occupied; memoised on the map (read-only)."""
    key = (
        "sight", grid_key(grid), cell_m, p.free_threshold, p.occupied_threshold, p.inflate_m,
        p.grey_clear_m,
    )  # fmt: skip
    hit = memo_get(key)
    if isinstance(hit, tuple):
        return hit
    trav = traversable_mask(grid, cell_m, p)
    near = near_grey(grid, trav, cell_m, p)
    if near.any():
        trav = trav & ~near
    clear = grid > p.occupied_threshold
    trav.setflags(write=False)
    clear.setflags(write=False)
    memo_put(key, (trav, clear))
    return trav, clear
