"""The monitor process: scores the mission against truth and writes the run's files.

It subscribes to truth and to every agent's telemetry, keeps the ground-truth coverage,
the trajectories and the agents' latest maps, publishes progress for the launcher, and at
the end (the world's final tick, the world vanishing, or SIGTERM/SIGINT) writes
``summary.json`` — every key of the contract, null where nothing defines it yet — then the
Rerun recording and ``report.png``. Malformed messages are counted and dropped; the
summary's ``rejected_messages`` adds the monitor's, the world's (an eighth element of
``Truth.radio``) and every agent incarnation's (their telemetry) rejections.

With ``--faults FILE`` the summary's ``faults`` section lists what the schedule injects and
what the monitor observed: the world dropping and re-admitting agents (``Truth.alive``),
restarted agents (a new incarnation: its telemetry counters start again after a scheduled
restart; its map frame is its true pose there), their re-alignments (the first transform,
either way, within ``REALIGN_TOL_M`` of the truth), and per window fault the radio counters,
the coverage gain, the distance flown and the agents' re-synchronisation after the window
(the first time each agent places every other live agent within ``RESYNC_TOL_M``). The
launcher adds what it did (process faults, with wall-clock detection latencies).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from deploy.metrics import (
    CoverageTruth,
    map_scores,
    rmse,
    to_frame,
    transform_error,
    true_transform,
    wall_samples,
)
from protocol import keys
from protocol.lifecycle import OneLineParser, die_with_parent, profiled, stop_on_signals
from protocol.messages import MessageError, Telemetry, Truth, decode_as
from protocol.zconfig import PEER_LISTEN_HELP, open_client
from world.faults import FaultError, FaultSchedule, load_faults
from world.worldfile import World, WorldError, load_world

FINAL_TELEMETRY_WAIT_S = 10.0  # only waited when an agent alive at the end is behind
#: over CRTP an agent's ticks follow its Crazyflie's log clock (the bridge numbers frames by
#: it, a tick off at times), not the world's: its last pose may come a couple of ticks short
CRTP_TICK_SLACK = 2
NO_TRUTH_TIMEOUT_S = 120.0
COVERAGE_EVERY_TICKS = 10
TRUTH_LOG_EVERY = 2  # ticks between true poses in the recording
DT_S = 0.1
REALIGN_TOL_M = 0.2
RESYNC_TOL_M = 0.3


def progress_key(run: str) -> str:
    return keys.progress(run)


@dataclass
class AgentTrack:
    """What the monitor knows of one agent."""

    poses: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    last: Telemetry | None = None
    slam_map: np.ndarray | None = None
    coverage_map: np.ndarray | None = None
    alive: bool = False
    seen_alive: bool = False


class FaultObserver:
    """What the monitor observes of a fault schedule (see the module docstring). No I/O."""

    def __init__(self, schedule: FaultSchedule, starts: np.ndarray) -> None:
        n = len(starts)
        self.schedule = schedule
        self.n = n
        #: per agent, ``(first tick, origin pose in the world frame)`` of each incarnation
        self.origins: list[list[tuple[int, np.ndarray]]] = [
            [(0, np.asarray(starts[i], dtype=np.float64).copy())] for i in range(n)
        ]
        #: per agent and incarnation, its start pose (world) and its map offset (telemetry)
        self.starts: list[list[np.ndarray]] = [[o[0][1].copy()] for o in self.origins]
        self.offsets: list[list[tuple[float, ...]]] = [[(0.0, 0.0)] for _ in range(n)]
        self.earlier_rejected = np.zeros(n, dtype=np.int64)
        self.transitions: list[dict[str, Any]] = []
        self.restarts: list[dict[str, Any]] = []
        self.realignments: list[dict[str, Any]] = []
        self._watch: dict[tuple[int, int], tuple[int, float]] = {}  # (i, j) -> (restart tick, t)
        self._alive: tuple[bool, ...] | None = None
        self.radio: dict[int, tuple[int, ...]] = {}
        self.contacts: dict[int, int] = {}
        self.others_err: list[dict[int, tuple[float, int]]] = [{} for _ in range(n)]

    def offset_at(self, i: int, tick: int) -> tuple[float, ...]:
        """Agent ``i``'s map offset (its map frame less its start frame) at ``tick``."""
        return self.offsets[i][self._incarnation(i, tick)]

    def _incarnation(self, i: int, tick: int) -> int:
        """Which of agent ``i``'s incarnations holds ``tick`` (the first for earlier ticks)."""
        return max([0] + [n for n, (first, _) in enumerate(self.origins[i]) if first <= tick])

    def origin_at(self, i: int, tick: int) -> np.ndarray:
        """The world pose of agent ``i``'s map origin for its incarnation at ``tick``."""
        return self.origins[i][self._incarnation(i, tick)][1]

    def on_truth(self, msg: Truth) -> None:
        if self._alive is not None:
            for i, (was, now) in enumerate(zip(self._alive, msg.alive, strict=True)):
                if was != now:
                    self.transitions.append(
                        {"agent": i, "alive": bool(now), "at_s": round(msg.t_s, 3)}
                    )
        self._alive = msg.alive
        self.radio[msg.tick] = tuple(msg.radio)
        self.contacts[msg.tick] = msg.wall_contacts

    def is_restart(self, i: int, prev: Telemetry, msg: Telemetry) -> bool:
        """Whether ``msg`` comes from a new process of agent ``i`` (after ``prev``)."""
        if msg.tick <= prev.tick:
            return False
        due = sum(1 for t in self.schedule.restarts_of(i) if t <= msg.tick * DT_S + 1e-9)
        if due <= len(self.origins[i]) - 1:
            return False
        return (
            msg.radio_packets_sent < prev.radio_packets_sent
            or msg.radio_packets_received < prev.radio_packets_received
        )

    def set_map_offset(self, i: int, tick: int, offset: tuple[float, ...]) -> None:
        """Agent ``i``'s map frame is its start frame shifted by ``offset`` (telemetry's
        ``map_offset``): the origin of the incarnation at ``tick`` moves with it."""
        k = self._incarnation(i, tick)
        start = self.starts[i][k]
        if self.offsets[i][k] == offset:
            return
        self.offsets[i][k] = offset
        c, s = math.cos(start[2]), math.sin(start[2])
        ox, oy = -offset[0], -offset[1]  # the map origin, in the start frame
        moved = np.array([start[0] + c * ox - s * oy, start[1] + s * ox + c * oy, start[2]])
        self.origins[i][k] = (self.origins[i][k][0], moved)

    def begin_incarnation(self, i: int, tick: int, origin: np.ndarray, prev: Telemetry) -> None:
        self.origins[i].append((tick, np.asarray(origin, dtype=np.float64).copy()))
        self.starts[i].append(self.origins[i][-1][1].copy())
        self.offsets[i].append((0.0, 0.0))
        self.earlier_rejected[i] += prev.rejected_messages
        t = tick * DT_S
        self.restarts.append({"agent": i, "first_telemetry_s": round(t, 3)})
        for j in range(self.n):
            if j != i:
                self._watch[(i, j)] = (tick, t)
                self._watch[(j, i)] = (tick, t)

    def check_alignment(self, msg: Telemetry) -> None:
        """Record the first good transform of a pair watched since a restart."""
        if not self._watch:
            return
        i = msg.uav
        for j, x, y, th in msg.transforms:
            key = (i, int(j))
            w = self._watch.get(key)
            if w is None or msg.tick < w[0] or not 0 <= key[1] < self.n:
                continue
            truth = true_transform(self.origin_at(i, msg.tick), self.origin_at(key[1], msg.tick))
            te, re = transform_error(np.array([x, y, th]), truth)
            if te <= REALIGN_TOL_M:
                del self._watch[key]
                self.realignments.append(
                    {
                        "agent": i,
                        "with": key[1],
                        "at_s": round(msg.tick * DT_S, 3),
                        "after_restart_s": round(msg.tick * DT_S - w[1], 3),
                        "trans_err_m": round(te, 4),
                        "rot_err_deg": round(re, 3),
                    }
                )

    def check_others(self, msg: Telemetry, truth: np.ndarray | None) -> None:
        """Error of the agent's belief of the others' positions (its map frame) against truth."""
        if truth is None:
            return
        i = msg.uav
        origin = self.origin_at(i, msg.tick)
        worst, count = 0.0, 0
        for o in msg.others:
            j = int(o[0])
            if not 0 <= j < self.n or j == i:
                continue
            true_j = to_frame(origin, truth[j : j + 1, :2])[0]
            worst = max(worst, float(math.hypot(o[1] - true_j[0], o[2] - true_j[1])))
            count += 1
        self.others_err[i][msg.tick] = (worst, count)

    def summary(
        self, truth_poses: dict[int, np.ndarray], series: list[list[float]], end_tick: int
    ) -> dict[str, Any]:
        windows = []
        for f in self.schedule.faults:
            if f.kind in ("kill", "restart", "freeze"):
                continue
            t0 = round(f.start_s / DT_S)
            t1 = min(round(f.end_s / DT_S), end_tick) if math.isfinite(f.end_s) else end_tick
            if t0 > end_tick:
                windows.append({"index": f.index, "kind": f.kind, "reached": False})
                continue
            # the counters of tick k include what was delivered at k: the window is [t0, t1)
            r0, r1 = self._at(self.radio, t0 - 1), self._at(self.radio, t1 - 1)
            c0, c1 = _series_at(series, t0 * DT_S), _series_at(series, t1 * DT_S)
            ticks = [t for t in sorted(truth_poses) if t0 <= t <= t1]
            dist = [0.0] * self.n
            if len(ticks) >= 2:
                xy = np.array([truth_poses[t][:, :2] for t in ticks])
                dist = np.hypot(*np.diff(xy, axis=0).transpose(2, 0, 1)).sum(axis=0).tolist()
            w: dict[str, Any] = {
                "index": f.index,
                "kind": f.kind,
                "reached": True,
                "delivered": _diff(r0, r1, 1),
                "lost": _diff(r0, r1, 6),
                "coverage_gain": round(c1 - c0, 5) if c0 is not None and c1 is not None else None,
                "distance_m": [round(float(d), 3) for d in dist],
                "wall_contacts": self.contacts.get(t1, 0) - self.contacts.get(t0, 0),
            }
            if f.kind in ("loss", "burst", "partition", "blackout") and t1 < end_tick:
                w["resync_after_s"] = [self._resync(i, t1) for i in range(self.n)]
            windows.append(w)
        return {
            "injected": self.schedule.describe(),
            "observed": {
                "world_transitions": self.transitions,
                "restarts": self.restarts,
                "realignments": self.realignments,
                "windows": windows,
            },
        }

    def _resync(self, i: int, t1: int) -> float | None:
        """Seconds after tick ``t1`` until agent ``i`` placed every other agent well."""
        want = self.n - 1
        for t in sorted(self.others_err[i]):
            if t < t1:
                continue
            worst, count = self.others_err[i][t]
            if count >= want and worst <= RESYNC_TOL_M:
                return round((t - t1) * DT_S, 3)
        return None

    @staticmethod
    def _at(hist: dict[int, tuple[int, ...]], tick: int) -> tuple[int, ...] | None:
        if tick in hist:
            return hist[tick]
        before = [t for t in hist if t <= tick]
        return hist[max(before)] if before else None


