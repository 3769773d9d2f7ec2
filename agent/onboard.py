"""One UAV's onboard software, free of I/O: a sensor frame in, a setpoint out.

The tick reads as the paper's pipeline:

1. sense — the four horizontal Multi-ranger beams, the flow-deck estimate, the radio;
2. localise — tinySLAM corrects the estimate and maps (:class:`agent.slam.FourBeamSlam`);
3. align — ICP on the neighbours' sparse points, the transform chain (:class:`agent.swarm.Swarm`);
4. cover — stamp own and others' camera footprints in the coverage map;
5. choose a target and steer — next camera point, control law, LRF and inter-agent
   avoidance (:class:`agent.explorer.Explorer`);
6. transmit — pose, points and transforms over the radio; telemetry for the monitor.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, field, replace
from itertools import chain

import numpy as np
from numpy.typing import NDArray

from agent.avoidance import guard_setpoint
from agent.explorer import Explorer
from agent.interface import ExplorationStep, ExplorerFactory, OnboardConfig
from agent.params import ExplorationParams
from agent.slam import FourBeamSlam, SlamConfig
from agent.swarm import Swarm
from agent.swarm_config import SwarmConfig
from protocol.geometry import MapFrame
from protocol.messages import NO_RETURN_MM, SensorFrame, Setpoint, Telemetry

TELEMETRY_EVERY = 2  # ticks between pose telemetry messages
TELEMETRY_MAP_EVERY = 10  # ticks (1 s at 10 Hz) between maps in the telemetry
SYNC_MAX_S = 25.0  # the initial SLAM and ICP phase lasts at most this long
SYNC_STAGGER_S = 4.0  # then each agent waits this long per unplaced neighbour of lower id
ALONE_AFTER_S = 3.0  # heard no other agent by then (or only ones of the start layout): explore
SYNC_YAW_RATE = 0.5  # rad/s: turning in place lets four beams map all round
LAYOUT_LATE_TICKS = 10  # an agent whose first frame is later than this was not at its start


def ranges_m(ranges_mm: tuple[int, ...] | NDArray[np.int64]) -> NDArray[np.float64]:
    """Horizontal beams (front, back, left, right) in metres; ``inf`` for no return."""
    # float math on the four values (the same quotients as numpy's)
    out: NDArray[np.float64] = np.array(
        [math.inf if v >= NO_RETURN_MM else float(v) / 1000.0 for v in ranges_mm[:4]],
        dtype=np.float64,
    )
    return out


def slowed(vx: float, vy: float, speed_m_s: float) -> tuple[float, float]:
    """``(vx, vy)`` scaled down to at most ``speed_m_s``, its direction kept."""
    v = math.hypot(vx, vy)
    if v <= speed_m_s:
        return vx, vy
    return vx * speed_m_s / v, vy * speed_m_s / v


@dataclass(frozen=True)
class AgentParams(OnboardConfig):
    """The built-in onboard's configuration: what every onboard is told (its map's geometry,
    the start layout: `agent.interface.OnboardConfig`) and each step's config.

    ``map_size`` × ``map_size`` cells of ``cell_m`` make the frame of every map the agent
    holds (`Onboard` sets it in the SLAM's config). ``explorer``: what builds the exploration
    step (``--explorer``); None: :class:`agent.explorer.Explorer`."""

    slam: SlamConfig = field(default_factory=SlamConfig)
    swarm: SwarmConfig = field(default_factory=SwarmConfig)
    exploration: ExplorationParams = field(default_factory=ExplorationParams)
    explorer: ExplorerFactory | None = None

    @classmethod
    def told(cls, config: OnboardConfig | None) -> AgentParams:
        """The flown defaults with what the platform told (``config``)."""
        if isinstance(config, AgentParams):
            return config
        if config is None:
            return cls()
        return cls(map_size=config.map_size, cell_m=config.cell_m, layout=config.layout)


class Onboard:
    """The agent's algorithm state and its per-tick step."""

    def __init__(self, uav: int, seed: int, params: OnboardConfig | None = None) -> None:
        self.uav = uav
        self.p = AgentParams.told(params)
        size, cell = self.p.map_size, self.p.cell_m
        frame = MapFrame(size, cell)
        self.slam = FourBeamSlam(replace(self.p.slam, frame=frame), seed=int(seed) * 1000 + uav)
        self.swarm = Swarm(uav, frame, self.p.layout, self.p.swarm)
        self._first_frame = True
        make: ExplorerFactory = self.p.explorer or Explorer
        self.explorer: ExplorationStep = make(size, cell, self.p.exploration)
        if isinstance(self.explorer, Explorer):
            self.explorer.phase = uav
        self.pose = np.zeros(3)
        self.radio_sent = 0
        self.radio_bytes = 0
        self.radio_received = 0
        self.rssi_slow_ticks = 0  # ticks flown slowed for a neighbour near by its RSSI
        self.synced = False
        self._others: dict[int, tuple[float, float, float]] = {}
        self._poses: NDArray[np.float64] | None = None

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]:
        """One whole tick: :meth:`decide`, then :meth:`finish`."""
        sp = self.decide(frame)
        return sp, self.finish(frame)

    def decide(self, frame: SensorFrame) -> Setpoint:
        """Steps 1–2 and 4–6: what the UAV must be told this tick, as soon as possible."""
        tick, t_s = frame.tick, frame.t_s
        if self._first_frame:
            self._first_frame = False
            if tick > LAYOUT_LATE_TICKS:  # started mid-mission (a restart): not at its layout pose
                self.swarm.forget_layout()
        # 1. sense
        beams = ranges_m(frame.ranges_mm)
        self.radio_received += len(frame.radio)
        self.swarm.receive(frame.radio, tick, frame.radio_rssi)
        # 2. localise and map
        # (this tick's beams enter the map in `finish`, after the setpoint has gone)
        self.pose = np.asarray(
            self.slam.localise(np.where(np.isfinite(beams), beams, np.nan), frame.est),
            dtype=np.float64,
        )
        grid = self.slam.grid
        # 3. (alignment runs in `finish`, after the setpoint has gone: the others' positions
        # come from the transforms held at the end of the previous tick)
        others = self.swarm.others(tick)
        self._others = others
        # 4. cover: own footprint and the others' through the chain (stamped in `finish`:
        # the target chosen below sees the coverage of the ticks before this one)
        poses = np.empty((len(others) + 1, 3), dtype=np.float64)
        poses[0] = self.pose
        poses[1:] = _rows(others.values())
        self._poses = poses
        # 5. choose a target and steer — after the initial SLAM and ICP phase (the paper's
        # "after the initial SLAM and ICP phases, the UAVs start to explore"): turning in
        # place near the start wall until aligned with a neighbour, so that the others'
        # positions are known before anyone moves
        # (a neighbour whose RSSI contradicts its placement counts as not placed)
        trusted = self.swarm.trusted(tick, others)
        if self._syncing(t_s, tick):
            vx, vy, yaw_rate = 0.0, 0.0, SYNC_YAW_RATE
        elif self.swarm.hold_for_rssi(tick, trusted):
            # a neighbour near by its RSSI that this agent cannot place: turn in place, as
            # in the initial phase, until it is placed or gone (`agent.avoidance.rssi_hold`)
            vx, vy, yaw_rate = 0.0, 0.0, SYNC_YAW_RATE
        else:
            # kept clear of: the others, and a silent one where it was last heard until it
            # must be down (`Swarm.in_the_air`); the agents of lower id have the right of
            # way (`Explorer._held_by`); and, slowly, where the near ones not placed may be
            # by their RSSI along this UAV's track (`agent.rssi_fix`); a placed one heard
            # nearer than it is placed, at the heard distance, and slowly when close
            air = self.swarm.in_the_air(tick)
            near = _rows(air.values())[:, :2]
            lower = np.fromiter(air, dtype=np.int64, count=len(air)) < self.uav
            step = self.explorer.step(t_s, self.pose, beams, grid, near, near[lower])
            # no setpoint closes in on a wall a held setpoint would reach (`guard_setpoint`),
            # nor on where a neighbour not placed may be
            sensed = self.swarm.sensed(tick, trusted)
            guarded = np.vstack([near, sensed.plausible])
            vx, vy, yaw_rate = guard_setpoint(step, beams, self.pose, guarded)
            if sensed.near or sensed.close:
                vx, vy = slowed(vx, vy, self.swarm.fix.config.near_speed_m_s)
                self.rssi_slow_ticks += 1
        # 6. transmit
        own = (float(self.pose[0]), float(self.pose[1]), float(self.pose[2]))
        radio = tuple(self.swarm.outgoing(tick, own))
        self.radio_sent += len(radio)
        self.radio_bytes += sum(len(r) for r in radio)
        return Setpoint(tick, self.uav, float(vx), float(vy), float(yaw_rate), radio)

    def finish(self, frame: SensorFrame) -> Telemetry | None:
        """What can wait until the setpoint has gone: this tick's beams into the map, the
        coverage stamps (step 4), aligning with the neighbours (step 3, at most one ICP), and
        the telemetry: every ``TELEMETRY_EVERY`` ticks (5 Hz is enough to score and watch),
        maps once a second."""
        tick = frame.tick
        self.slam.integrate()
        if self._poses is not None:
            self.explorer.stamp(frame.t_s, self._poses, self.slam.grid)
            self._poses = None
        if (tick + self.uav) % 10 == 0:
            self.swarm.update_own_points(self.slam.grid)
        self.swarm.align_one(tick)
        if tick % TELEMETRY_EVERY and (tick + self.uav) % TELEMETRY_MAP_EVERY:
            return None
        own = (float(self.pose[0]), float(self.pose[1]), float(self.pose[2]))
        return self._telemetry(tick, own, self._others)

    def _telemetry(
        self,
        tick: int,
        own: tuple[float, float, float],
        others: dict[int, tuple[float, float, float]],
    ) -> Telemetry:
        with_maps = (tick + self.uav) % TELEMETRY_MAP_EVERY == 0
        target = self.explorer.target
        return Telemetry(
            tick=tick,
            uav=self.uav,
            pose=own,
            others=tuple([(float(j), x, y, th) for j, (x, y, th) in others.items()]),
            slam_map=self.slam.grid.tobytes() if with_maps else None,
            coverage_map=self.explorer.coverage.tobytes() if with_maps else None,
            map_size=self.p.map_size,
            cell_m=self.p.cell_m,
            state_bytes=self.state_bytes(),
            transforms=tuple(
                [(float(j), *T.tolist()) for j, T in self.swarm.transforms(tick).items()]
            ),
            radio_packets_sent=self.radio_sent,
            radio_bytes_sent=self.radio_bytes,
            radio_packets_received=self.radio_received,
            target=(float(target[0]), float(target[1])) if target is not None else None,
            rejected_messages=self.swarm.rejected,
            map_offset=self.slam.offset,
            rssi_holds=self.swarm.rssi_holds,
            rssi_hold_ticks=self.swarm.rssi_hold_ticks,
            rssi_slow_ticks=self.rssi_slow_ticks,
        )

    def _syncing(self, t_s: float, tick: int) -> bool:
        """Whether the initial phase goes on: until every agent heard is placed in this map, at
        most ``SYNC_MAX_S`` plus ``SYNC_STAGGER_S`` for each heard agent of lower id not placed;
        ``ALONE_AFTER_S`` when no agent is heard, or every one heard is in the start layout."""
        if not self.synced:
            heard = set(self.swarm.neighbours)
            placed = set(self.swarm.transforms(tick))
            unplaced = heard - placed
            # leave one by one when placing fails (a corridor start: ICP cannot fix the shift
            # along it, and UAVs blind to each other must not all set off at once)
            ahead = sum(1 for j in unplaced if j < self.uav)
            # the operator's start layout places every agent it lists (`Swarm.others`): with
            # all heard agents in it, the initial turn of an agent alone is enough (64 UAVs
            # spread over `warehouse` otherwise waited minutes, 4 s per unplaced neighbour)
            laid_out = bool(heard) and not (unplaced - set(self.swarm.in_layout()))
            self.synced = (
                (bool(heard) and not unplaced)
                or t_s >= SYNC_MAX_S + ahead * SYNC_STAGGER_S
                or (t_s >= ALONE_AFTER_S and (not heard or laid_out))
            )
        return not self.synced

    def state_bytes(self) -> int:
        """Bytes of algorithm state that would live in the Crazyflie's RAM."""
        return int(self.slam.state_bytes() + self.explorer.state_bytes() + self.swarm.state_bytes())


def _rows(poses: Collection[tuple[float, float, float]]) -> NDArray[np.float64]:
    """``(K, 3)``: the K poses, one a row (read in one pass, without a tuple a row)."""
    flat = np.fromiter(chain.from_iterable(poses), dtype=np.float64, count=3 * len(poses))
    return flat.reshape(-1, 3)
