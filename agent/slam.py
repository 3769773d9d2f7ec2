"""tinySLAM (Steux & Hamzaoui 2010) as the paper runs it on a Crazyflie, in numpy.

Frames and units
----------------
* Map frame: metres, x right / y up, origin at the map centre; for an agent it is its start
  pose (yaw 0 = start heading). Cell ``grid[iy, ix]`` covers
  ``x in [(ix - W/2) c, (ix + 1 - W/2) c)`` and likewise for y, ``c = cell_m``.
* Body frame: x forward, y left, yaw counter-clockwise [rad]. A pose is ``(x, y, yaw)``.
* The map is ``uint8``: 0 occupied, 255 free, 127 unknown (the paper's representation).

Algorithm pieces (plain functions over arrays, no I/O)
------------------------------------------------------
* :func:`update_map` -- the paper's eq. (1) ``n <- ((255 - a) n + a y) // 255`` in integer
  arithmetic, along Bresenham (integer DDA) rays, all rays of a scan at once: a padded
  ``(rays, cells)`` index array plus a mask. ``y`` follows tinySLAM's hole function: free
  (255) up to ``hole/2`` before the hit, then a V-shaped trough reaching 0 at the hit and
  rising back to 255 ``hole/2`` behind it. A cell touched by several rays of one scan is
  updated once, with the darkest ``y`` (``np.minimum.at`` on a scratch buffer). Ranges
  shorter than ``hole/2`` are kept: the front half of the trough is compressed to fit
  between the sensor and the hit, so the sensor's own cell stays free.
* :func:`score_poses` -- tinySLAM's distance: the mean map value at the scan's hit points
  (lower is better), for a whole ``(C, 3)`` batch of candidate poses in one expression:
  two ``(C, 3) @ (3, P)`` products give every candidate's hit points in cell coordinates,
  then one gather (nearest cell, as tinySLAM, or bilinear).
* :func:`match_scan` -- Monte Carlo random-walk search from a start pose, batched: each
  round draws ``batch`` Gaussian candidates around the best pose so far and scores them at
  once; after ``patience`` rounds without improvement both sigmas halve (tinySLAM halves
  them when its walk stalls). ``n_steps`` counts scored candidates.
* :class:`ScanAccumulator` and :class:`FourBeamSlam` -- four beams are not a scan; see the
  class docstrings for the choices and the measurements behind them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.random import default_rng  # at import: agents fork after it
from numpy.typing import NDArray

from agent.slam_gating import constrained_both_ways, constrained_direction, grid_phase
from agent.slam_map import new_map, update_map
from agent.slam_match import match_scan, padded, score_poses
from agent.slam_scan import ScanAccumulator
from protocol.geometry import apply_points_f as transform_points
from protocol.geometry import compose_atan2 as compose
from protocol.geometry import invert_atan2 as invert
from protocol.geometry import wrap_angle_atan2 as wrap_angle

FloatArray = NDArray[np.float64]


class FourBeamSlam:
    """tinySLAM for one Crazyflie: four Multi-ranger beams plus the flow-deck estimate.

    Each :meth:`step` (one 10 Hz tick):

    1. sense -- push the four ranges and the odometry pose into the :class:`ScanAccumulator`;
    2. predict -- ``pose = T * odom`` with the correction ``T`` (map <- odometry);
    3. localise -- every ``match_every`` ticks after ``warmup`` ticks, match the accumulated
       scan (the last ``k`` ticks) against the map from the predicted pose and set
       ``T = matched * inv(odom)``;
    4. map -- integrate this tick's four beams from the corrected pose (eq. (1), hole function).

    Parameters (defaults chosen by measurement, see below):
        size, cell_m: map cells and cell size [m] (100 x 10 cm = the paper's 10,000 bytes).
        k: ticks accumulated into one scan (20 = 2 s, up to 80 points).
        alpha: eq. (1) confidence for hit rays (40).
        hole_width_m: trough width [m] (0.3: one cell either side of the wall's cell).
        max_range_m: ranges beyond this count as no return (4.0, the VL53L1x's reach).
        clear_no_return, clear_range_m, clear_floor: a no-return beam says nothing lies
            within reach along it, so it clears free space (with alpha / 4) up to
            ``clear_range_m`` (3.5 m: short of the reach, where a wall's noisy return may
            read as none), leaving cells darker than ``clear_floor`` as they are (a ray that
            meets a wall the map holds is more likely off by the pose's error than right).
            On, floor 127 (unknown; see below): a room wider than the reach has a middle
            that no return ever maps, so the exploration, which flies into what the map
            believes free, never enters it. The floor keeps clearing off what the beams have
            darkened: without it, the paper mission's SLAM has a longer tail (seed 0's worst
            agent 4 -> 17 cm; agents above 10 cm 2 -> 5 of 180).
        sigma_xy_m, sigma_theta_rad, n_steps, batch: the random walk (5 cm, 3 deg, 200 in
            4 rounds of 50 -- per tick the flow deck is off by millimetres only).
        interp: map read between cells, ``"bilinear"``.
        warmup: ticks of pure odometry mapping before the first match (20).
        match_every: match every n-th tick (2: the scan spans 20 ticks, so a match every
            other tick sees nearly the same points; paper mission, 9 seeds, 1 against 2:
            SLAM ATE alike (medians 2.0-2.9 cm both), 11 % less agent CPU).
        min_points: fewest accumulated hits for a match (12).
        gain: share of the match's correction applied (1.0).
        accept_margin: score improvement needed to accept a match (0).
        still_m, still_rad: update gating — no match until the odometry has moved this far
            [m] or turned this much [rad] since the last one (1 cm, 0.5°): a hovering UAV
            against a wall otherwise drifts along it (measured: 0.28 m in 10 s, two_rooms seed 1).
        max_drift_mps, max_yaw_drift_rps: the fastest the correction may change, a few times
            the estimator's drift (4 cm/s, 0.4°/s); ``dt_s``: the tick [s]. At 2 cm/s and
            0.2°/s (the defaults until session 19) a flow deck twice as poor as the model
            (``--flow-drift 2``: a velocity bias of 1-2.5 cm/s plus a 2 % scale error, i.e.
            about 3 cm/s flying straight) outran the correction: the pose fell out of the
            matcher's reach (about half the hole width) and the map was then redrawn from it.
            In-process, ``--flow-drift 2``, seeds 0-19: median agent 11.0 -> 6.6 cm, agents
            above 10 cm 32 -> 17 of 60, wall / UAV contacts 1 / 3 -> 0 / 0; tripled (6 cm/s,
            seeds 0-9) no better than doubled.
        contra_alpha, contra_occupied, contra_free: a hit ray's reading against a settled
            cell -- a wall at most ``contra_occupied`` (40, about seven hits) aimed brighter,
            or a cell at least ``contra_free`` aimed darker (256: never) -- updates it with
            ``contra_alpha`` (10) instead of ``alpha`` (0: off). Four beams that come back to
            the same wall tick after tick otherwise redraw it, within a few ticks at alpha 40,
            from wherever the pose has drifted; with its walls kept, the map holds the pose
            where they are. Eq. (1) is unchanged, and new walls get the full alpha. In-process
            (``python -m bench.sweep``), the paper mission with the flow deck's errors
            doubled (``--flow-drift 2``), seeds 0-19, the rate limit at 4 cm/s: median agent
            6.6 -> 4.95 cm, agents above 10 cm 17 -> 14 of 60, 0 contacts both; keeping
            settled free cells too (``contra_free`` 215) 4.35 cm and 12 of 60, but a thin
            jamb that grazing beams have cleared is then mapped too slowly when met head-on
            (``office`` seed 0: 4 wall contacts against 0). With the default flow deck, both
            changes together: the paper mission, seeds 0-59, median agent 1.77 cm, worst 7.3
            cm (session 18, seeds 0-119: 2.0 / 13.2 cm); the other plans, seeds 0-11, coverage
            86.9 -> 88.7 %, run-median 7.0 -> 7.8 cm (docs/results.md, session 19).
        seed: the matcher's random generator.
        phase_ticks: the map frame is the start frame shifted by under half a cell so that
            the walls of the first ``phase_ticks`` readings (5: half a second) lie on cell
            centres (:func:`grid_phase`; the shift is :attr:`offset`); these readings are
            not mapped, and the poses before are the estimator's (0: no shift).
        bias_tau_s, bias_max_mps, gyro_bias_tau_s, gyro_bias_max_rps: learning the flow
            deck's drift (0: off, the default). Each accepted match's correction, in the body
            frame, over ``bias_tau_s`` is added to a velocity bias (at most ``bias_max_mps``,
            3 cm/s) that every tick's prediction takes off, and its yaw correction over
            ``gyro_bias_tau_s`` to a yaw-rate bias (at most ``gyro_bias_max_rps``, 0.2°/s):
            an integral term beside the match's proportional one, so that where four beams
            cannot correct (flying straight into unmapped space) the pose stops following
            the bias. Measured in-process at 10 s / 10 s (``python -m bench.sweep --slam
            bias_tau_s=10 --slam gyro_bias_tau_s=10``): the paper mission, seeds 0-119,
            median agent 2.0 -> 1.7 cm, agents above 5 cm 26 -> 10 and above 10 cm 2 -> 0 of
            360 (worst 13.2 -> 9.6 cm), worst seed's coverage 96.75 -> 98.48 %, but wall
            contacts 0 -> 2 (seeds 8 and 32: agent 2 at the upper door jamb 10 s after its
            start, its SLAM within 4 cm); with the flow deck's bias doubled, seeds 0-9,
            median 7.5 -> 3.6 cm, above 10 cm 12 -> 4 of 30. The other plans, seeds 0-11:
            run-median ATE 7.0 -> 6.7 cm and coverage 86.9 -> 86.5 %, but a longer tail (the
            worst agent 29 -> 64 cm: office seed 11, a bias learnt from wrong matches
            carrying the pose away from an odometry 23 cm off) and UAV contacts 9 -> 13 (all
            in ``4debe413``). Hence off.
        bias_both_ways, bias_forget_s: the learner above, trusting only matches whose hits
            pin translation down both ways (:func:`constrained_both_ways`), and forgetting
            what it learnt over ``bias_forget_s`` (a bias learnt wrong fades; 0: never).
            Both off by default. Measured in-process with the defaults above and the
            learner at 10 s / 10 s (session 20): the paper mission with the flow deck's
            errors doubled, seeds 0-19, median agent 4.95 -> 3.72 cm, above 10 cm 14 -> 8
            of 60, worst 49.9 -> 35.7 cm, 0 contacts (forgetting over 60 s: 3.69 cm, 9 of
            60, worst 44.6 cm); but ``office``, seeds 0-11, wall contacts 4 -> 8 and a worst
            agent of 65.5 cm (seed 3, agent 1, whose learnt bias stayed under 1.2 cm/s: the
            trajectory changed and its SLAM lost the map where the defaults' did not, 11.8
            cm). Hence off: a poor flow deck in small rooms is where it helps.
        degenerate_ratio: when the accumulated scan's wall normals all point one way (J's
            eigenvalue ratio below this; see :func:`constrained_direction`), the match may
            move the pose only across those walls (0: off). Measured (4 agents, 240 s, seed
            0, office and three HouseExpo plans): SLAM ATE median per plan 10.8 / 19.5 /
            12.2 / 8.9 cm off, 6.6 / 14.7 / 6.3 / 9.4 cm at 0.2; two_rooms unchanged. The
            normals from each hit's 3 × 3 structure tensor instead of its own cell's gradient
            (in-process, ``python -m bench.sweep``): four plans × seeds 0-11, run-median ATE
            9.9 -> 9.1 cm (per plan 5.6 / 11.1 / 9.8 / 10.5 -> 5.5 / 9.2 / 8.9 / 12.2 cm),
            mean coverage 87.9 -> 87.4 %; paper mission seeds 0-119 alike (mean agent ATE
            2.96 / 2.99 cm, 5 of 360 agents above 10 cm both, the worst 11.5 / 17.7 cm).

    Measurements (``tests/test_slam.py``'s two-room simulation, 180 s at 0.3 m/s, 6 seeds,
    odometry ATE 0.10-0.35 m; mean / max SLAM ATE):
        * score: bilinear 0.054 / 0.104 (hole 0.4); nearest 0.163 / 0.323; quadratic
          B-spline 0.067 / 0.136 (hole 0.3) -- the B-spline is the only unbiased one when the
          map is built from the true poses (1 cm rms against 2.5 cm), but in closed loop it
          loses contrast and costs 2x.
        * hole width (bilinear): 0.3 m 0.038 / 0.067; 0.4 m 0.054 / 0.104; 0.6 m worse.
        * k (bilinear, hole 0.3): 15 0.038 / 0.066; 20 0.038 / 0.067; 30-40 worse and
          slower (the odometry's error inside the window grows); 10 worse (too few points).
        * alpha: 20 and 40 alike, 80 worse; gain 0.5 / accept margin 1.0: no better;
          warm-up 60 ticks no better than 20.
        * no-return clearing (here, 6 seeds, to 3.5 m): off 0.073 / 0.246, on 0.073 / 0.248,
          on with floor 127 or 90: 0.060 / 0.17. In the missions (in-process, paper mission
          seeds 0-59; four other plans, 4 agents, 240 s, seeds 0-5), off / floor 0 / 127 / 90:
          other plans' coverage 81.0 / 88.8 / 86.7 / 90.7 %, their wall + UAV contacts 17 /
          9 / 16 / 14; paper mission wall contacts 6 / 8 / 8 / 12, agents above 10 cm ATE 2 /
          5 / 2 / 4 of 180, every seed >= 95 % coverage in all four. The reach cut to 3.5 m
          instead (returns beyond it dropped too): other plans (seeds 0-2) 84.8 % against
          90.3 %, paper mission one seed at 93.2 %.
        * Known floor: with walls exactly on cell boundaries (a start pose at round
          coordinates in a world of round coordinates) the estimate snaps half a cell in
          x and y early on: a constant ~7 cm offset (bilinear's minimum sits on a cell centre).
          Measured on the paper mission, 30 seeds: `two_rooms` (wall faces near the agents'
          cell centres) median 2.5 cm; the same plan with 10 cm thick walls (faces on cell
          boundaries) median 6.5 cm, each agent off by a near-constant 4-5 cm per axis; 20 cm
          walls (faces near centres again, 10 seeds) 2.6 cm. Not fixed by the read: the
          B-spline gives 7.1 cm, and an exact read of the sampled trough (max over the four
          cells of value - slope x distance; unbiased and of the same depth at any sub-cell
          offset on a synthetic wall) 7.3 cm with more contacts -- the map, built from the
          snapped pose, follows it. Fixed by choosing the grid's phase instead
          (``phase_ticks``, :func:`grid_phase`): the walls the UAV starts against then lie on
          cell centres, whatever their place (in-process, ``python -m bench.sweep``): thick
          walls, seeds 0-9, run-median ATE 7.2 -> 3.1 cm, agents above 10 cm 5 -> 0 of 30;
          the paper mission, seeds 0-119, median agent 2.5 -> 2.0 cm, above 10 cm 5 -> 3 of
          360, the worst 17.7 -> 13.8 cm; four other plans, seeds 0-11, run-median 9.1 ->
          6.6 cm (office 5.5 -> 3.5, ``4debe413`` 9.2 -> 7.5, ``604846b5`` 8.9 -> 6.0,
          ``f841045c`` 12.2 -> 9.1 cm), coverage 87.4 % both. The cost: the agents' grids
          no longer share one lattice (the test layouts' starts lie whole cells apart), and
          ICP places neighbours a little later (paper mission, seeds 0-19: leaving the start
          1.1 s later on average; 58 instead of 60 of 60 agents leave with every neighbour
          placed).

    ROTATION: the four beams only form a scan when they sweep. The tour in the test turns
    90-180 degrees at every waypoint at up to 1 rad/s (about every 5-10 s) and that suffices;
    flying straight the SLAM tracks no better than the flow deck (and into unmapped space it
    follows it). The exploration controller should turn the UAV by at least 90 degrees (so the
    four beams cover every direction) at >= 0.5 rad/s -- within one 2 s accumulation window --
    at least every ~10 s, e.g. by rotating before it translates as the paper's control does.
    """

    def __init__(
        self,
        size: int = 100,
        cell_m: float = 0.1,
        k: int = 20,
        alpha: int = 40,
        hole_width_m: float = 0.3,
        clear_no_return: bool = True,
        max_range_m: float = 4.0,
        clear_range_m: float = 3.5,
        clear_floor: int = 127,
        sigma_xy_m: float = 0.05,
        sigma_theta_rad: float = math.radians(3.0),
        n_steps: int = 200,
        batch: int = 50,
        interp: str = "bilinear",
        warmup: int = 20,
        match_every: int = 2,
        min_points: int = 12,
        gain: float = 1.0,
        accept_margin: float = 0.0,
        seed: int = 0,
        still_m: float = 0.01,
        still_rad: float = math.radians(0.5),
        max_drift_mps: float = 0.04,
        max_yaw_drift_rps: float = 0.007,  # 0.4°/s
        dt_s: float = 0.1,
        degenerate_ratio: float = 0.2,
        phase_ticks: int = 5,
        bias_tau_s: float = 0.0,
        bias_max_mps: float = 0.03,
        gyro_bias_tau_s: float = 0.0,
        gyro_bias_max_rps: float = math.radians(0.2),
        bias_both_ways: bool = False,
        bias_forget_s: float = 0.0,
        contra_alpha: int = 10,
        contra_occupied: int = 40,
        contra_free: int = 256,
    ) -> None:
        self.size, self.cell_m = size, cell_m
        self.phase_ticks = min(phase_ticks, k, max(warmup, 0))
        #: where the start frame's origin lies in the map frame [m] (see :func:`grid_phase`)
        self.offset: tuple[float, float] = (0.0, 0.0)
        self.degenerate_ratio = degenerate_ratio
        self.grid = new_map(size)
        self.acc = ScanAccumulator(k)
        self.alpha, self.hole_width_m = alpha, hole_width_m
        self.clear_no_return, self.max_range_m = clear_no_return, max_range_m
        self.clear_range_m = min(clear_range_m, max_range_m)
        self.clear_floor = clear_floor
        self.sigma_xy_m, self.sigma_theta_rad = sigma_xy_m, sigma_theta_rad
        self.n_steps, self.batch, self.interp = n_steps, batch, interp
        self.warmup, self.match_every, self.min_points = warmup, match_every, min_points
        self.gain, self.accept_margin = gain, accept_margin
        self.rng = default_rng(seed)
        self.correction: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.ticks = 0
        self.last_score = float("nan")
        self.still_m, self.still_rad = still_m, still_rad
        self.max_drift_mps, self.max_yaw_drift_rps = max_drift_mps, max_yaw_drift_rps
        self.dt_s = dt_s
        self._last_match_tick = 0
        self._match_odom: tuple[float, float, float] | None = None
        self._pending: FloatArray | None = None
        self.bias_tau_s, self.bias_max_mps = bias_tau_s, bias_max_mps
        self.gyro_bias_tau_s, self.gyro_bias_max_rps = gyro_bias_tau_s, gyro_bias_max_rps
        self.bias_both_ways, self.bias_forget_s = bias_both_ways, bias_forget_s
        #: the estimator's drift as this SLAM has learnt it: body-frame velocity bias
        #: (vx, vy) [m/s] and yaw-rate bias [rad/s], taken off each tick's prediction
        self.bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.contra = (contra_alpha, contra_occupied, contra_free) if contra_alpha > 0 else None

    def _learn_bias(self, predicted: tuple[float, ...], corrected: tuple[float, ...]) -> None:
        """Integrate a match's correction into the drift estimate (see ``bias_tau_s``)."""
        bx, by, bg = self.bias
        if self.bias_tau_s > 0.0:
            c, s = math.cos(predicted[2]), math.sin(predicted[2])
            dx, dy = corrected[0] - predicted[0], corrected[1] - predicted[1]
            # the estimator moved the body too far by the bias: the match pulled it back
            bx -= (c * dx + s * dy) / self.bias_tau_s
            by -= (-s * dx + c * dy) / self.bias_tau_s
            n = math.hypot(bx, by)
            if n > self.bias_max_mps:
                bx, by = bx * self.bias_max_mps / n, by * self.bias_max_mps / n
        if self.gyro_bias_tau_s > 0.0:
            bg -= wrap_angle(corrected[2] - predicted[2]) / self.gyro_bias_tau_s
            bg = min(max(bg, -self.gyro_bias_max_rps), self.gyro_bias_max_rps)
        self.bias = (bx, by, bg)

    def _moved_since_match(self, odom: tuple[float, float, float]) -> bool:
        """Update gating: a UAV that has neither moved nor turned since the last match has no
        new geometry to match — its accumulated scan repeats the same few points, and the
        random walk would slide along whatever the four beams leave unconstrained."""
        last = self._match_odom
        if last is None:
            return True
        d = math.hypot(odom[0] - last[0], odom[1] - last[1])
        return d >= self.still_m or abs(wrap_angle(odom[2] - last[2])) >= self.still_rad

    def _rate_limited(
        self, pose: tuple[float, float, float], odom: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """The matched pose, with the correction's change since the last match bounded by
        how fast the estimator can drift (``max_drift_mps``, ``max_yaw_drift_rps``).

        The flow deck drifts a few millimetres a second and the gyro a few hundredths of a
        degree; a match that moves the correction faster is the random walk sliding along
        what four beams leave unconstrained (measured: a 17° slide in 10 s, two_rooms seed
        0). Bounding the rate keeps such slides to what the estimator could have done.
        """
        prev = compose(self.correction, odom)
        dt = max(self.ticks - self._last_match_tick, 1) * self.dt_s
        self._last_match_tick = self.ticks
        dx, dy = pose[0] - prev[0], pose[1] - prev[1]
        d = math.hypot(dx, dy)
        lim = self.max_drift_mps * dt
        if d > lim:
            dx, dy = dx * lim / d, dy * lim / d
        lim_th = self.max_yaw_drift_rps * dt
        dth = min(max(wrap_angle(pose[2] - prev[2]), -lim_th), lim_th)
        return (prev[0] + dx, prev[1] + dy, wrap_angle(prev[2] + dth))

    def step(
        self, ranges_m: FloatArray, odom_pose: tuple[float, float, float]
    ) -> tuple[float, ...]:
        """One tick. ``ranges_m``: (4,) front, back, left, right [m], nan = no return;
        ``odom_pose``: the estimator's (x, y, yaw) in its start frame. Returns the pose in the
        map frame (x [m], y [m], yaw [rad])."""
        pose = self.localise(ranges_m, odom_pose)
        self.integrate()
        return pose

    def localise(
        self, ranges_m: FloatArray, odom_pose: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """Steps 1-3 of :meth:`step`: the pose, without this tick's beams in the map yet.

        An agent flies on the pose at once and calls :meth:`integrate` after its setpoint
        has gone (the map then lags the pose by a fraction of a tick)."""
        self.integrate()  # the previous tick's beams, if the caller has not yet
        odom = (float(odom_pose[0]), float(odom_pose[1]), float(odom_pose[2]))
        r = np.asarray(ranges_m, dtype=np.float64)
        r = np.where(r > self.max_range_m, np.nan, r)
        # 1. sense
        self.acc.push(r, odom)
        self.ticks += 1
        if self.ticks == self.phase_ticks:  # the map frame: the start frame, shifted
            n = self.phase_ticks
            self.offset = grid_phase(
                self.acc.ranges[:n].astype(np.float64),
                self.acc.poses[:n].astype(np.float64),
                self.cell_m,
                self.acc.beam_angles,
            )
            # (no match before: phase_ticks <= warmup, so the correction was the identity)
            self.correction = (self.offset[0], self.offset[1], 0.0)
        # 2. predict
        pose = compose(self.correction, odom)
        bx, by, bg = self.bias
        if self.bias_forget_s > 0.0 and (bx or by or bg):  # a bias learnt wrong fades
            f = math.exp(-self.dt_s / self.bias_forget_s)
            bx, by, bg = bx * f, by * f, bg * f
            self.bias = (bx, by, bg)
        if bx or by or bg:  # take the learnt drift of this tick off, and keep it off
            c, s = math.cos(pose[2]), math.sin(pose[2])
            dt = self.dt_s
            pose = (
                pose[0] - (c * bx - s * by) * dt,
                pose[1] - (s * bx + c * by) * dt,
                wrap_angle(pose[2] - bg * dt),
            )
            self.correction = compose(pose, invert(odom))  # type: ignore[assignment]
        predicted = pose
        # 3. localise
        moved = self._moved_since_match(odom)
        if self.ticks > self.warmup and self.ticks % self.match_every == 0 and moved:
            _o, hits, _fo, _fd = self.acc.scan()
            if len(hits) >= self.min_points:
                self._match_odom = odom
                matched, self.last_score = match_scan(
                    self.grid,
                    self.cell_m,
                    hits,
                    pose,
                    self.rng,
                    self.sigma_xy_m,
                    self.sigma_theta_rad,
                    self.n_steps,
                    self.batch,
                    interp=self.interp,
                )
                if self.degenerate_ratio > 0.0:
                    u = constrained_direction(
                        self.grid,
                        self.cell_m,
                        transform_points(matched, hits),
                        self.degenerate_ratio,
                    )
                    if u is not None:  # slide only across the walls, not along them
                        dx, dy = matched[0] - pose[0], matched[1] - pose[1]
                        a = dx * u[0] + dy * u[1]
                        matched = (pose[0] + a * u[0], pose[1] + a * u[1], matched[2])
                g = self.gain
                if self.accept_margin > 0.0:
                    gp = padded(self.grid)
                    s0 = float(score_poses(gp, self.cell_m, hits, np.array([pose]), self.interp)[0])
                    g = g if s0 - self.last_score > self.accept_margin else 0.0
                pose = (
                    pose[0] + g * (matched[0] - pose[0]),
                    pose[1] + g * (matched[1] - pose[1]),
                    pose[2] + g * wrap_angle(matched[2] - pose[2]),
                )
                pose = self._rate_limited(pose, odom)
                self.correction = compose(pose, invert(odom))  # type: ignore[assignment]
                if (self.bias_tau_s > 0.0 or self.gyro_bias_tau_s > 0.0) and (
                    not self.bias_both_ways
                    or (
                        g > 0.0
                        and constrained_both_ways(
                            self.grid,
                            self.cell_m,
                            transform_points(matched, hits),
                            self.degenerate_ratio,
                        )
                    )
                ):
                    self._learn_bias(predicted, pose)
        self.pose = (pose[0], pose[1], pose[2])
        self._pending = r
        return self.pose

    def integrate(self) -> None:
        """Step 4 of :meth:`step`: the last localised tick's beams into the map (once)."""
        r = self._pending
        if r is None:
            return
        self._pending = None
        if self.ticks < self.phase_ticks:  # the grid's phase is not chosen yet
            return
        ok = np.isfinite(r)
        dirs = self.acc._dirs
        hits_b = dirs[ok] * r[ok][:, None]
        zeros = np.zeros_like(hits_b)
        fe = fo = None
        if self.clear_no_return and (~ok).any():
            fe = dirs[~ok] * self.clear_range_m
            fo = np.zeros_like(fe)
        update_map(
            self.grid,
            self.cell_m,
            self.pose,
            zeros,
            hits_b,
            self.alpha,
            self.hole_width_m,
            fe,
            fo,
            free_floor=self.clear_floor,
            contra=self.contra,
        )

    def state_bytes(self) -> int:
        """Bytes of algorithm state: map + accumulator + poses, the learnt bias and scalars
        (as on the drone)."""
        return int(self.grid.nbytes + self.acc.nbytes() + 4 * 3 * 3 + 4 * 8)
