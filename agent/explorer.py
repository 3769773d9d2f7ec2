"""The exploration layer of one agent: coverage map, next camera point, steering.

It holds the state the paper's exploration needs between ticks — the camera coverage map m,
the current desired camera point, the path to it, the scan-turn clock and the points given
up on — and calls the pure functions of :mod:`agent.coverage`, :mod:`agent.target`,
:mod:`agent.path` and :mod:`agent.avoidance` with its :class:`~agent.params.ExplorationParams`.

Per tick: stamp the footprints (own, and the others' through the transform chain); re-choose
the camera point when it entered the footprint or became invalid (every ``CANDIDATE_EVERY``
ticks, when the SLAM map may have changed) — while the map holds never-seen candidates or a
frontier, among those only, this UAV's share first (`Explorer._exploring`); re-plan the path
every second; steer.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

import agent._sight as _sight
from agent import coverage as cov
from agent import path as pa
from agent import target as tg
from agent.avoidance import Surroundings, exploration_setpoint
from agent.control import scan_turn_due
from agent.params import ExplorationParams
from agent.traversable import Memo, memo_scope
from agent.window import WINDOW_MARGIN, Window, known_window
from protocol.geometry import MapFrame

CANDIDATE_EVERY = 5  # ticks between map snapshots for planning and target checks
PLAN_EVERY_S = 1.0
STAMP_OWN_EVERY = 2
STAMP_OTHERS_EVERY = 4
STUCK_S = 1.5  # commanded to move but no progress for this long [s]: stuck
ESCAPE_S = 1.5  # then back away for this long [s]
HELD_S = 5.0  # no progress this long [s] beside a neighbour with the right of way: give way
HELD_MOVE_M = 0.1  # progress: moved this far [m]
GIVE_WAY_S = 10.0  # then targets beyond that neighbour are left alone this long [s]
GIVE_WAY_HALF_ANGLE = math.radians(60.0)  # "beyond": within this angle of its direction


def plan_snapshot(
    grid: NDArray[np.uint8],
    bumps: NDArray[np.bool_],
    walls: NDArray[np.uint8] | None,
    p: ExplorationParams,
) -> NDArray[np.uint8]:
    """The map the planners plan on: ``grid`` (the SLAM map) with the ``bumps`` cells (where
    the UAV got stuck) as obstacles. With ``walls`` (0 where the map once held a wall, else
    255; updated here with the cells ``grid`` now holds at or below
    ``p.wall_memory_threshold``), a remembered wall the map holds below ``p.wall_release`` is
    at most ``p.occupied_threshold``: beams grazing a thin jamb's line grey its last cells
    out of the map, and the planners still go around it. A C kernel (``ns_plan_snapshot``,
    ``agent/csrc/sight.c``); its numpy reference is in ``tests/reference_sight.py``."""
    grid = np.ascontiguousarray(grid, dtype=np.uint8)
    plan = np.empty(grid.shape, dtype=np.uint8)
    _sight.plan_snapshot(
        grid,
        np.ascontiguousarray(bumps, dtype=bool).view(np.uint8),
        grid.size,
        walls if walls is not None and (p.wall_guard_m > 0.0 or p.wall_release > 0) else None,
        p.wall_memory_threshold,
        p.wall_release,
        p.occupied_threshold,
        plan,
    )
    return plan


class Explorer:
    """Coverage-driven exploration on one agent's SLAM map (map frame, metres, radians)."""

    def __init__(self, size: int, cell_m: float, params: ExplorationParams | None = None) -> None:
        self.p = params or ExplorationParams()
        self.size = size
        self.cell_m = cell_m
        self.frame = MapFrame(size, cell_m)
        self.coverage = cov.new_coverage_map(size)
        self.target: tuple[float, float] | None = None
        self._chosen_at = 0.0
        self._path: NDArray[np.float64] | None = None
        self._planned_at = -math.inf
        self._scan_at: float | None = None
        self._exclude = np.zeros((size, size), dtype=bool)
        self._frontier_done = np.zeros((size, size), dtype=bool)
        self._at_frontier = False  # the current target was chosen among frontier cells
        # the current target lies beyond a door too narrow at p.inflate_m (`_squeezed_pick`):
        # it is checked and flown to at p.squeeze_inflate_m
        self._squeezing = False
        self._explored_at = 0.0  # when a target was last chosen with something to explore
        self._squeeze_looked_at = -math.inf  # when `_squeezed_pick` last found nothing
        self._forgot_at = -math.inf  # when `_forget` last cleared the given-up marks
        self.forgets = 0
        self._p_squeeze = replace(self.p, inflate_m=self.p.squeeze_inflate_m)
        self.squeeze_targets = 0
        self._others_xy: NDArray[np.float64] | None = None
        self.frontier_targets = 0
        self._walls_grid: NDArray[np.uint8] | None = None  # 0 where the map once held a wall
        self._tick = 0
        #: the tick offset of the snapshot cycle: agents of one swarm given different phases
        #: (their ids) take their snapshots on different ticks, so that the work of a tick's
        #: agents together is even when they share cores
        self.phase = 0
        self._stamps = 0
        self._plan_grid: NDArray[np.uint8] | None = None
        self._memo = Memo()
        self._win: Window | None = None
        self._win_grid: NDArray[np.uint8] = np.zeros((0, 0), dtype=np.uint8)
        self._bumps = np.zeros((size, size), dtype=bool)
        self.bumps = 0
        self._last_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._progress_at = 0.0
        self._progress_xy = (0.0, 0.0)
        self._escape_until = -math.inf
        self._escape_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._held_at = 0.0
        self._held_xy = (0.0, 0.0)
        self._give_way_until = -math.inf
        self._give_way_mask = np.zeros((size, size), dtype=bool)
        self.gave_way = 0
        c = self.frame.centres()
        self._gx, self._gy = np.meshgrid(c, c)
        self.targets_chosen = 0

    def stamp(self, t_s: float, poses: NDArray[np.float64], grid: NDArray[np.uint8]) -> None:
        """Stamp the footprints of ``poses`` ``(K, 3)`` (own first, then others) at time ``t_s``.

        The map holds time steps of Δt (1 s): the own footprint is stamped every
        ``STAMP_OWN_EVERY`` ticks (it moves 6 cm in between at full speed, a tenth of its
        depth) and the others' every ``STAMP_OTHERS_EVERY`` — same map, a third of the work.
        """
        p = self.p
        self._stamps += 1
        if self._stamps % STAMP_OTHERS_EVERY != 1:
            poses = poses[:1]
        if self._stamps % STAMP_OWN_EVERY != 1 and len(poses) == 1:
            return
        k = cov.time_step(t_s, p.dt_stamp_s)
        cov.stamp_poses(
            self.coverage, poses, k, self.cell_m, p, grid if p.occlude_footprint else None
        )

    def step(
        self,
        t_s: float,
        pose: NDArray[np.float64],
        beams_m: NDArray[np.float64],
        grid: NDArray[np.uint8],
        others_xy: NDArray[np.float64],
        right_of_way_xy: NDArray[np.float64] | None = None,
    ) -> tuple[float, float, float]:
        """The body-frame setpoint (vx [m/s], vy [m/s], yaw rate [rad/s]) for this tick.

        ``others_xy``: ``(K, 2)`` the other agents' positions in this map [m];
        ``right_of_way_xy``: those of them this UAV gives way to (`_give_way`; the agents of
        lower id), ``None``: none. The planners' masks are memoised in this agent's memo."""
        with memo_scope(self._memo):
            return self._step(t_s, pose, beams_m, grid, others_xy, right_of_way_xy)

    def _step(
        self,
        t_s: float,
        pose: NDArray[np.float64],
        beams_m: NDArray[np.float64],
        grid: NDArray[np.uint8],
        others_xy: NDArray[np.float64],
        right_of_way_xy: NDArray[np.float64] | None,
    ) -> tuple[float, float, float]:
        self._tick += 1
        self._others_xy = others_xy
        # 1. get unstuck, or give way to a neighbour that has held this UAV up
        if self._escape_until > t_s:
            return self._escape_cmd
        if self._stuck(t_s, pose):
            return self._escape(t_s, pose)
        blocker = self._held_by(t_s, pose, right_of_way_xy)
        if blocker is not None:
            self._give_way(t_s, pose, blocker)
        # 2. the map snapshot planned on, and its known window
        refresh = self._plan_grid is None or (self._tick + self.phase) % CANDIDATE_EVERY == 0
        if refresh:
            self._snapshot(grid)
        plan = self._plan_grid
        assert plan is not None
        win = self._window(refresh, (float(pose[0]), float(pose[1])))
        uav_w = win.to_window((float(pose[0]), float(pose[1])))
        pose_w = (float(uav_w[0]), float(uav_w[1]), float(pose[2]))
        # 3. the camera point: checked with each snapshot, re-chosen when due
        if self.target is None or refresh:
            self._check_target(t_s, pose, pose_w, win)
        if self.target is None:
            # nothing known to explore yet: turn in place so the beams sweep the room
            return 0.0, 0.0, 0.5 * self.p.s_theta
        # 4. the path to it, re-planned every PLAN_EVERY_S, and the point to steer at
        steer = self._steer(t_s, pose_w, win)
        # 5. the law, the scan turn and avoidance
        since_scan = math.inf if self._scan_at is None else t_s - self._scan_at
        around = Surroundings(beams_m, others_xy, self.cell_m, plan, self._walls_grid)
        cmd = exploration_setpoint(pose, steer, since_scan, around, self.p)
        self._last_cmd = cmd
        return cmd

    def _snapshot(self, grid: NDArray[np.uint8]) -> None:
        """Take the map snapshot planned on until the next (the planners' masks are then
        computed once per snapshot, `agent.traversable` memoises them): the map, with the
        places where the UAV got stuck as obstacles and the walls it remembers held."""
        p = self.p
        self._memo.clear()  # the last snapshot's masks make room for this one's
        if self._walls_grid is None and (p.wall_guard_m > 0.0 or p.wall_release > 0):
            self._walls_grid = np.full((self.size, self.size), 255, dtype=np.uint8)
        self._plan_grid = plan_snapshot(grid, self._bumps, self._walls_grid, p)

    def _check_target(
        self,
        t_s: float,
        pose: NDArray[np.float64],
        pose_w: tuple[float, float, float],
        win: Window,
    ) -> None:
        """Choose a new camera point when `agent.target.needs_retarget` says so; a target
        hidden in the footprint counts as timed out (`_retarget` then excludes it)."""
        p = self._flown
        cand = tg.candidate_mask(self._win_grid, self.cell_m, pose_w[:2], p)
        target_w = None if self.target is None else win.to_window(self.target)
        elapsed = t_s - self._chosen_at
        if tg.needs_retarget(target_w, pose_w, cand, self.cell_m, p, elapsed):
            assert self._plan_grid is not None
            if self._occluded_in_view(pose, self._plan_grid):
                elapsed = math.inf  # it cannot be seen from here
            self._retarget(t_s, pose, win, elapsed)

    def _steer(
        self, t_s: float, pose_w: tuple[float, float, float], win: Window
    ) -> tuple[float, float]:
        """The point (map frame) the law steers at: re-plan the path to the target every
        ``PLAN_EVERY_S``, then `agent.path.steer_point` along it (on the window)."""
        assert self.target is not None
        p, wgrid = self._flown, self._win_grid
        target_w = win.to_window(self.target)
        if t_s - self._planned_at >= PLAN_EVERY_S:
            path_w = pa.plan_path(wgrid, self.cell_m, pose_w[:2], target_w, p)
            self._path = None if path_w is None else win.to_map(path_w)
            self._planned_at = t_s
        path_w = None if self._path is None else win.to_window(self._path)
        steer_w = pa.steer_point(wgrid, self.cell_m, pose_w[:2], target_w, path_w, p)
        sx, sy = win.to_map(steer_w)
        return float(sx), float(sy)

    def _window(self, refresh: bool, uav_xy: tuple[float, float]) -> Window:
        """The known part of the plan snapshot (`agent.window`), re-cut with each snapshot or
        when the UAV nears its edge; planning on it gives the whole map's result."""
        win = self._win
        if refresh or win is None or not win.holds(uav_xy, margin=WINDOW_MARGIN // 2):
            assert self._plan_grid is not None
            keep: list[tuple[float, float]] = [uav_xy]
            if self.target is not None:
                keep.append(self.target)
            if self._path is not None:
                keep.extend((float(a), float(b)) for a, b in self._path)
            win = known_window(self._plan_grid, self.cell_m, keep)
            self._win = win
            self._win_grid = win.crop(self._plan_grid)
        return win

    def _occluded_in_view(self, pose: NDArray[np.float64], grid: NDArray[np.uint8]) -> bool:
        """The target lies in the camera footprint but a believed wall hides it.

        Such a cell is never stamped seen, so it stays the stalest and nearest and would be
        chosen again and again, the UAV facing the wall until the timeout: a cell behind a
        door jamb, counted reachable because the free space on both sides joins through the
        door."""
        p = self.p
        if self.target is None or not p.occlude_footprint:
            return False
        if not cov.in_footprint(self.target, pose, p):
            return False
        row, col = self.frame.cell_of(*self.target)
        if not self.frame.contains(row, col):
            return False
        seen = cov.visible_cells(
            grid,
            self.cell_m,
            (float(pose[0]), float(pose[1])),
            _one_cell(self.size, row, col),
            p.occupied_threshold,
        )
        return not bool(seen[row, col])

    def _stuck(self, t_s: float, pose: NDArray[np.float64]) -> bool:
        """Commanded to fly for ``STUCK_S`` but not moving: something the beams miss (a door
        jamb between two beams, a wall end) holds the UAV."""
        vx, vy, _ = self._last_cmd
        if math.hypot(vx, vy) < 0.1:
            self._progress_at, self._progress_xy = t_s, (float(pose[0]), float(pose[1]))
            return False
        if math.hypot(pose[0] - self._progress_xy[0], pose[1] - self._progress_xy[1]) > 0.05:
            self._progress_at, self._progress_xy = t_s, (float(pose[0]), float(pose[1]))
            return False
        return t_s - self._progress_at > STUCK_S

    def _held_by(
        self,
        t_s: float,
        pose: NDArray[np.float64],
        right_of_way_xy: NDArray[np.float64] | None,
    ) -> tuple[float, float] | None:
        """The neighbour with the right of way that has held this UAV in place for
        ``HELD_S``, if any.

        Two UAVs bound for each other's side of a door (or of a narrow passage) meet in it;
        the inter-agent push and the laws' pull balance, and both hover face to face, each
        waiting for the other, until a camera point's timeout, while the SLAM of the waiting
        UAV, turning no more, drifts. The swirl cannot turn them round each other between
        walls."""
        p = self.p
        xy = (float(pose[0]), float(pose[1]))
        near = None
        if right_of_way_xy is not None and len(right_of_way_xy) and self.target is not None:
            o = np.asarray(right_of_way_xy, dtype=np.float64).reshape(-1, 2)
            d = np.hypot(o[:, 0] - xy[0], o[:, 1] - xy[1])
            j = int(np.argmin(d))
            if d[j] < p.agent_radius_m:
                near = (float(o[j, 0]), float(o[j, 1]))
        moved = math.hypot(xy[0] - self._held_xy[0], xy[1] - self._held_xy[1]) > HELD_MOVE_M
        if near is None or moved:
            self._held_at, self._held_xy = t_s, xy
            return None
        if t_s - self._held_at < HELD_S:
            return None
        self._held_at, self._held_xy = t_s, xy
        return near

    def _give_way(
        self, t_s: float, pose: NDArray[np.float64], blocker: tuple[float, float]
    ) -> None:
        """Drop the camera point and, for ``GIVE_WAY_S``, every cell beyond the neighbour
        (within ``GIVE_WAY_HALF_ANGLE`` of its direction, farther than it): the next point
        lies elsewhere, the UAV leaves the passage and the neighbour passes."""
        x, y = float(pose[0]), float(pose[1])
        bx, by = blocker[0] - x, blocker[1] - y
        d = math.hypot(bx, by)
        rx, ry = self._gx - x, self._gy - y
        r = np.hypot(rx, ry)
        # beyond: r >= d and the angle to the neighbour's direction within the half angle
        # (cos >= cos(half) with the cosine's denominator r * d moved across; no direction
        # when the two share a place: nothing lies beyond)
        ahead = rx * bx + ry * by >= math.cos(GIVE_WAY_HALF_ANGLE) * r * d
        self._give_way_mask = (r >= d) & ahead & (d > 1e-9)
        self._give_way_until = t_s + GIVE_WAY_S
        self.gave_way += 1
        self.target = None
        self._path = None
        self._planned_at = -math.inf

    def _escape(self, t_s: float, pose: NDArray[np.float64]) -> tuple[float, float, float]:
        """Mark the blocked place as an obstacle, back away from it, choose a new target."""
        vx, vy, _ = self._last_cmd
        speed = math.hypot(vx, vy)
        th = float(pose[2])
        # the obstacle lies where the UAV was pushing: one UAV radius and a half ahead
        wx = (vx * math.cos(th) - vy * math.sin(th)) / speed
        wy = (vx * math.sin(th) + vy * math.cos(th)) / speed
        bx, by = float(pose[0]) + 0.08 * wx, float(pose[1]) + 0.08 * wy
        self._mark_within(self._bumps, (bx, by), 0.1)
        self.bumps += 1
        self._escape_until = t_s + ESCAPE_S
        self._escape_cmd = (-0.15 * vx / speed, -0.15 * vy / speed, 0.0)
        self._progress_at, self._progress_xy = t_s + ESCAPE_S, (float(pose[0]), float(pose[1]))
        self._last_cmd = self._escape_cmd
        self.target = None
        self._plan_grid = None
        self._win = None
        return self._escape_cmd

    @property
    def _flown(self) -> ExplorationParams:
        """The parameters the current target was chosen with (`_squeezed_pick`)."""
        return self._p_squeeze if self._squeezing else self.p

    def _exploring(
        self,
        win: Window,
        uav_xy: tuple[float, float],
        exclude: NDArray[np.bool_],
        p: ExplorationParams,
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]] | None:
        """The cells (window grid) the explorer chooses among while it explores, and which of
        them lie on the frontier; ``None``: every candidate, by the paper's score alone.

        Exploring comes first: with ``p.unseen_first`` the never-seen candidates, and with
        ``p.frontier_fallback`` the candidates bordering unexplored map (`agent.target.
        frontier_mask`: a door's fan, the end of the beams' reach) not yet looked at from
        there — with ``p.unseen_first`` both at once, else the frontier only when no
        never-seen candidate is left. The paper's staleness alone keeps a UAV re-covering the
        rooms it has mapped while beyond a door its map stays unknown, so nothing there is a
        candidate. With ``p.share_by_distance`` the cells nearer this UAV than any placed
        neighbour go first (a Voronoi share of the map), so neighbours spread out.
        """
        cand = tg.candidate_mask(self._win_grid, self.cell_m, win.to_window(uav_xy), p)
        cand &= ~exclude
        unseen = cand & (win.crop(self.coverage) == 0)
        front = np.zeros_like(cand)
        if p.frontier_fallback and (p.unseen_first or not unseen.any()):
            front = tg.frontier_mask(self._win_grid, cand, self.cell_m, p)
            front &= ~win.crop(self._frontier_done)
        pick = (unseen if p.unseen_first else np.zeros_like(cand)) | front
        mine = self._nearer_than_others(win, uav_xy, pick)
        if mine is not None and (pick & mine).any():
            pick &= mine
        return (pick, front & pick) if pick.any() else None

    def _squeezed_pick(
        self, win: Window, uav_xy: tuple[float, float], exclude: NDArray[np.bool_]
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]] | None:
        """With nothing left to explore at ``p.inflate_m`` for ``p.squeeze_after_s`` (a stall,
        not a moment between two rooms' frontiers): the frontier cells reachable only
        at ``p.squeeze_inflate_m`` (beyond a door narrower than the planner's clearance
        allows: a 0.65 m gap beside a jamb's end, which the end's extra margin closes), as
        `_exploring` gives them; ``None``: none, or the squeeze is off.

        Without it a UAV whose start room opens through such a door re-covers that room for
        the rest of the mission while its neighbours, whose maps' cells fall a little
        differently on the jamb, have passed. Only frontier cells count, and only those
        the flown clearance does not reach: the narrower clearance must not send the UAV
        into every corner of the rooms it has explored. A look that finds nothing is made
        again after ``p.squeeze_retry_s`` (the persistent coverage of a building explored to
        the last room retargets every half second)."""
        if self.p.squeeze_inflate_m >= self.p.inflate_m:
            return None
        sq = self._p_squeeze
        found = self._exploring(win, uav_xy, exclude, sq)
        if found is None:
            return None
        reach = tg.candidate_mask(self._win_grid, self.cell_m, win.to_window(uav_xy), self.p)
        front = found[1] & ~reach
        return (front, front) if front.any() else None

    def _retarget(self, t_s: float, pose: NDArray[np.float64], win: Window, elapsed: float) -> None:
        p = self.p
        if self.target is not None and self._at_frontier:
            # looked at from there (or given up): not a frontier target again
            self._mark_within(self._frontier_done, self.target, p.frontier_done_m)
        if self.target is not None and elapsed > p.retarget_timeout_s:
            self._mark_within(self._exclude, self.target, p.exclude_radius_m)
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        cam = win.to_window((x + p.r_c * math.cos(th), y + p.r_c * math.sin(th)))
        k = cov.time_step(t_s, p.dt_stamp_s)
        exclude = self._excluded(t_s, win)
        coverage = win.crop(self.coverage)
        front = None
        exploring = self._exploring(win, (x, y), exclude, p)
        if exploring is None and self._forget(t_s):
            exclude = self._excluded(t_s, win)
            exploring = self._exploring(win, (x, y), exclude, p)
        self._squeezing = False
        if exploring is not None:
            self._explored_at = t_s
        elif (
            t_s - self._explored_at >= p.squeeze_after_s
            and t_s - self._squeeze_looked_at >= p.squeeze_retry_s
        ):
            exploring = self._squeezed_pick(win, (x, y), exclude)
            self._squeezing = exploring is not None
            if exploring is None:
                self._squeeze_looked_at = t_s
        if exploring is not None:
            pick, front = exploring
            exclude = exclude | ~pick
            coverage = np.where(front, np.uint8(0), coverage)  # frontiers count as never seen
        prev = None if self.target is None else win.to_window(self.target)
        at = tg.Vantage(k, win.to_window((x, y)), cam, prev)
        found = tg.choose_target(coverage, self._win_grid, self.cell_m, at, self._flown, exclude)
        new = None if found is None else win.cell_to_map(found)  # a cell centre, exactly
        self._at_frontier = False
        if found is not None and front is not None:
            r, c = MapFrame(win.side, self.cell_m).cell_of(float(found[0]), float(found[1]))
            self._at_frontier = bool(front[r, c])
            self.frontier_targets += int(self._at_frontier)
            self.squeeze_targets += int(self._squeezing)
        if new is not None and new != self.target:
            self._chosen_at = t_s
            self.targets_chosen += 1
            if scan_turn_due(t_s, self._scan_at, True, p.scan_interval_s):
                self._scan_at = t_s
        self.target = new
        self._path = None
        self._planned_at = -math.inf

    def _excluded(self, t_s: float, win: Window) -> NDArray[np.bool_]:
        """The cells (window grid) not chosen now: the targets given up on, and while this
        UAV gives way, the cells it leaves its neighbour (`_give_way`)."""
        gone = self._exclude
        if t_s < self._give_way_until:
            gone = gone | self._give_way_mask
        return win.crop(gone)

    def _forget(self, t_s: float) -> bool:
        """With nothing left to explore for ``p.squeeze_after_s``, and not within
        ``p.forget_retry_s`` of the last time: clear the targets given up on and the frontiers
        looked at; whether it did. A target is given up on when it is not reached in time (a
        neighbour in the door, a detour), and a frontier looked at from one spot may still
        hide a room that the beams, four of them, did not see into. Kept for good, they
        leave a UAV re-covering its start room while a door out of it stays marked."""
        p = self.p
        if p.forget_retry_s <= 0.0 or t_s - self._explored_at < p.squeeze_after_s:
            return False
        if t_s - self._forgot_at < p.forget_retry_s:
            return False
        self._forgot_at = t_s
        if not (self._exclude.any() or self._frontier_done.any()):
            return False
        self._exclude[:] = False
        self._frontier_done[:] = False
        self.forgets += 1
        return True

    def _mark_within(
        self, mask: NDArray[np.bool_], xy: tuple[float, float], radius_m: float
    ) -> None:
        """Set the cells of ``mask`` (the map's) whose centre lies within ``radius_m`` of
        ``xy`` (map frame [m]): the distances of the cells of a box around the disc alone (a
        cell beyond the box is farther along one axis), with one cell of margin."""
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y) and radius_m >= 0.0):
            return
        half, cell = self.size / 2.0 - 0.5, self.cell_m
        c0 = max(0, math.floor((x - radius_m) / cell + half) - 1)
        c1 = min(self.size, math.ceil((x + radius_m) / cell + half) + 2)
        r0 = max(0, math.floor((y - radius_m) / cell + half) - 1)
        r1 = min(self.size, math.ceil((y + radius_m) / cell + half) + 2)
        if r0 >= r1 or c0 >= c1:
            return
        d = np.hypot(self._gx[r0:r1, c0:c1] - x, self._gy[r0:r1, c0:c1] - y)
        mask[r0:r1, c0:c1] |= d <= radius_m

    def _nearer_than_others(
        self, win: Window, uav_xy: tuple[float, float], cells: NDArray[np.bool_]
    ) -> NDArray[np.bool_] | None:
        """Of ``cells`` (window grid), those nearer (straight line) to this UAV than to any
        placed neighbour: its share of the map while the swarm explores; ``None``: no
        neighbour placed."""
        o = self._others_xy
        if not self.p.share_by_distance or o is None or not len(o):
            return None
        rows, cols = np.nonzero(cells)
        gx, gy = win.crop(self._gx)[rows, cols], win.crop(self._gy)[rows, cols]
        own = np.hypot(gx - uav_xy[0], gy - uav_xy[1])
        others = np.asarray(o, dtype=np.float64).reshape(-1, 2)
        nearest = np.hypot(gx[:, None] - others[None, :, 0], gy[:, None] - others[None, :, 1])
        out = np.zeros_like(cells)
        keep = own <= nearest.min(axis=1)
        out[rows[keep], cols[keep]] = True
        return out

    def state_bytes(self) -> int:
        """Bytes on the UAV: the coverage map, excluded, bumped, remembered-wall,
        looked-at-frontier and given-way cells (bits), and target state."""
        return int(self.coverage.nbytes + 5 * (self._exclude.size // 8) + 64)


def _one_cell(size: int, row: int, col: int) -> NDArray[np.bool_]:
    mask = np.zeros((size, size), dtype=bool)
    mask[row, col] = True
    return mask
