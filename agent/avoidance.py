"""Collision avoidance, and the body-frame hover setpoint of one tick.

The exploration law's world-frame command (`agent.control`) is kept off walls and other
agents (paper, "Collision avoidance"): each of the four horizontal LRFs closer than
``lrf_threshold_m`` stops motion toward it and pushes away; so does the nearest cell the
SLAM map believes occupied (a virtual fifth beam, for the corners between the real ones);
other agents push through a potential field. The result is rotated into the body frame.

Frames and units: poses and points in the agent's SLAM map frame [m, rad]; body-frame
velocities [m/s] along the UAV's heading (vx, forward) and to its left (vy); yaw rates
[rad/s], CCW positive. The output is a hover setpoint (vx, vy, yaw_rate) — note cflib's
``send_hover_setpoint`` takes its yaw rate in deg/s, so a bridge converts. The gains and
thresholds are those of `agent.params.ExplorationParams`.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import agent._sight as _sight
from agent.control import XY, FloatArray, apply_yaw_mode, exploration_command_one, saturate_norm
from agent.params import ExplorationParams
from protocol.geometry import MapFrame

#: Body-frame unit vectors of the four horizontal LRFs: front, back, left, right.
LRF_DIRS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def lrf_avoidance(ranges_m: ArrayLike, threshold_m: float, gain: float) -> FloatArray:
    """Body-frame push [m/s] away from every LRF return closer than ``threshold_m``.

    Args:
        ranges_m: ``(4,)`` front, back, left, right ranges [m]; ``inf``/``nan`` = no return.
        threshold_m: distance below which the UAV moves away (paper, "Collision avoidance").
        gain: push speed per metre of intrusion [1/s].

    Returns:
        ``(2,)`` (vx, vy): Σ −dir · gain · (threshold − range) over intruding beams.
    """
    r = np.asarray(ranges_m, dtype=np.float64).reshape(4)
    r = np.where(np.isfinite(r), r, np.inf)
    intr = np.maximum(threshold_m - r, 0.0)
    push: FloatArray = -(gain * intr) @ LRF_DIRS
    return push


def map_obstacle(
    grid: NDArray[np.uint8],
    cell_m: float,
    uav_xy: XY,
    radius_m: float,
    occupied_threshold: int,
) -> tuple[FloatArray, float] | None:
    """The nearest cell the SLAM map believes occupied (value ≤ ``occupied_threshold``)
    within ``radius_m`` of the UAV.

    The four LRFs miss wall ends and corners between their beams; the map does not. Returns
    (world unit vector from the UAV towards that cell centre, distance [m]), or ``None``.
    The search over the cells of the ``radius_m`` window is the kernel ``ns_nearest_occupied``.
    """
    size = grid.shape[0]
    frame = MapFrame(size, cell_m)
    ux, uy = float(uav_xy[0]), float(uav_xy[1])
    k = math.ceil(radius_m / cell_m) + 1
    r0, c0 = frame.cell_of(ux, uy)
    rs, re = max(r0 - k, 0), min(r0 + k + 1, size)
    cs, ce = max(c0 - k, 0), min(c0 + k + 1, size)
    if rs >= re or cs >= ce:
        return None
    g = np.ascontiguousarray(grid, dtype=np.uint8)
    hit = _sight.nearest_occupied(g, size, cell_m, ux, uy, (rs, re, cs, ce), occupied_threshold)
    if hit is None:
        return None
    dx, dy, d = hit
    if d > radius_m or d < 1e-9:
        return None
    return np.array([dx, dy]) / d, d


def agent_repulsion(own_xy: XY, others_xy: ArrayLike, p: ExplorationParams) -> FloatArray:
    """World-frame push [m/s] away from other agents closer than ``p.agent_radius_m``.

    Potential field: each neighbour at distance d < radius pushes with speed
    ``p.agent_gain``·(radius − d) along the unit vector from it to us, plus ``p.agent_swirl``
    times that push turned +90° (every agent turns the same way, which breaks head-on
    deadlocks). A neighbour at exactly our position pushes along +x. ``others_xy``: ``(K, 2)``
    in our map frame; float math over the (few) neighbours.
    """
    o = np.asarray(others_xy, dtype=np.float64).reshape(-1, 2)
    if o.shape[0] == 0:
        return np.zeros(2)
    radius, gain, swirl = p.agent_radius_m, p.agent_gain, p.agent_swirl
    x, y = float(own_xy[0]), float(own_xy[1])
    rx = ry = 0.0
    if len(o) > 8:  # a neighbour a radius or more away along an axis adds exactly nothing
        o = o[(np.abs(x - o[:, 0]) < radius) & (np.abs(y - o[:, 1]) < radius)]
    for ox, oy in o.tolist():
        dx, dy = x - ox, y - oy
        d = math.sqrt(dx * dx + dy * dy)
        ux, uy = (dx / d, dy / d) if d > 1e-9 else (1.0, 0.0)
        mag = gain * max(radius - d, 0.0)
        rx, ry = rx + mag * ux, ry + mag * uy
    return np.array([rx + swirl * -ry, ry + swirl * rx])


#: a beam closer than this [m] stops any setpoint's motion toward it (`guard_setpoint`) ...
GUARD_M = 0.2
#: ... and so does another agent closer than this [m] (contact at 0.15 m)
GUARD_UAV_M = 0.3


def guard_setpoint(
    cmd: tuple[float, float, float],
    ranges_m: ArrayLike,
    pose: XY | None = None,
    others_xy: ArrayLike = (),
) -> tuple[float, float, float]:
    """``cmd`` (body frame) without its motion toward a beam closer than `GUARD_M`, or toward
    another agent (``others_xy``, map frame, with this UAV's ``pose``) closer than
    `GUARD_UAV_M`.

    The last word on every setpoint, the escapes' too (those are not filtered by
    `combine_commands`): a Crazyflie keeps a setpoint 0.5 s when no new one comes (a slow
    computer), and at 0.3 m/s that is 0.15 m, so what is that close must not be closed in on
    (the world refuses moves within 5 cm of a wall; two UAVs touch within 0.15 m)."""
    vx, vy, w = cmd
    r = [float(x) for x in np.asarray(ranges_m, dtype=np.float64).reshape(4)]
    near = [math.isfinite(x) and x < GUARD_M for x in r]
    if (near[0] and vx > 0.0) or (near[1] and vx < 0.0):
        vx = 0.0
    if (near[2] and vy > 0.0) or (near[3] and vy < 0.0):
        vy = 0.0
    o = np.asarray(others_xy, dtype=np.float64).reshape(-1, 2)
    if pose is None or not len(o):
        return vx, vy, w
    x, y = float(pose[0]), float(pose[1])
    if len(o) > 8:  # one `GUARD_UAV_M` or more away along an axis is no nearer in a line
        o = o[(np.abs(o[:, 0] - x) < GUARD_UAV_M) & (np.abs(o[:, 1] - y) < GUARD_UAV_M)]
    for ox, oy in o.tolist():
        d = math.hypot(ox - x, oy - y)
        if 1e-9 < d < GUARD_UAV_M:
            ux, uy = world_to_body(((ox - pose[0]) / d, (oy - pose[1]) / d), float(pose[2]))
            toward = vx * ux + vy * uy
            if toward > 0.0:
                vx, vy = vx - toward * ux, vy - toward * uy
    return vx, vy, w


def rssi_hold(
    uav: int, near: Collection[int], placed: Collection[int], held_s: float, lower_max_s: float
) -> bool:
    """Whether agent ``uav`` holds (turns in place) for a neighbour its radio says is near but
    it has not placed, so cannot keep clear of: both hold, and aligning while they turn
    places them; yielding by id, one of lower id than its neighbour holds for the first
    ``lower_max_s`` of the time it is near (``held_s`` so far), then flies on (both holding
    for good would wait for each other)."""
    unplaced = [j for j in near if j not in placed]
    if any(j < uav for j in unplaced):
        return True
    return bool(unplaced) and held_s < lower_max_s


def world_to_body(v_world: ArrayLike, theta: float) -> FloatArray:
    """Rotate a world-frame vector ``(2,)`` into the body frame of heading ``theta`` [rad]."""
    v = np.asarray(v_world, dtype=np.float64)
    c, s = math.cos(theta), math.sin(theta)
    out: FloatArray = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])
    return out


@dataclass(frozen=True)
class Obstacles:
    """What one tick's command is kept away from (see `combine_commands`)."""

    #: ``(4,)`` front, back, left, right LRF ranges [m]; ``inf``/``nan``: no return
    ranges_m: ArrayLike
    #: world-frame push from the other agents (`agent_repulsion`) [m/s]
    repulsion_world: ArrayLike | None = None
    #: the nearest believed-occupied map cell (`map_obstacle`)
    map_wall: tuple[FloatArray, float] | None = None


