"""tinySLAM (Steux & Hamzaoui 2010) as the paper runs it on a Crazyflie, with four beams.

The pieces: the 8-bit map and its eq. (1) update (:mod:`agent.slam_map`), the scorer and the
random-walk search (:mod:`agent.slam_match`), the four-beam scan window
(:mod:`agent.slam_scan`), and what four beams pin down (:mod:`agent.slam_gating`).
:class:`FourBeamSlam` runs them for one UAV, configured by :class:`SlamConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.random import default_rng  # at import: agents fork after it
from numpy.typing import NDArray

from agent.slam_gating import constrained_direction, grid_phase
from agent.slam_map import Contra, MapUpdate, Rays, new_map, update_map
from agent.slam_match import Interp, MatchConfig, match_scan
from agent.slam_scan import ScanAccumulator
from protocol.geometry import (
    MapFrame,
    apply_points_f,
    compose_atan2,
    invert_atan2,
    wrap_angle_atan2,
)
from protocol.messages import TICK_S

FloatArray = NDArray[np.float64]
Pose = tuple[float, float, float]

#: the paper's map: 100 × 100 cells of 10 cm, 10,000 bytes
PAPER_MAP = MapFrame(100, 0.1)


@dataclass(frozen=True)
class SlamConfig:
    """Every parameter of :class:`FourBeamSlam`; the defaults are those the agents fly."""

    #: the map's cells and their size
    frame: MapFrame = PAPER_MAP
    #: ticks accumulated into one scan (2 s, up to 80 points): short enough for the flow
    #: deck's error inside the window to stay at millimetres
    k: int = 20
    #: eq. (1)'s confidence for hit rays (0..255)
    alpha: int = 40
    #: width of tinySLAM's trough around a hit [m]: one cell either side of the wall's cell
    hole_width_m: float = 0.3
    #: a hit ray aiming a settled wall (a cell at most ``contra_occupied``, about seven hits)
    #: brighter updates it with ``contra_alpha`` (0: off): four beams that return to the same
    #: wall tick after tick would otherwise redraw it from wherever the pose has drifted
    contra_alpha: int = 10
    contra_occupied: int = 40
    #: ranges beyond this count as no return [m] (the VL53L1x's reach)
    max_range_m: float = 4.0
    #: a no-return beam clears free space (with alpha / 4): a room wider than the reach has a
    #: middle no return ever maps, and the exploration flies only into what the map holds free
    clear_no_return: bool = True
    #: how far a no-return beam clears [m]: short of the reach, where a wall's noisy return
    #: may read as none
    clear_range_m: float = 3.5
    #: no-return beams leave cells darker than this as they are: a ray through a wall the map
    #: holds is more likely off by the pose's error than right
    clear_floor: int = 127
    #: the random walk's initial steps [m], [rad]: per tick the flow deck is off by
    #: millimetres only
    sigma_xy_m: float = 0.05
    sigma_theta_rad: float = math.radians(3.0)
    #: candidate poses scored per match, in rounds of ``batch``
    n_steps: int = 200
    batch: int = 50
    #: rounds without improvement before the walk's steps halve
    patience: int = 2
    #: the map is read bilinearly between cell centres: nearest-cell reads track worse
    interp: Interp = "bilinear"
    #: ticks of pure odometry mapping before the first match
    warmup: int = 20
    #: match every n-th tick: the scan spans ``k`` ticks, so consecutive matches see nearly the
    #: same points
    match_every: int = 2
    #: fewest accumulated hits for a match
    min_points: int = 12
    #: no match until the odometry has moved this far [m] or turned this much [rad] since the
    #: last one: a hovering UAV's scan repeats the same points and the walk would slide along
    #: whatever the four beams leave unconstrained
    still_m: float = 0.01
    still_rad: float = math.radians(0.5)
    #: the fastest the correction may change [m/s], [rad/s], a few times the estimator's
    #: drift: a faster change is the walk sliding, yet a poor flow deck must not outrun it
    max_drift_mps: float = 0.04
    max_yaw_drift_rps: float = 0.007  # 0.4°/s
    #: below this ratio of the scan's wall-normal eigenvalues, a match may move the pose only
    #: across the walls (:func:`agent.slam_gating.constrained_direction`; 0: off)
    degenerate_ratio: float = 0.2
    #: the first readings (half a second) choose the grid's phase and are not mapped
    #: (:func:`agent.slam_gating.grid_phase`; 0: no shift)
    phase_ticks: int = 5

    def map_update(self) -> MapUpdate:
        """How the beams change the map."""
        contra = Contra(self.contra_alpha, self.contra_occupied) if self.contra_alpha > 0 else None
        return MapUpdate(self.alpha, self.hole_width_m, self.clear_floor, contra)

    def match(self) -> MatchConfig:
        """The random walk."""
        return MatchConfig(
            self.sigma_xy_m,
            self.sigma_theta_rad,
            self.n_steps,
            self.batch,
            self.patience,
            self.interp,
        )


class FourBeamSlam:
    """tinySLAM for one Crazyflie: four Multi-ranger beams plus the flow-deck estimate.

    Frames: the odometry frame is the estimator's start frame; the map frame is the agent's
    start frame (yaw 0 = start heading) shifted by :attr:`offset`, under half a cell, so that
    the walls the UAV starts against lie on cell centres, where bilinear reads have their
    minimum. Poses are (x [m], y [m], yaw [rad]); the beams are body-frame (x forward, y left).

    Each :meth:`step` (one tick):

    1. sense -- push the four ranges and the odometry pose into the :class:`ScanAccumulator`;
       at tick ``phase_ticks`` choose the grid's phase from the readings so far;
    2. predict -- ``pose = T * odom`` with the correction ``T`` (map <- odometry);
    3. localise -- every ``match_every`` ticks after ``warmup``, once the UAV has moved since
       the last match, match the accumulated scan against the map from the predicted pose;
       keep only the part of the match's move across the walls when its hits lie on parallel
       walls (the scan says nothing along them), bound the correction's change by how fast
       the estimator can drift, and set ``T = pose * inv(odom)``;
    4. map -- integrate this tick's four beams at the pose (eq. (1), hole function), the
       beams without a return clearing free space.

    Rotation: four beams form a scan only when they sweep; flying straight the SLAM tracks no
    better than the flow deck. The UAV should turn by at least 90 degrees at >= 0.5 rad/s,
    within one accumulation window, at least every ~10 s.
    """

    def __init__(self, config: SlamConfig, seed: int) -> None:
        c = self.config = config
        self.cell_m = c.frame.cell_m
        self.phase_ticks = min(c.phase_ticks, c.k, max(c.warmup, 0))
        self.clear_range_m = min(c.clear_range_m, c.max_range_m)
        self.map_update = c.map_update()
        self.match = c.match()
        self.grid = new_map(c.frame.size)
        self.acc = ScanAccumulator(c.k)
        #: the beams' origins in the body frame: the sensors sit at the centre
        self._sensors = np.zeros_like(self.acc.dirs)
        self.rng = default_rng(seed)
        #: where the start frame's origin lies in the map frame [m] (see :func:`grid_phase`)
        self.offset: tuple[float, float] = (0.0, 0.0)
        self.correction: Pose = (0.0, 0.0, 0.0)
        self.pose: Pose = (0.0, 0.0, 0.0)
        self.ticks = 0
        self._last_match_tick = 0
        self._match_odom: Pose | None = None
        self._pending: FloatArray | None = None

    def step(self, ranges_m: FloatArray, odom_pose: Pose) -> Pose:
        """One tick. ``ranges_m``: (4,) front, back, left, right [m], nan = no return;
        ``odom_pose``: the estimator's (x, y, yaw) in its start frame. Returns the pose in the
        map frame (x [m], y [m], yaw [rad])."""
        pose = self.localise(ranges_m, odom_pose)
        self.integrate()
        return pose

    def localise(self, ranges_m: FloatArray, odom_pose: Pose) -> Pose:
        """Steps 1-3 of :meth:`step`: the pose, without this tick's beams in the map yet.

        An agent flies on the pose at once and calls :meth:`integrate` after its setpoint
        has gone (the map then lags the pose by a fraction of a tick)."""
        self.integrate()  # the previous tick's beams, if the caller has not yet
        odom = (float(odom_pose[0]), float(odom_pose[1]), float(odom_pose[2]))
        r = np.asarray(ranges_m, dtype=np.float64)
        r = np.where(r > self.config.max_range_m, np.nan, r)
        # 1. sense
        self.acc.push(r, odom)
        self.ticks += 1
        if self.ticks == self.phase_ticks:
            self._choose_phase()
        # 2. predict
        pose = compose_atan2(self.correction, odom)
        # 3. localise
        if self._match_due(odom):
            pose = self._matched(pose, odom)
        self.pose = (pose[0], pose[1], pose[2])
        self._pending = r
        return self.pose

    def _choose_phase(self) -> None:
        """The map frame: the start frame, shifted to put the walls met so far at cell
        centres (no match before: ``phase_ticks <= warmup``, so the correction is the
        identity)."""
        n = self.phase_ticks
        self.offset = grid_phase(
            self.acc.ranges[:n].astype(np.float64),
            self.acc.poses[:n].astype(np.float64),
            self.cell_m,
            self.acc.beam_angles,
        )
        self.correction = (self.offset[0], self.offset[1], 0.0)

    def _match_due(self, odom: Pose) -> bool:
        """Whether this tick matches: past the warm-up, on the match period, and moved or
        turned since the last match (a still UAV has no new geometry to match)."""
        c = self.config
        last = self._match_odom
        if last is None:
            moved = True
        else:
            d = math.hypot(odom[0] - last[0], odom[1] - last[1])
            moved = d >= c.still_m or abs(wrap_angle_atan2(odom[2] - last[2])) >= c.still_rad
        return self.ticks > c.warmup and self.ticks % c.match_every == 0 and moved

    def _matched(self, pose: Pose, odom: Pose) -> Pose:
        """The pose after matching the accumulated scan from the predicted ``pose`` (itself
        when the scan has too few hits); sets the correction."""
        hits = self.acc.scan()[1]
        if len(hits) < self.config.min_points:
            return pose
        self._match_odom = odom
        matched, _score = match_scan(self.grid, self.cell_m, hits, pose, self.rng, self.match)
        if self.config.degenerate_ratio > 0.0:
            u = constrained_direction(
                self.grid, self.cell_m, apply_points_f(matched, hits), self.config.degenerate_ratio
            )
            if u is not None:  # slide only across the walls, not along them
                dx, dy = matched[0] - pose[0], matched[1] - pose[1]
                a = dx * u[0] + dy * u[1]
                matched = (pose[0] + a * u[0], pose[1] + a * u[1], matched[2])
        # the prediction moved by the match (yaw by the wrapped difference)
        pose = (
            pose[0] + (matched[0] - pose[0]),
            pose[1] + (matched[1] - pose[1]),
            pose[2] + wrap_angle_atan2(matched[2] - pose[2]),
        )
        pose = self._rate_limited(pose, odom)
        self.correction = compose_atan2(pose, invert_atan2(odom))
        return pose

    def _rate_limited(self, pose: Pose, odom: Pose) -> Pose:
        """The matched pose, with the correction's change since the last match bounded by
        how fast the estimator can drift (``max_drift_mps``, ``max_yaw_drift_rps``)."""
        prev = compose_atan2(self.correction, odom)
        dt = max(self.ticks - self._last_match_tick, 1) * TICK_S
        self._last_match_tick = self.ticks
        dx, dy = pose[0] - prev[0], pose[1] - prev[1]
        d = math.hypot(dx, dy)
        lim = self.config.max_drift_mps * dt
        if d > lim:
            dx, dy = dx * lim / d, dy * lim / d
        lim_th = self.config.max_yaw_drift_rps * dt
        dth = min(max(wrap_angle_atan2(pose[2] - prev[2]), -lim_th), lim_th)
        return (prev[0] + dx, prev[1] + dy, wrap_angle_atan2(prev[2] + dth))

    def integrate(self) -> None:
        """Step 4 of :meth:`step`: the last localised tick's beams into the map (once)."""
        r = self._pending
        if r is None:
            return
        self._pending = None
        if self.ticks < self.phase_ticks:  # the grid's phase is not chosen yet
            return
        ok = np.isfinite(r)
        dirs = self.acc.dirs
        hits_b = dirs[ok] * r[ok][:, None]
        free = None
        if self.config.clear_no_return and len(hits_b) < len(r):
            ends = dirs[~ok] * self.clear_range_m
            free = Rays(self._sensors[: len(ends)], ends)
        hits = Rays(self._sensors[: len(hits_b)], hits_b)
        update_map(self.grid, self.cell_m, self.pose, hits, self.map_update, free)

    def state_bytes(self) -> int:
        """Bytes of algorithm state as on the drone: the map, the accumulator, three poses
        (correction, pose, odometry at the last match) and eight scalars, in float32."""
        return int(self.grid.nbytes + self.acc.nbytes() + 4 * 3 * 3 + 4 * 8)