def _diff(a: tuple[int, ...] | None, b: tuple[int, ...] | None, k: int) -> int | None:
    if a is None or b is None or len(a) <= k or len(b) <= k:
        return None
    return int(b[k] - a[k])


def _series_at(series: list[list[float]], t_s: float) -> float | None:
    best = None
    for t, f in series:
        if t <= t_s + 1e-9:
            best = f
    return best


class Scorer:
    """Accumulates truth and telemetry; builds the summary. No I/O."""

    def __init__(
        self,
        world: World,
        n_agents: int,
        seed: int,
        faults: FaultSchedule | None = None,
        link: str = "direct",
    ) -> None:
        self.link = link
        self.world = world
        self.n = n_agents
        self.seed = seed
        self.starts = world.starts[:n_agents]
        self.coverage = CoverageTruth(world)
        self.truth_poses: dict[int, np.ndarray] = {}
        self.truth_est: dict[int, np.ndarray] = {}
        self.last_truth: Truth | None = None
        self.series: list[list[float]] = []
        self.agents = [AgentTrack() for _ in range(n_agents)]
        self.bytes_hist: list[tuple[float, np.ndarray]] = []
        self.min_dist = math.inf
        self.rejected = 0
        self.world_rejected = 0
        self.final = False
        self.schedule = faults
        self.faults = FaultObserver(faults or FaultSchedule(), self.starts)

    def on_truth(self, msg: Truth) -> None:
        if len(msg.poses) != self.n or len(msg.est) != self.n or len(msg.alive) != self.n:
            self.rejected += 1
            return
        poses = np.asarray(msg.poses, dtype=np.float64)
        alive = np.asarray(msg.alive, dtype=bool)
        self.truth_poses[msg.tick] = poses
        self.truth_est[msg.tick] = np.asarray(msg.est, dtype=np.float64)
        self.last_truth = msg
        if len(msg.radio) > 7:
            self.world_rejected = int(msg.radio[7])
        self.faults.on_truth(msg)
        self.coverage.update(poses, alive)
        if self.n >= 2:
            d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            self.min_dist = min(self.min_dist, float(d.min()))
        if msg.tick % COVERAGE_EVERY_TICKS == 0 or msg.final:
            self.series.append([round(msg.t_s, 3), round(self.coverage.fraction, 5)])
        if msg.tick % COVERAGE_EVERY_TICKS == 0 and len(msg.radio_bytes_by_uav) == self.n:
            self.bytes_hist.append((msg.t_s, np.asarray(msg.radio_bytes_by_uav, dtype=np.float64)))
        self.final = self.final or msg.final

    def on_telemetry(self, msg: Telemetry) -> None:
        if msg.uav >= self.n:
            self.rejected += 1
            return
        a = self.agents[msg.uav]
        if a.last is not None and self.faults.is_restart(msg.uav, a.last, msg):
            self.faults.begin_incarnation(
                msg.uav, msg.tick, self._truth_pose(msg.uav, msg.tick), a.last
            )
        self.faults.set_map_offset(msg.uav, msg.tick, msg.map_offset)
        a.poses[msg.tick] = msg.pose
        a.last = msg
        self.faults.check_alignment(msg)
        if self.schedule is not None:
            self.faults.check_others(msg, self.truth_poses.get(msg.tick))
        size = msg.map_size
        if msg.slam_map is not None and size > 0 and len(msg.slam_map) == size * size:
            a.slam_map = np.frombuffer(msg.slam_map, dtype=np.uint8).reshape(size, size)
        if msg.coverage_map is not None and size > 0 and len(msg.coverage_map) == size * size:
            a.coverage_map = np.frombuffer(msg.coverage_map, dtype=np.uint8).reshape(size, size)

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
            if self.link == "crtp":
                due -= CRTP_TICK_SLACK
            if self.last_truth.alive[i] and (a.last is None or a.last.tick < due):
                out[i] = None if a.last is None else a.last.tick
        return out

    def _times(self, threshold: float) -> float | None:
        for t, f in self.series:
            if f >= threshold:
                return t
        return None

    def summary(self, wall_seconds: float) -> dict[str, Any]:
        lt = self.last_truth
        sim_seconds = lt.t_s if lt is not None else 0.0
        per_agent: list[dict[str, Any]] = []
        pairs: list[dict[str, Any]] = []
        samples = None  # the world's wall samples, the same for every map scored
        for i, a in enumerate(self.agents):
            ate, ate_odo = self._ate(i)
            precision = wall_cov = None
            if a.slam_map is not None and a.last is not None:
                origin = self.faults.origin_at(i, a.last.tick)
                if samples is None:
                    samples = wall_samples(self.world)
                precision, wall_cov = map_scores(
                    self.world, a.slam_map, a.last.cell_m, origin, samples
                )
            last = a.last
            per_agent.append(
                {
                    "id": i,
                    "alive_at_end": bool(lt.alive[i]) if lt is not None else False,
                    "distance_m": round(self._distance(i), 3),
                    "ate_rmse_m": ate,
                    "odometry_ate_rmse_m": ate_odo,
                    "map_precision": precision,
                    "map_wall_coverage": wall_cov,
                    "radio_packets_sent": last.radio_packets_sent if last else 0,
                    "radio_bytes_sent": last.radio_bytes_sent if last else 0,
                    "radio_packets_received": last.radio_packets_received if last else 0,
                    "state_bytes": last.state_bytes if last else 0,
                    "rejected_messages": (last.rejected_messages if last else 0)
                    + int(self.faults.earlier_rejected[i]),
                    # lockstep: ticks the world stepped without this agent's answer while it
                    # was alive (non-zero: the run is no longer the seed's alone)
                    "missed_setpoints": int(lt.missed_setpoints[i])
                    if lt is not None and len(lt.missed_setpoints) == self.n
                    else 0,
                    "pose_samples": sum(1 for t in a.poses if t in self.truth_poses),
                }
            )
            if last is not None:
                for j, x, y, th in last.transforms:
                    j = int(j)
                    if 0 <= j < self.n and j != i:
                        truth = true_transform(
                            self.faults.origin_at(i, last.tick),
                            self.faults.origin_at(j, last.tick),
                        )
                        te, re = transform_error(np.array([x, y, th]), truth)
                        pairs.append(
                            {
                                "i": i,
                                "j": j,
                                "trans_err_m": round(te, 4),
                                "rot_err_deg": round(re, 3),
                            }
                        )
        radio = lt.radio if lt is not None else (0,) * 7
        radio = tuple(radio) + (0,) * (7 - len(radio))
        return {
            "world": self.world.name,
            "agents": self.n,
            "seed": self.seed,
            "sim_seconds": round(sim_seconds, 3),
            "wall_seconds": round(wall_seconds, 3),
            "realtime_factor": round(sim_seconds / wall_seconds, 3) if wall_seconds > 0 else 0.0,
            "wall_phases": None,  # the launcher knows them (start-up, mission, shut-down)
            "coverage": {
                "final": round(self.coverage.fraction, 5),
                "t50_s": self._times(0.5),
                "t90_s": self._times(0.9),
                "series": self.series,
            },
            "per_agent": per_agent,
            "icp": {
                "pairs": pairs,
                "trans_err_m_median": _median([p["trans_err_m"] for p in pairs]),
                "rot_err_deg_median": _median([p["rot_err_deg"] for p in pairs]),
            },
            "radio": {
                "packets_sent": int(radio[0]),
                "packets_delivered": int(radio[1]),
                "packets_dropped": int(radio[2]),
                "oversize_dropped": int(radio[3]),
                "budget_dropped": int(radio[4]),
                "collided": int(radio[5]),
                "lost": int(radio[6]),
                "max_bytes_per_s_per_agent": self._max_rate(),
            },
            "safety": {
                "wall_contacts": lt.wall_contacts if lt is not None else 0,
                "uav_contacts": lt.uav_contacts if lt is not None else 0,
                "uav_min_distance_m": round(self.min_dist, 4)
                if math.isfinite(self.min_dist)
                else None,
            },
            "rejected_messages": self.rejected
            + self.world_rejected
            + sum(int(p["rejected_messages"] or 0) for p in per_agent),
            "rejected_by": {
                "monitor": self.rejected,
                "world": self.world_rejected,
                "agents": [int(p["rejected_messages"] or 0) for p in per_agent],
            },
            "faults": self.faults.summary(
                self.truth_poses, self.series, lt.tick if lt is not None else 0
            )
            if self.schedule is not None
            else None,
            "link": self.link,
        }

    def _distance(self, i: int) -> float:
        ticks = sorted(self.truth_poses)
        if len(ticks) < 2:
            return 0.0
        xy = np.array([self.truth_poses[t][i, :2] for t in ticks])
        return float(np.hypot(*np.diff(xy, axis=0).T).sum())

    def _ate(self, i: int) -> tuple[float | None, float | None]:
        a = self.agents[i]
        ticks = sorted(t for t in a.poses if t in self.truth_poses)
        if not ticks:
            return None, None
        world = np.array([self.truth_poses[t][i, :2] for t in ticks])
        origins = [self.faults.origin_at(i, t) for t in ticks]
        true = np.empty_like(world)
        k = 0
        while k < len(ticks):  # one transform per incarnation (its map origin), not per tick
            j = k + 1
            while j < len(ticks) and origins[j] is origins[k]:
                j += 1
            true[k:j] = to_frame(origins[k], world[k:j])
            k = j
        est_slam = np.array([a.poses[t] for t in ticks])
        # the flow deck's pose is in the start frame: into the map frame, by the map offset
        est_odo = np.array([self.truth_est[t][i] for t in ticks])[:, :2]
        est_odo = est_odo + np.array([self.faults.offset_at(i, t)[:2] for t in ticks])
        r1 = rmse(est_slam[:, :2] - true[:, :2])
        r2 = rmse(est_odo[:, :2] - true[:, :2])
        return (round(r1, 4) if r1 is not None else None, round(r2, 4) if r2 is not None else None)

    def _max_rate(self) -> float:
        if len(self.bytes_hist) < 2:
            return 0.0
        best = 0.0
        for (t0, b0), (t1, b1) in zip(self.bytes_hist, self.bytes_hist[1:], strict=False):
            if t1 > t0:
                best = max(best, float(np.max(b1 - b0)) / (t1 - t0))
        return round(best, 2)


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """Write atomically: a reader never sees half a file."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(path)


class _Outputs:
    """The recording (always) and the report picture, fed as messages arrive."""

    def __init__(self, world: World, n_agents: int, out: Path, viewer_url: str | None) -> None:
        from deploy.recording import Recorder  # rerun costs ~0.7 s to import: only here

        # matplotlib costs ~0.5 s more: import it while the mission runs, not after it
        self._warm = threading.Thread(target=_import_report, name="import-report", daemon=True)
        self._warm.start()

        self.world = world
        self.out = out
        self.offsets: dict[int, tuple[float, ...]] = {}  # the map offsets logged, per agent
        self.rec = Recorder(
            out / "recording.rrd",
            world_name=world.name,
            walls=world.walls,
            starts=world.starts[:n_agents],
            n_agents=n_agents,
            viewer_url=viewer_url,
        )

    def truth(self, msg: Truth, coverage: CoverageTruth) -> None:
        if msg.tick % TRUTH_LOG_EVERY == 0 or msg.final:  # 5 Hz is plenty to watch
            poses = np.asarray(msg.poses, dtype=np.float64)
            self.rec.log_truth(msg.tick, msg.t_s, poses, np.asarray(msg.alive, dtype=bool))
        if msg.tick % COVERAGE_EVERY_TICKS == 0 or msg.final:
            r = tuple(msg.radio) + (0,) * (7 - len(msg.radio))
            self.rec.log_scalars(
                msg.tick,
                msg.t_s,
                {
                    "coverage/truth": coverage.fraction,
                    "radio/sent": float(r[0]),
                    "radio/delivered": float(r[1]),
                    "radio/dropped": float(r[2]),
                    "safety/wall_contacts": float(msg.wall_contacts),
                    "safety/uav_contacts": float(msg.uav_contacts),
                },
            )

    def telemetry(self, msg: Telemetry, t_s: float, track: AgentTrack) -> None:
        if self.offsets.get(msg.uav) != msg.map_offset:
            self.offsets[msg.uav] = msg.map_offset
            self.rec.log_map_offset(msg.uav, msg.map_offset)
        if msg.tick % TRUTH_LOG_EVERY == 0:
            others = {int(o[0]): (o[1], o[2], o[3]) for o in msg.others}
            self.rec.log_agent_pose(msg.tick, t_s, msg.uav, np.asarray(msg.pose), others)
        if msg.slam_map is not None or msg.coverage_map is not None:
            self.rec.log_agent_maps(msg.tick, t_s, msg.uav, track.slam_map, track.coverage_map)
            if track.coverage_map is not None:
                frac = float(np.count_nonzero(track.coverage_map)) / track.coverage_map.size
                self.rec.log_scalars(msg.tick, t_s, {f"coverage/agent{msg.uav}": frac})

    def close(self, scorer: Scorer, summary: dict[str, Any]) -> None:
        # the recording's last columns go out (much of it in rerun's own threads) while the
        # report is drawn: 64 UAVs, 0.3 s and 1.2 s
        failed: list[BaseException] = []

        def close_recording() -> None:
            try:
                self.rec.close()
            except Exception as exc:  # raised below, in the caller's thread
                failed.append(exc)

        closer = threading.Thread(target=close_recording, name="close-recording")
        closer.start()
        try:
            self._report(scorer, summary)
        finally:
            closer.join(timeout=self.rec.close_timeout_s + 30.0)
        if failed:
            raise failed[0]

    def _report(self, scorer: Scorer, summary: dict[str, Any]) -> None:
        self._warm.join(timeout=30.0)
        from deploy.report import write_report

        ticks = sorted(scorer.truth_poses)
        agents: list[dict[str, Any]] = []
        for i, a in enumerate(scorer.agents):
            own = sorted(a.poses)
            agents.append(
                {
                    "id": i,
                    "slam_map": a.slam_map,
                    "coverage_map": a.coverage_map,
                    "path_map": np.array([a.poses[t] for t in own]).reshape(-1, 3),
                    "path_true": np.array([scorer.truth_poses[t][i] for t in ticks]).reshape(-1, 3),
                    "coverage_series": [],
                }
            )
        cell = next((a.last.cell_m for a in scorer.agents if a.last is not None), 0.1)
        size = next((a.slam_map.shape[0] for a in scorer.agents if a.slam_map is not None), 100)
        write_report(
            self.out / "report.png",
            world_name=self.world.name,
            seed=scorer.seed,
            walls=self.world.walls,
            # each map frame's origin (its start, less the map offset): walls drawn in it
            starts=np.array([scorer.faults.origin_at(i, 0) for i in range(scorer.n)]),
            agents=agents,
            map_size=size,
            cell_m=cell,
            coverage_truth=summary["coverage"]["series"],
            metrics=_key_metrics(summary),
        )


def _import_report() -> None:
    """Import, while the mission runs, what the report needs at its end (the shut-down is the
    run's critical path: matplotlib 0.28 s here)."""
    import matplotlib.backends.backend_agg
    import matplotlib.figure  # noqa: F401


def _key_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    per = summary["per_agent"]
    ates = [a["ate_rmse_m"] for a in per if a["ate_rmse_m"] is not None]
    return {
        "coverage": summary["coverage"]["final"],
        "t90_s": summary["coverage"]["t90_s"],
        "ATE median [m]": float(np.median(ates)) if ates else None,
        "ICP median [m]": summary["icp"]["trans_err_m_median"],
        "wall contacts": summary["safety"]["wall_contacts"],
        "UAV contacts": summary["safety"]["uav_contacts"],
    }


def run_monitor(
    session: zenoh.Session,
    run: str,
    world: World,
    n_agents: int,
    seed: int,
    out: Path,
    stop: threading.Event,
    viewer_url: str | None = None,
    faults: FaultSchedule | None = None,
    link: str = "direct",
) -> int:
    scorer = Scorer(world, n_agents, seed, faults, link)
    q: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=8192)
    world_gone = threading.Event()
    world_seen = threading.Event()

    def on_truth(sample: zenoh.Sample) -> None:
        q.put(("truth", sample.payload.to_bytes()))

    def on_tel(sample: zenoh.Sample) -> None:
        q.put(("tel", sample.payload.to_bytes()))

    def on_alive(sample: zenoh.Sample) -> None:
        parsed = keys.parse_alive(str(sample.key_expr))
        if parsed is not None:
            q.put(("alive", (parsed[0], parsed[1], sample.kind == zenoh.SampleKind.PUT)))

    subs = [
        session.declare_subscriber(keys.truth(run), on_truth),
        session.declare_subscriber(keys.telemetry_all(run), on_tel),
        session.liveliness().declare_subscriber(keys.alive_all(run), on_alive, history=True),
    ]
    progress = session.declare_publisher(progress_key(run))
    done = session.declare_publisher(keys.monitor_done(run))
    token = session.liveliness().declare_token(keys.alive(run, "monitor", 0))
    t0 = time.monotonic()
    outputs: _Outputs | None = None
    try:
        outputs = _Outputs(world, n_agents, out, viewer_url)
    except Exception as exc:  # a recording failure must not cost the summary
        print(f"monitor: no recording ({type(exc).__name__}: {exc})", file=sys.stderr)
    last_truth_wall = time.monotonic()
    final_at: float | None = None
    last_progress = 0.0
    try:
        while not stop.is_set():
            now = time.monotonic()
            if final_at is not None and scorer.telemetry_caught_up():
                break
            if final_at is not None and now - final_at > FINAL_TELEMETRY_WAIT_S:
                behind = scorer.telemetry_behind()
                print(
                    f"monitor: gave up waiting for the last telemetry of {behind} (agent: tick)",
                    file=sys.stderr,
                )
                break
            if world_gone.is_set() and final_at is None:
                final_at = now
            if now - last_truth_wall > NO_TRUTH_TIMEOUT_S:
                break
            try:
                kind, item = q.get(timeout=0.1)
            except queue.Empty:
                continue
            if kind == "alive":
                role, ident, up = item
                if role == "world":
                    if up:
                        world_seen.set()
                    elif world_seen.is_set():
                        world_gone.set()
                elif role == "agent" and ident.isdigit() and int(ident) < n_agents:
                    scorer.agents[int(ident)].alive = up
                continue
            try:
                if kind == "truth":
                    msg = decode_as(item, Truth)
                    scorer.on_truth(msg)
                    last_truth_wall = now
                    if outputs is not None:
                        outputs.truth(msg, scorer.coverage)
                    if msg.final and final_at is None:
                        final_at = now
                        done.put(str(msg.tick))
                else:
                    tel = decode_as(item, Telemetry)
                    scorer.on_telemetry(tel)
                    if outputs is not None and tel.uav < n_agents:
                        t_s = tel.tick * 0.1
                        outputs.telemetry(tel, t_s, scorer.agents[tel.uav])
            except MessageError:
                scorer.rejected += 1
                continue
            if now - last_progress > 0.25 and scorer.last_truth is not None:
                last_progress = now
                progress.put(
                    json.dumps({"t_s": scorer.last_truth.t_s, "coverage": scorer.coverage.fraction})
                )
    finally:
        t_end = time.monotonic()
        summary = scorer.summary(t_end - t0)
        out.mkdir(parents=True, exist_ok=True)
        write_summary(out / "summary.json", summary)
        token.undeclare()
        for s in subs:
            s.undeclare()
    t_sum = time.monotonic()
    if outputs is not None:
        try:
            outputs.close(scorer, summary)
            print(
                f"monitor: final truth to loop end {t_end - (final_at or t_end):.2f} s, "
                f"summary {t_sum - t_end:.2f} s, recording and report "
                f"{time.monotonic() - t_sum:.2f} s",
                file=sys.stderr,
            )
        except Exception as exc:
            print(
                f"monitor: recording/report failed ({type(exc).__name__}: {exc})", file=sys.stderr
            )
            return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm monitor", description="metrics, recording, summary")
    p.add_argument("--connect", required=True)
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--world", default="two_rooms")
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--viewer-url", default=None, help="gRPC URL of a live Rerun viewer")
    p.add_argument(
        "--link",
        choices=("direct", "crtp"),
        default="direct",
        help="how agents reach their UAVs (reported in the summary)",
    )
    p.add_argument("--faults", default=None, help="fault schedule (JSON)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    die_with_parent()
    stop = stop_on_signals()
    # the monitor is off the lockstep's critical path (its queue absorbs a lag): let the
    # world and the agents have the CPU first
    os.nice(5)
    try:
        world = load_world(args.world)
        faults = load_faults(args.faults, args.agents) if args.faults else None
    except (WorldError, FaultError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    with profiled("monitor"), open_client(args.connect, args.peer_listen) as session:
        return run_monitor(
            session,
            args.run,
            world,
            args.agents,
            args.seed,
            args.out,
            stop,
            args.viewer_url,
            faults,
            args.link,
        )


if __name__ == "__main__":
    status = main()
    # Everything is written and closed by now (summary, recording, report, the Zenoh
    # session). The interpreter's own teardown with rerun and matplotlib loaded takes another
    # 0.24 s, on the run's critical path: skip it.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