def combine_commands(
    u_world: ArrayLike,
    u_theta: float,
    theta: float,
    obstacles: Obstacles,
    p: ExplorationParams,
) -> tuple[float, float, float]:
    """The hover setpoint (vx [m/s], vy [m/s], yaw_rate [rad/s]) in the body frame.

    1. body velocity = R(−θ)(u + repulsion);
    2. for each LRF beam closer than ``p.lrf_threshold_m``, and for the map wall when it is
       that close (treated as a virtual beam), drop the velocity component toward it;
    3. add the push `lrf_avoidance` (gain ``p.lrf_gain``) away from those beams and that cell;
    4. saturate ‖(vx, vy)‖ ≤ S_x and |yaw_rate| ≤ S_θ.
    """
    threshold, gain, wall = p.lrf_threshold_m, p.lrf_gain, obstacles.map_wall
    if wall is None or wall[1] >= threshold:
        # the usual tick (no map cell within the threshold): the same formulas in float math
        return _combine_one(u_world, u_theta, theta, obstacles, p)
    v = np.asarray(u_world, dtype=np.float64).reshape(2)
    if obstacles.repulsion_world is not None:
        v = v + np.asarray(obstacles.repulsion_world, dtype=np.float64).reshape(2)
    vb = world_to_body(v, theta)
    r = np.asarray(obstacles.ranges_m, dtype=np.float64).reshape(4)
    close = np.isfinite(r) & (r < threshold)
    for k in np.nonzero(close)[0]:
        toward = float(vb @ LRF_DIRS[k])
        if toward > 0.0:
            vb = vb - toward * LRF_DIRS[k]
    vb = vb + lrf_avoidance(r, threshold, gain)
    dir_b = world_to_body(wall[0], theta)
    toward = float(vb @ dir_b)
    if toward > 0.0:
        vb = vb - toward * dir_b
    vb = vb - gain * (threshold - wall[1]) * dir_b
    vb = saturate_norm(vb, p.s_x)
    return float(vb[0]), float(vb[1]), float(np.minimum(np.maximum(u_theta, -p.s_theta), p.s_theta))


