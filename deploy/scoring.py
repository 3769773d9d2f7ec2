"""The mission scored against truth: the monitor's (and `deploy.local`'s) :class:`Scorer`.

It keeps the ground-truth coverage, the trajectories and the agents' latest maps, message by
message, and builds the :class:`~deploy.summary.Summary`, section by section. Malformed
messages are the caller's to count (``Scorer.rejected``); the summary's
``rejected_messages`` adds the monitor's, the world's (``Truth.rejected_messages``) and
every agent incarnation's (their telemetry). No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from deploy.fault_observer import FaultObserver
from deploy.metrics import CoverageTruth, map_scores, rmse, to_frame, true_transform, wall_samples
from deploy.summary import (
    AgentSummary,
    CoverageSummary,
    FaultsSummary,
    IcpPair,
    IcpSummary,
    OptionsSummary,
    RadioSummary,
    RejectedBy,
    SafetySummary,
    Summary,
)
from deploy.tick_rows import TickRows, TickTable
from protocol import map_window
from protocol.geometry import transform_error_m_rad
from protocol.messages import TICK_S, RadioCounters, Telemetry, Truth
from world.faults import FaultSchedule
from world.worldfile import World

#: over CRTP an agent's ticks follow its Crazyflie's log clock (the bridge numbers frames by
#: it, a tick off at times), not the world's: its last pose may come a couple of ticks short
CRTP_TICK_SLACK = 2
COVERAGE_EVERY_TICKS = 10


@dataclass(frozen=True)
class Mission:
    """What is scored: the world, the swarm's size, the seed, the faults, the link, the
    onboard flown (its name, and its explorer's: `agent.loader`) and the other options the
    summary records."""

    world: World
    n_agents: int
    seed: int
    faults: FaultSchedule | None = None
    link: str = "direct"  # how agents reach their UAVs: "direct" or "crtp"
    onboard: str = "paper"
    explorer: str | None = None
    options: OptionsSummary = field(default_factory=OptionsSummary)


def onboard_label(mission: Mission) -> str:
    """The onboard flown, in words: its name, and its explorer's."""
    if mission.explorer is None:
        return mission.onboard
    return f"{mission.onboard}, explorer {mission.explorer}"


@dataclass
class AgentTrack:
    """What the monitor knows of one agent."""

    poses: TickRows = field(default_factory=TickRows)  # its pose estimates by tick
    last: Telemetry | None = None
    slam_map: np.ndarray | None = None
    coverage_map: np.ndarray | None = None
    error: str | None = None  # the line that stopped its onboard


class Scorer:
    """Accumulates truth and telemetry; builds the summary."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.world = mission.world
        self.n = mission.n_agents
        self.starts = mission.world.starts[: self.n]
        self.coverage = CoverageTruth(mission.world)
        self.truth_poses = TickRows()
        self.truth_est = TickRows()
        self.last_truth: Truth | None = None
        self.series: list[list[float]] = []
        self.agents = [AgentTrack() for _ in range(self.n)]
        #: the last coverage sample's (time [s], bytes each agent sent) and the largest rate
        #: [B/s] one agent sent at between two samples so far
        self.bytes_last: tuple[float, np.ndarray] | None = None
        self.max_rate = 0.0
        self.min_dist = math.inf
        #: per agent: the tick its UAV last came down on the floor, while it lies there
        self.down_tick: list[int | None] = [None] * self.n
        self.rejected = 0
        self.world_rejected = 0
        self.faults = FaultObserver(mission.faults or FaultSchedule(), self.starts)

    def on_truth(self, msg: Truth) -> None:
        if len(msg.poses) != self.n or len(msg.est) != self.n or len(msg.alive) != self.n:
            self.rejected += 1
            return
        poses = np.asarray(msg.poses, dtype=np.float64)
        alive = np.asarray(msg.alive, dtype=bool)
        self.truth_poses[msg.tick] = poses
        self.truth_est[msg.tick] = np.asarray(msg.est, dtype=np.float64)
        self.last_truth = msg
        self.world_rejected = msg.rejected_messages
        self.faults.on_truth(msg)
        self.coverage.update(poses, alive)
        airborne = np.ones(self.n, dtype=bool)
        if len(msg.airborne) == self.n:
            airborne = np.asarray(msg.airborne, dtype=bool)
            for i in range(self.n):
                if not airborne[i] and self.down_tick[i] is None:
                    self.down_tick[i] = msg.tick
                elif airborne[i]:
                    self.down_tick[i] = None
        if self.n >= 2:
            # a UAV lying on the floor is nobody's neighbour in the air
            d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
            d[~airborne, :] = np.inf
            d[:, ~airborne] = np.inf
            np.fill_diagonal(d, np.inf)
            self.min_dist = min(self.min_dist, float(d.min()))
        if msg.tick % COVERAGE_EVERY_TICKS == 0 or msg.final:
            self.series.append([round(msg.t_s, 3), round(self.coverage.fraction, 5)])
        if msg.tick % COVERAGE_EVERY_TICKS == 0 and len(msg.radio_bytes_by_uav) == self.n:
            self._bytes_sample(msg.t_s, np.asarray(msg.radio_bytes_by_uav, dtype=np.float64))

    def _bytes_sample(self, t1: float, b1: np.ndarray) -> None:
        """Each agent's bytes sent by ``t1`` [s]: the largest rate since the last sample."""
        if self.bytes_last is not None:
            t0, b0 = self.bytes_last
            if t1 > t0:
                self.max_rate = max(self.max_rate, float(np.max(b1 - b0)) / (t1 - t0))
        self.bytes_last = (t1, b1)

    def on_telemetry(self, msg: Telemetry) -> None:
        if msg.uav >= self.n:
            self.rejected += 1
            return
        a = self.agents[msg.uav]
        if msg.error is not None:  # its onboard has failed: the pose is no estimate
            a.error = msg.error
            return
        if a.last is not None and self.faults.is_restart(msg.uav, a.last, msg):
            self.faults.begin_incarnation(
                msg.uav, msg.tick, self._truth_pose(msg.uav, msg.tick), a.last
            )
        self.faults.set_map_offset(msg.uav, msg.tick, msg.map_offset)
        a.poses[msg.tick] = msg.pose
        a.last = msg
        self.faults.check_alignment(msg)
        if self.mission.faults is not None:
            self.faults.check_others(msg, self.truth_poses.get(msg.tick))
        if msg.slam_map is not None or msg.coverage_map is not None:
            slam_map, coverage_map = map_window.full_maps(msg)
            if slam_map is not None:
                a.slam_map = slam_map
            if coverage_map is not None:
                a.coverage_map = coverage_map

    def _truth_pose(self, i: int, tick: int) -> np.ndarray:
        """Agent ``i``'s true pose at ``tick`` (or the latest before it, else its start)."""
        if tick in self.truth_poses:
            return self.truth_poses[tick][i]
        before = [t for t in self.truth_poses if t <= tick]
        return self.truth_poses[max(before)][i] if before else self.starts[i]

    def telemetry_caught_up(self) -> bool:
        """Whether every live agent's telemetry has reached the last truth tick."""
        return not self.telemetry_behind()

    def telemetry_behind(self) -> dict[int, int | None]:
        """``{agent: its last telemetry tick}`` of the live agents not at the last truth tick."""
        if self.last_truth is None:
            return {}
        out: dict[int, int | None] = {}
        for i, a in enumerate(self.agents):
            # the world's word on who is alive: an agent's liveliness token may vanish before
            # its last telemetry arrives (they travel separately)
            # (pose telemetry comes on even ticks: the last even tick is the one to wait for)
            due = self.last_truth.tick - self.last_truth.tick % 2
            if self.mission.link == "crtp":
                due -= CRTP_TICK_SLACK
            if self.last_truth.alive[i] and (a.last is None or a.last.tick < due):
                out[i] = None if a.last is None else a.last.tick
        return out

    # -- the summary, section by section ------------------------------------------------------

    def summary(self, wall_seconds: float) -> Summary:
        lt = self.last_truth
        sim_seconds = lt.t_s if lt is not None else 0.0
        per_agent = self._per_agent()
        agents_rejected = [a.rejected_messages for a in per_agent]
        return Summary(
            world=self.world.name,
            agents=self.n,
            seed=self.mission.seed,
            options=self.mission.options,
            interrupted=self._interrupted(),
            sim_seconds=round(sim_seconds, 3),
            wall_seconds=round(wall_seconds, 3),
            realtime_factor=round(sim_seconds / wall_seconds, 3) if wall_seconds > 0 else 0.0,
            coverage=self._coverage(),
            per_agent=per_agent,
            icp=self._icp(),
            radio=self._radio(),
            safety=self._safety(),
            rejected_messages=self.rejected + self.world_rejected + sum(agents_rejected),
            rejected_by=RejectedBy(self.rejected, self.world_rejected, agents_rejected),
            faults=self._faults(),
            link=self.mission.link,
            onboard=self.mission.onboard,
            explorer=self.mission.explorer,
        )

    def _interrupted(self) -> bool:
        """Whether the mission ended before its last tick (a world stopped early still sends
        a final truth: its tick is short of the duration asked for, where that is known)."""
        lt, duration = self.last_truth, self.mission.options.duration_s
        if lt is None or not lt.final:
            return True
        return duration is not None and lt.tick < round(duration / TICK_S)

    def _faults(self) -> FaultsSummary | None:
        if self.mission.faults is None:
            return None
        end_tick = self.last_truth.tick if self.last_truth is not None else 0
        return self.faults.summary(self.truth_poses, self.series, end_tick)

    def _coverage(self) -> CoverageSummary:
        regions, area = self.coverage.unseen_regions()
        return CoverageSummary(
            final=round(self.coverage.fraction, 5),
            t50_s=self._time_to(0.5),
            t90_s=self._time_to(0.9),
            series=self.series,
            unseen_regions=regions,
            unseen_m2=round(area, 2),
        )

    def _time_to(self, threshold: float) -> float | None:
        """The first time [s] of the coverage series at or above ``threshold``."""
        for t, f in self.series:
            if f >= threshold:
                return t
        return None

    def _per_agent(self) -> list[AgentSummary]:
        samples = None  # the world's wall samples, the same for every map scored
        truth = _Truth(self.truth_poses.table(), self.truth_est.table())
        out = []
        for i, a in enumerate(self.agents):
            precision = wall_cov = None
            if a.slam_map is not None and a.last is not None:
                if samples is None:
                    samples = wall_samples(self.world)
                origin = self.faults.origin_at(i, a.last.tick)
                precision, wall_cov = map_scores(
                    self.world, a.slam_map, a.last.cell_m, origin, samples
                )
            out.append(self._agent(i, precision, wall_cov, truth))
        return out

    def _agent(
        self, i: int, precision: float | None, wall_cov: float | None, truth: _Truth
    ) -> AgentSummary:
        a, lt = self.agents[i], self.last_truth
        last = a.last
        own = a.poses.table()
        ate, ate_odo = self._ate(i, own, truth)
        return AgentSummary(
            id=i,
            alive_at_end=bool(lt.alive[i]) if lt is not None else False,
            distance_m=round(_distance(truth.poses, i), 3),
            ate_rmse_m=ate,
            odometry_ate_rmse_m=ate_odo,
            map_precision=precision,
            map_wall_coverage=wall_cov,
            radio_packets_sent=last.radio_packets_sent if last else 0,
            radio_bytes_sent=last.radio_bytes_sent if last else 0,
            radio_packets_received=last.radio_packets_received if last else 0,
            state_bytes=last.state_bytes if last else 0,
            rejected_messages=(last.rejected_messages if last else 0)
            + int(self.faults.earlier_rejected[i]),
            # lockstep: ticks the world stepped without this agent's answer while it was
            # alive (non-zero: the run is no longer the seed's alone)
            missed_setpoints=int(lt.missed_setpoints[i])
            if lt is not None and len(lt.missed_setpoints) == self.n
            else 0,
            pose_samples=int(truth.poses.holds(own.ticks).sum()),
            error=a.error,
            late_setpoints=_of(lt.late_setpoints if lt is not None else (), i, self.n),
            discarded_setpoints=_of(lt.discarded_setpoints if lt is not None else (), i, self.n),
            down_at_s=_seconds(self.down_tick[i]),
            rssi_holds=last.rssi_holds if last else 0,
            rssi_hold_s=round(last.rssi_hold_ticks * TICK_S, 3) if last else 0.0,
            rssi_slow_s=round(last.rssi_slow_ticks * TICK_S, 3) if last else 0.0,
        )

    def _icp(self) -> IcpSummary:
        """Each agent's last transforms against the true ones between the map frames."""
        pairs = []
        for i, a in enumerate(self.agents):
            last = a.last
            if last is None:
                continue
            for j, x, y, th in last.transforms:
                j = int(j)
                if 0 <= j < self.n and j != i:
                    truth = true_transform(
                        self.faults.origin_at(i, last.tick), self.faults.origin_at(j, last.tick)
                    )
                    te, re = transform_error_m_rad(np.array([x, y, th]), truth)
                    pairs.append(IcpPair(i, j, round(te, 4), round(math.degrees(re), 3)))
        return IcpSummary(
            pairs=pairs,
            trans_err_m_median=_median([p.trans_err_m for p in pairs]),
            rot_err_deg_median=_median([p.rot_err_deg for p in pairs]),
        )

    def _radio(self) -> RadioSummary:
        r = self.last_truth.radio if self.last_truth is not None else RadioCounters()
        return RadioSummary(
            packets_sent=r.sent,
            packets_delivered=r.delivered,
            packets_dropped=r.dropped,
            oversize_dropped=r.oversize,
            budget_dropped=r.budget,
            collided=r.collided,
            lost=r.lost,
            max_bytes_per_s_per_agent=round(self.max_rate, 2),
            deliveries_per_packet=round(r.delivered / r.sent, 3) if r.sent else None,
        )

    def _safety(self) -> SafetySummary:
        lt = self.last_truth
        return SafetySummary(
            wall_contacts=lt.wall_contacts if lt is not None else 0,
            uav_contacts=lt.uav_contacts if lt is not None else 0,
            uav_min_distance_m=round(self.min_dist, 4) if math.isfinite(self.min_dist) else None,
        )

    def _ate(self, i: int, own: TickTable, truth: _Truth) -> tuple[float | None, float | None]:
        """RMSE [m] of the agent's SLAM and flow-deck positions (``own``: its estimates) in its
        map frame(s)."""
        held = truth.poses.holds(own.ticks)
        at = own.ticks[held]
        if not len(at):
            return None, None
        ticks = at.tolist()
        world = truth.poses.rows[truth.poses.index(at), i, :2]
        origins = [self.faults.origin_at(i, t) for t in ticks]
        true = np.empty_like(world)
        k = 0
        while k < len(ticks):  # one transform per incarnation (its map origin), not per tick
            j = k + 1
            while j < len(ticks) and origins[j] is origins[k]:
                j += 1
            true[k:j] = to_frame(origins[k], world[k:j])
            k = j
        est_slam = own.rows[held]
        # the flow deck's pose is in the start frame: into the map frame, by the map offset
        est_odo = truth.est.rows[truth.est.index(at), i, :2]
        est_odo = est_odo + np.array([self.faults.offset_at(i, t)[:2] for t in ticks])
        r1 = rmse(est_slam[:, :2] - true[:, :2])
        r2 = rmse(est_odo[:, :2] - true[:, :2])
        return (round(r1, 4) if r1 is not None else None, round(r2, 4) if r2 is not None else None)


def _seconds(tick: int | None) -> float | None:
    """The time [s] of ``tick``; None for None."""
    return None if tick is None else round(tick * TICK_S, 3)


def _of(counts: tuple[int, ...], i: int, n: int) -> int:
    """Agent ``i``'s count of a per-UAV list of the truth (0 when it has not ``n`` items)."""
    return int(counts[i]) if len(counts) == n else 0


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


@dataclass(frozen=True)
class _Truth:
    """The true poses and flow-deck estimates of every tick, as tables (`TickRows.table`)."""

    poses: TickTable
    est: TickTable


def _distance(truth: TickTable, i: int) -> float:
    """The length [m] of UAV ``i``'s true path."""
    if len(truth.ticks) < 2:
        return 0.0
    xy = truth.rows[:, i, :2]
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())