def _combine_one(
    u_world: ArrayLike,
    u_theta: float,
    theta: float,
    obstacles: Obstacles,
    p: ExplorationParams,
) -> tuple[float, float, float]:
    """`combine_commands` without a map wall, term by term in floats (the same numbers: the
    beam directions are axis-aligned, so their dot products are exact)."""
    threshold, gain, s_x = p.lrf_threshold_m, p.lrf_gain, p.s_x
    u = np.asarray(u_world, dtype=np.float64).reshape(2)
    vx, vy = float(u[0]), float(u[1])
    if obstacles.repulsion_world is not None:
        rep = np.asarray(obstacles.repulsion_world, dtype=np.float64).reshape(2)
        vx, vy = vx + float(rep[0]), vy + float(rep[1])
    c, s = math.cos(theta), math.sin(theta)
    bx, by = c * vx + s * vy, -s * vx + c * vy
    r = [float(x) for x in np.asarray(obstacles.ranges_m, dtype=np.float64).reshape(4)]
    # front (+x), back (−x), left (+y), right (−y): drop the velocity toward a close beam
    close = [math.isfinite(x) and x < threshold for x in r]
    if close[0] and bx > 0.0:
        bx = 0.0
    if close[1] and -bx > 0.0:
        bx = 0.0
    if close[2] and by > 0.0:
        by = 0.0
    if close[3] and -by > 0.0:
        by = 0.0
    push = [gain * max(threshold - (x if math.isfinite(x) else math.inf), 0.0) for x in r]
    bx += -(push[0] - push[1])
    by += -(push[2] - push[3])
    n = math.sqrt(bx * bx + by * by)
    if n > s_x:
        k = s_x / n
        bx, by = bx * k, by * k
    return bx, by, float(min(max(u_theta, -p.s_theta), p.s_theta))


@dataclass(frozen=True)
class Surroundings:
    """What one tick's setpoint avoids, in the agent's map frame (see `exploration_setpoint`)."""

    #: ``(4,)`` front, back, left, right LRF ranges [m]
    ranges_m: ArrayLike
    #: ``(K, 2)`` the other agents' positions [m]
    others_xy: ArrayLike
    #: the cell side of the maps [m]
    cell_m: float
    #: the SLAM map: its nearest believed wall within the LRF threshold acts as a fifth,
    #: virtual beam (`map_obstacle`), covering corners between the real beams
    grid: NDArray[np.uint8] | None = None
    #: 0 where the map once believed a wall: read the same way when ``grid`` holds no wall
    #: within the LRF threshold, but only within ``wall_guard_m`` (the end of a thin door
    #: jamb, which beams grazing its line erase from the map while the UAV flies into it)
    walls_remembered: NDArray[np.uint8] | None = None


def nearest_wall(
    pose: XY, around: Surroundings, p: ExplorationParams
) -> tuple[FloatArray, float] | None:
    """The map wall `combine_commands` avoids: in ``around.grid`` within the LRF threshold,
    else in ``around.walls_remembered`` within ``p.wall_guard_m``."""
    xy = pose[:2]
    wall = None
    if around.grid is not None:
        wall = map_obstacle(around.grid, around.cell_m, xy, p.lrf_threshold_m, p.occupied_threshold)
    if wall is None and around.walls_remembered is not None and p.wall_guard_m > 0.0:
        wall = map_obstacle(
            around.walls_remembered, around.cell_m, xy, p.wall_guard_m, p.occupied_threshold
        )
    return wall


def exploration_setpoint(
    pose: XY,
    steer_xy: XY,
    t_since_scan_s: float,
    around: Surroundings,
    p: ExplorationParams,
) -> tuple[float, float, float]:
    """One tick of steering: law → yaw mode → avoidance → body-frame setpoint.

    Args:
        pose: (x, y, θ) SLAM pose [m, m, rad].
        steer_xy: desired camera point for the law [m] (target or path point, see
            `agent.path.steer_point`).
        t_since_scan_s: time since the current scan turn began [s] (``inf``: none).
        around: the beams, the other agents and the maps the setpoint avoids.

    Returns:
        (vx [m/s], vy [m/s], yaw_rate [rad/s, CCW]) in the body frame.
    """
    u, ut = exploration_command_one(pose, steer_xy, p)
    u2, ut2 = apply_yaw_mode(u, ut, t_since_scan_s, p)
    obstacles = Obstacles(
        around.ranges_m, agent_repulsion(pose, around.others_xy, p), nearest_wall(pose, around, p)
    )
    return combine_commands(u2, ut2, float(pose[2]), obstacles, p)
